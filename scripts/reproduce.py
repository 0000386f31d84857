"""Print the README's reproduction table: the paper's figures beside this project's.

    python scripts/reproduce.py [--gains configs/gains/pso_best.yaml]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fjr_rt.config import CONFIG_DIR, load_config
from fjr_rt.sim import simulate, summarize_trace

PAPER = {  # docs/model.md §6: the paper's reported figures ("—" = not reported)
    "case 1 (20/2/10)": "max \\|E\\| 0.135 rad; voltages within ±40 V, no chattering",
    "case 2, paper gains (408.89/246.98/13.87)": "max \\|E1\\| 0.083 rad; Table 2 PSO CF 0.1594–0.1622",
    "case 2, our PSO gains": "(paper: gains 408.89/246.98/13.87, CF ≈ 0.16)",
    "case 3, paper gains": "small jumps on the errors; smooth voltages within ±40 V",
    "case 3, our PSO gains": "—",
}


def _rel(path: str) -> str:
    from pathlib import Path

    p = Path(path).resolve()
    root = CONFIG_DIR.parent
    return str(p.relative_to(root)) if p.is_relative_to(root) else str(p)


def row(label: str, cfg, gains_file: str | None = None) -> str:
    s = summarize_trace(simulate(cfg))
    g = cfg.controller.gains
    # tuned gains are a cliff edge: point at the file (full precision) instead of rounding
    gains = f"`{gains_file}`" if gains_file else f"{g.kp:g} / {g.kd:g} / {g.ki:g}"
    f = lambda p, d=3: f"{p[0]:.{d}f} / {p[1]:.{d}f}"  # noqa: E731
    return (f"| {label} | {gains} | {f(s.max_abs_error)} | {s.cost:.4f}"
            f"{' (diverged)' if s.diverged else ''} | {f(s.max_abs_voltage, 2)} | "
            f"{100 * s.saturation_fraction[0]:.1f} / {100 * s.saturation_fraction[1]:.1f} | "
            f"{s.chattering[0]:.0f} / {s.chattering[1]:.0f} | {PAPER.get(label, '—')} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--gains", default=str(CONFIG_DIR / "gains" / "pso_best.yaml"))
    args = ap.parse_args()
    print("| run | kp / kd / ki | max \\|E\\| j1 / j2 [rad] | CF [rad²] | max \\|u\\| m1 / m2 [V] "
          "| saturated m1 / m2 [%] | chattering m1 / m2 [V/s] | paper |")
    print("|---|---|---|---|---|---|---|---|")
    print(row("case 1 (20/2/10)", load_config(case=1)))
    print(row("case 2, paper gains (408.89/246.98/13.87)", load_config(case=2)))
    have_pso = Path(args.gains).exists()
    if have_pso:
        print(row("case 2, our PSO gains", load_config(args.gains, case=2), _rel(args.gains)))
    print(row("case 3, paper gains", load_config(case=3)))
    if have_pso:
        print(row("case 3, our PSO gains", load_config(args.gains, case=3), _rel(args.gains)))


if __name__ == "__main__":
    main()
