"""The robust study: every controller tuned under the robust cost, then the trade-off figure.

    python scripts/robust_study.py [--config configs/robust_study.yaml] [--only NAME ...]
                                   [--figure-only]

Tunes each controller of the settings (configs/compare.yaml overlaid by --config) with the
same PSO, budget and seed under the robust cost (fjr_rt/robust.py), writes
configs/gains/<controller>_robust.yaml (complete overlays: the controller's base file merged
with its tuned parameters), then evaluates every entry (the robust-tuned controllers, the
paper's gains, the CF-tuned AFC of configs/gains/pso_best.yaml, configs/recommended.yaml) on
the nominal plant (CF, voltage total variation per motor, saturation) and on the same 100
Monte-Carlo plants (+-20 %), and draws docs/figures/robust/tradeoff.png with a markdown table
and a JSON file beside it. Wall times and the load average are recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from fjr_rt.batch import draw_factors, montecarlo  # noqa: E402
from fjr_rt.compare import gains_overlay, load_settings, tune_controller  # noqa: E402
from fjr_rt.config import deep_merge, load_config, read_yaml  # noqa: E402
from fjr_rt.deploy import run_metrics  # noqa: E402

OUT = REPO / "docs" / "figures" / "robust"


def _write_overlay(spec, outcome, settings, path: Path) -> None:
    data = read_yaml(spec.base) if spec.base else {}  # the same merge as fjr_rt.compare.write_gains
    data = {k: v for k, v in data.items() if k in ("controller", "simulation")}
    data = deep_merge(data, gains_overlay(outcome.kind, outcome.params))
    r = settings.robust
    header = (f"# {spec.name} ({spec.kind}) tuned under the robust cost by scripts/robust_study.py: PSO "
              f"{settings.particles} particles x {settings.iterations} iterations (nfev {outcome.nfev}), "
              f"seed {settings.seed},\n# {r.scenarios} scenarios per candidate (robust settings: "
              f"{json.dumps(r.as_dict())}).\n# Robust cost J = {outcome.fun!r}; wall {outcome.seconds:.0f} s.\n"
              f"# Use: fjr-sim --case 2 --config {path.relative_to(REPO)}\n")
    path.write_text(header + yaml.safe_dump(data, sort_keys=False))


def evaluate(label: str, files: list[Path], factors: np.ndarray) -> dict:
    cfg = load_config(*files, case=2)
    m = run_metrics(cfg)
    mc = montecarlo(cfg, factors)
    ok = (~mc.diverged) & (mc.max_error <= 0.5)
    return {"label": label, "files": [str(f.relative_to(REPO)) for f in files], "kind": cfg.controller.kind,
            "cf": m["cf"], "tv": m["tv"], "saturation": m["saturation"], "max_e_after_2s": m["max_e_after_2s"],
            "mc_ok": int(ok.sum()), "mc_draws": int(len(ok)), "mc_diverged": int(mc.diverged.sum()),
            "mc_worst_max_e": float(mc.max_error.max()), "mc_cf_median": float(np.median(mc.cf))}


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5))
    placed: list[tuple[float, float]] = []
    for r in rows:
        x, y = r["cf"], max(r["tv"])
        near = sum(1 for (a, b) in placed if 1 / 1.5 < x / a < 1.5 and 1 / 1.5 < y / b < 1.5)
        placed.append((x, y))
        robust = r["mc_ok"] == r["mc_draws"]
        ax.scatter([x], [y], s=90, marker="o" if robust else "X",
                   facecolors="tab:green" if robust else "tab:red", edgecolors="k", zorder=3)
        ax.annotate(f"{r['label']}\n(MC {r['mc_ok']}/{r['mc_draws']}, sat {100 * max(r['saturation']):.1f} %)",
                    (x, y), textcoords="offset points", xytext=(6, 4 - 26 * near), fontsize=7)
    ax.axvline(0.01, color="grey", ls="--", lw=0.8)
    ax.axhline(1000.0, color="grey", ls="--", lw=0.8)
    ax.text(0.0101, 1050, "targets: CF <= 0.01, TV <= 1000 V/s", fontsize=7, color="grey")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("nominal CF [rad^2] (case 2 settings, 20 s)")
    ax.set_ylabel("voltage total variation, worse motor [V/s]")
    ax.set_title("Tracking vs chattering; o: max|E| <= 0.5 rad on all 100 MC plants, X: not")
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def table(rows: list[dict]) -> str:
    lines = ["| entry | kind | CF | max\\|E\\| t>=2 s [rad] | TV motor 1 / 2 [V/s] | saturated 1 / 2 [%] | "
             "MC max\\|E\\|<=0.5 | MC worst max\\|E\\| [rad] | MC median CF |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['kind']} | {r['cf']:.5g} | {r['max_e_after_2s']:.4f} | "
                     f"{r['tv'][0]:.0f} / {r['tv'][1]:.0f} | {100 * r['saturation'][0]:.2f} / "
                     f"{100 * r['saturation'][1]:.2f} | {r['mc_ok']}/{r['mc_draws']} | "
                     f"{r['mc_worst_max_e']:.3f} | {r['mc_cf_median']:.4g} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(REPO / "configs" / "robust_study.yaml"))
    ap.add_argument("--only", nargs="*", help="tune only these controllers")
    ap.add_argument("--figure-only", action="store_true", help="skip tuning; evaluate the gains files")
    args = ap.parse_args(argv)
    settings = load_settings(args.config)
    OUT.mkdir(parents=True, exist_ok=True)
    log_path = OUT / "study.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else {"tuning": {}}
    t_all = time.perf_counter()
    if not args.figure_only:
        for name, spec in settings.controllers.items():
            if args.only and name not in args.only:
                continue
            load0 = os.getloadavg()
            out = tune_controller(spec, "robust", settings,
                                  progress=lambda s: print(s, file=sys.stderr, flush=True))
            path = settings.gains_dir / f"{name}_robust.yaml"
            _write_overlay(spec, out, settings, path)
            log["tuning"][name] = {"params": out.params, "robust_cost": out.fun, "nfev": out.nfev,
                                   "wall_s": out.seconds, "loadavg_before": load0, "loadavg_after": os.getloadavg(),
                                   "particles": settings.particles, "iterations": settings.iterations,
                                   "scenarios": settings.robust.scenarios, "history": out.history}
            print(f"{name}: J {out.fun:.6g} in {out.seconds:.0f} s (load {os.getloadavg()[0]:.1f}) -> {path}",
                  file=sys.stderr, flush=True)
            log_path.write_text(json.dumps(log, indent=1) + "\n")
    factors = draw_factors(100, settings.montecarlo.seed, 0.2)
    g = settings.gains_dir
    entries = [("paper's gains (afc)", [g / "paper.yaml"]), ("CF-tuned afc (pso_best)", [g / "pso_best.yaml"])]
    for name in settings.controllers:
        p = g / f"{name}_robust.yaml"
        if p.exists():
            entries.append((f"{name} robust-tuned", [p]))
    entries.append(("recommended (afc_ff)", [REPO / "configs" / "recommended.yaml"]))
    t0 = time.perf_counter()
    rows = [evaluate(label, files, factors) for label, files in entries]
    log["evaluation_wall_s"] = time.perf_counter() - t0
    log["rows"] = rows
    log["total_wall_s_this_run"] = time.perf_counter() - t_all
    log["loadavg_end"] = os.getloadavg()
    log_path.write_text(json.dumps(log, indent=1) + "\n")
    figure(rows, OUT / "tradeoff.png")
    (OUT / "tradeoff.md").write_text(table(rows))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
