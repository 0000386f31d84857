"""Reports of a tuning study: Table 2 (Markdown), Figs. 7–8 (PNG), the best gains (YAML).

All functions take the trial records of ``results.json`` (see
:mod:`fjr_rt.tuning.study`), so the reports can be rebuilt from that file alone.
"""
from __future__ import annotations

import math
from pathlib import Path
from collections.abc import Sequence

import numpy as np

from ..files import atomic_write_text

__all__ = [
    "PAPER_TABLE2", "summary_stats", "table2_markdown", "convergence_figure", "gains_figure",
    "best_trial", "best_gains_yaml", "write_reports",
]

#: Table 2 of the paper: CF best / mean / worst over 20 trials (not targets; docs/model.md §6)
PAPER_TABLE2 = {"ga": (0.4316, 0.6376, 0.9376), "pso": (0.1594, 0.1604, 0.1622)}
ALGO_LABEL = {"pso": "PSO", "ga": "GA"}
ALGO_COLOR = {"pso": "tab:blue", "ga": "tab:red"}
_ORDER = ("ga", "pso")  # the paper's row order


def summary_stats(trials: Sequence[dict]) -> dict:
    """Per algorithm: trials, best / mean / worst / std (ddof = 1) CF, evaluations, times."""
    out = {}
    for algo in _ORDER:
        ts = [t for t in trials if t["algo"] == algo]
        if not ts:
            continue
        cf = np.array([t["best_cf"] for t in ts], dtype=float)
        nfev = np.array([t["nfev"] for t in ts], dtype=np.int64)
        wall = np.array([t["wall_time_s"] for t in ts], dtype=float)
        b = int(np.argmin(cf))
        out[algo] = {
            "trials": len(ts),
            "best": float(cf.min()),
            "mean": float(cf.mean()),
            "worst": float(cf.max()),
            "std": float(cf.std(ddof=1)) if len(ts) > 1 else None,
            "median": float(np.median(cf)),
            "best_trial": int(ts[b]["trial"]),
            "best_gains": dict(ts[b]["best_gains"]),
            "evaluations_per_trial": int(nfev[0]) if np.all(nfev == nfev[0]) else None,
            "evaluations_total": int(nfev.sum()),
            "diverged_total": int(sum(t.get("n_diverged", 0) for t in ts)),
            "wall_time_s_total": float(wall.sum()),
            "wall_time_s_mean": float(wall.mean()),
            "evals_per_s": float(nfev.sum() / wall.sum()) if wall.sum() > 0 else None,
        }
    return out


def _f(v, spec=".4f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(v, spec)


def table2_markdown(trials: Sequence[dict], *, horizon: float | None = None,
                    command: str | None = None, settings: dict | None = None) -> str:
    """Table 2: best / mean / worst CF per algorithm, mean ± std, evaluations, the paper beside."""
    st = summary_stats(trials)
    lines = ["# Table 2: cost CF of the tuned gains over independent trials", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [
        "| algorithm | trials | best CF | mean CF | worst CF | mean ± std | evaluations / trial "
        "| paper best | paper mean | paper worst |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for algo in _ORDER:
        if algo not in st:
            continue
        s = st[algo]
        p = PAPER_TABLE2[algo]
        ev = s["evaluations_per_trial"]
        ev_s = f"{ev:,}" if ev is not None else f"{s['evaluations_total'] / s['trials']:,.0f} (mean)"
        lines.append(
            f"| {ALGO_LABEL[algo]} | {s['trials']} | {_f(s['best'])} | {_f(s['mean'])} "
            f"| {_f(s['worst'])} | {_f(s['mean'])} ± {_f(s['std'])} | {ev_s} "
            f"| {p[0]:.4f} | {p[1]:.4f} | {p[2]:.4f} |")
    lines.append("")
    notes = []
    if horizon is not None:
        notes.append(f"CF = (1/T) ∫₀ᵀ (E1² + E2²) dt with T = {horizon:g} s (docs/model.md §5), "
                     "nominal plant (case 2 configuration).")
    notes.append("std is the sample standard deviation (ddof = 1) over the trials; "
                 "evaluations / trial = n (iterations + 1), the initial swarm included.")
    if settings:
        pso, ga = settings.get("pso", {}), settings.get("ga", {})
        notes.append(f"PSO {pso.get('particles')} particles × {pso.get('iterations')} iterations; "
                     f"GA population {ga.get('population')} × {ga.get('generations')} generations; "
                     f"study seed {settings.get('seed')}.")
    notes.append("Paper values: Table 2 of the paper, for comparison only (not targets).")
    if settings and settings.get("trials"):
        short = {ALGO_LABEL[a]: v["trials"] for a, v in st.items() if v["trials"] < settings["trials"]}
        if short:
            notes.insert(0, "**Incomplete study**: " + ", ".join(
                f"{a} {n} of {settings['trials']}" for a, n in short.items())
                + " trials finished (interrupted); the same command with --resume continues it.")
    lines += [f"- {n}" for n in notes]
    lines.append("")
    lines += ["| algorithm | best trial | kp | kd | ki | diverged evaluations | wall time total [s] "
              "| mean per trial [s] | evaluations / s |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for algo in _ORDER:
        if algo not in st:
            continue
        s = st[algo]
        g = s["best_gains"]
        lines.append(
            # full precision (repr): tuned gains can sit on a cliff of the cost, where rounding
            # to a few digits changes CF by an order of magnitude
            f"| {ALGO_LABEL[algo]} | {s['best_trial']} | {g['kp']!r} | {g['kd']!r} "
            f"| {g['ki']!r} | {s['diverged_total']} | {s['wall_time_s_total']:.1f} "
            f"| {s['wall_time_s_mean']:.2f} | {_f(s['evals_per_s'], '.1f')} |")
    lines.append("")
    return "\n".join(lines)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def convergence_figure(trials: Sequence[dict], path: Path) -> Path:
    """Fig. 7: global-best CF per iteration, every trial, PSO and GA (log scale)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for algo in _ORDER:
        ts = [t for t in trials if t["algo"] == algo]
        for i, t in enumerate(ts):
            h = np.asarray(t["history_cf"], dtype=float)
            ax.plot(np.arange(h.size), h, color=ALGO_COLOR[algo], lw=0.7, alpha=0.45,
                    label=f"{ALGO_LABEL[algo]} trials ({len(ts)})" if i == 0 else None)
        if ts:
            n = min(len(t["history_cf"]) for t in ts)
            mean = np.mean([np.asarray(t["history_cf"][:n], dtype=float) for t in ts], axis=0)
            ax.plot(np.arange(n), mean, color=ALGO_COLOR[algo], lw=2.2,
                    label=f"{ALGO_LABEL[algo]} mean")
    ax.set_yscale("log")
    ax.set(xlabel="iteration (0 = initial swarm / population)", ylabel="global-best CF",
           title="Convergence of the global-best cost (Fig. 7)")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def best_trial(trials: Sequence[dict], algo: str | None = None) -> dict | None:
    """The trial with the lowest CF (of ``algo``; first on ties, in (algo, trial) order)."""
    ts = [t for t in trials if algo is None or t["algo"] == algo]
    if not ts:
        return None
    return min(ts, key=lambda t: (t["best_cf"], _ORDER.index(t["algo"]), t["trial"]))


def gains_figure(trials: Sequence[dict], path: Path) -> Path:
    """Fig. 8: kp, kd, ki of the global best per iteration, best PSO trial (and best GA dashed)."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7), sharex=True)
    shown = []
    for algo, ls in (("pso", "-"), ("ga", "--")):
        t = best_trial(trials, algo)
        if t is None:
            continue
        shown.append(f"{ALGO_LABEL[algo]} trial {t['trial']} (CF {t['best_cf']:.4g})")
        h = np.asarray(t["history_gains"], dtype=float)
        for j in range(3):  # kp, kd, ki
            axes[j].plot(np.arange(h.shape[0]), h[:, j], color=ALGO_COLOR[algo], ls=ls,
                         label=f"{ALGO_LABEL[algo]} best trial {t['trial']}")
    for j, name in enumerate(("kp", "kd", "ki")):
        axes[j].set_ylabel(name)
        axes[j].grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("iteration")
    fig.suptitle("Gains of the global best per iteration, best trial (Fig. 8)\n" + "; ".join(shown),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def best_gains_yaml(t: dict, *, horizon: float, study_seed: int, command: str | None = None) -> str:
    """A ``--gains`` overlay for fjr-sim / fjr-controller; the provenance in comments."""
    g = t["best_gains"]
    lines = [
        f"# Best gains found by fjr-tune ({ALGO_LABEL[t['algo']]}, trial {t['trial']}, "
        f"trial seed {t['seed']}, study seed {study_seed}).",
        f"# CF = {t['best_cf']!r} over {horizon:g} s on the nominal plant (case 2 configuration).",
    ]
    if command:
        lines.append(f"# Made by: {command}")
    lines += [
        "# Use: fjr-sim --case 2 --gains <this file>",
        "controller:",
        f"  gains: {{kp: {float(g['kp'])!r}, kd: {float(g['kd'])!r}, ki: {float(g['ki'])!r}}}",
        "",
    ]
    return "\n".join(lines)


def write_reports(doc: dict, out: Path) -> list[Path]:
    """Write table2.md, fig7_convergence.png, fig8_gains.png and best_gains*.yaml from a
    ``results.json`` document. ``best_gains.yaml`` is the best PSO trial (the gains the paper
    carries to cases 2–3), or the best GA trial when only the GA ran."""

    out = Path(out)
    trials = doc["trials"]
    if not trials:
        return []
    horizon = float(doc["horizon_s"])
    seed = int(doc["settings"]["seed"])
    command = doc.get("command")
    paths = []
    p = out / "table2.md"
    atomic_write_text(p, table2_markdown(trials, horizon=horizon, command=command,
                                          settings=doc.get("settings")))
    paths.append(p)
    paths.append(convergence_figure(trials, out / "fig7_convergence.png"))
    paths.append(gains_figure(trials, out / "fig8_gains.png"))
    main = best_trial(trials, "pso") or best_trial(trials, "ga")
    assert main is not None  # at least one finished trial (checked above)
    p = out / "best_gains.yaml"
    atomic_write_text(p, best_gains_yaml(main, horizon=horizon, study_seed=seed, command=command))
    paths.append(p)
    for algo in ("pso", "ga"):
        t = best_trial(trials, algo)
        if t is not None:
            p = out / f"best_gains_{algo}.yaml"
            atomic_write_text(p, best_gains_yaml(t, horizon=horizon, study_seed=seed,
                                                  command=command))
            paths.append(p)
    return paths
