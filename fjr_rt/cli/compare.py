"""fjr-compare: the comparison controllers (case 4 and beyond), tuned fairly, on cases 1-3,
and a Monte-Carlo robustness study over plant parameters.

  fjr-compare --tune              tune every controller for every cost (same PSO, budget, seed),
                                  write configs/gains/<controller>_<cost>.yaml, then compare
  fjr-compare                     compare the tuned controllers on cases 1-3 (table + figures)
  fjr-compare --montecarlo        also the Monte-Carlo study (--draws, --seed)

Settings: configs/compare.yaml, overlaid by --config; options override both.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..config import ConfigError
from .common import Parser, check_out_dir, ranged, run_cli


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="fjr-compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", help="YAML overlay with a compare: section (over configs/compare.yaml)")
    ap.add_argument("--tune", action="store_true", help="tune the controllers first (PSO) and write their gains")
    ap.add_argument("--controllers", nargs="+", metavar="NAME", help="subset of compare.controllers")
    ap.add_argument("--costs", nargs="+", choices=("cf", "effort"), help="costs to tune for / compare")
    ap.add_argument("--particles", type=ranged("[1, 1000]", True), help="PSO swarm size, 1..1000 (same for every controller)")
    ap.add_argument("--iterations", type=ranged("[1, 1e5]", True), help="PSO iterations, 1..100000 (same for every controller)")
    ap.add_argument("--pso-seed", type=ranged("[0, 1e18]", True), help="PSO seed, 0..1e18 (same for every controller)")
    ap.add_argument("--gains-dir", help="where the tuned gains are written and read (default configs/gains)")
    ap.add_argument("--entry", action="append", default=[], metavar="LABEL=FILE",
                    help="compare this gains/config overlay (repeatable; replaces the default entries)")
    ap.add_argument("--no-paper", action="store_true", help="leave out the AFC with the paper's gains")
    ap.add_argument("--no-compare", action="store_true", help="skip the case 1-3 comparison")
    ap.add_argument("--montecarlo", action="store_true", help="run the Monte-Carlo robustness study")
    ap.add_argument("--draws", type=ranged("[1, 1e5]", True), help="Monte-Carlo draws, 1..100000 (default 100)")
    ap.add_argument("--seed", type=ranged("[0, 1e18]", True), help="Monte-Carlo seed, 0..1e18")
    ap.add_argument("--duration", type=ranged("(0, 1e5]"),
                    help="horizon in s for everything, in (0, 1e5] (default the 20 s reference)")
    ap.add_argument("--out", help="output directory (default runs/compare; the committed figures: "
                                  "make compare-figures = --out docs/figures/compare)")
    ap.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        import dataclasses

        from .. import compare as C

        s = C.load_settings(args.config)
        if args.duration is not None:
            from ..config import check_run_length, load_config

            check_run_length(args.duration, load_config(case=1).controller.ts, "--duration")
        changes = {}
        if args.particles:
            changes["particles"] = args.particles
        if args.iterations:
            changes["iterations"] = args.iterations
        if args.pso_seed is not None:
            changes["seed"] = args.pso_seed
        if args.costs:
            changes["costs"] = tuple(args.costs)
        if args.gains_dir:
            changes["gains_dir"] = Path(args.gains_dir).resolve()
        if args.no_paper:
            changes["paper_reference"] = False
        if args.controllers:
            unknown = [c for c in args.controllers if c not in s.controllers]
            if unknown:
                raise ConfigError(f"--controllers: unknown {unknown[0]!r} (expected some of: "
                                  f"{', '.join(s.controllers)})")
            changes["controllers"] = {c: s.controllers[c] for c in args.controllers}
        s = dataclasses.replace(s, **changes)
        out = Path(args.out).resolve() if args.out else s.out
        check_out_dir(out)
        if args.tune:
            check_out_dir(s.gains_dir, "--gains-dir")
        log = lambda msg: print(msg, flush=True)  # noqa: E731

        if args.tune:
            w = s.weights
            log(f"fjr-compare: tuning {', '.join(s.controllers)} for {', '.join(s.costs)}: PSO "
                f"{s.particles} x {s.iterations} (nfev {s.particles * (s.iterations + 1)} each), seed "
                f"{s.seed}, effort weights w_u2={w[0]:g} w_du={w[1]:g}")
            for cost in s.costs:
                for spec in s.controllers.values():
                    outcome = C.tune_controller(spec, cost, s, args.duration, progress=log)
                    path = C.write_gains(outcome, s)
                    m = outcome.metrics
                    log(f"  {spec.name}/{cost}: cost {outcome.fun:.6g}  CF {m['cf']:.6g}  "
                        f"sat {100 * m['saturation']:.1f} %  mean|du| {m['mean_du']:.3g} V  "
                        + " ".join(f"{k}={v:.5g}" for k, v in outcome.params.items())
                        + f"  ({outcome.seconds:.0f} s) -> {path}")

        if args.entry:
            entries = []
            for item in args.entry:
                label, sep, file = item.partition("=")
                if not sep or not label or not file:
                    raise ConfigError(f"--entry: expected LABEL=FILE, got {item!r}")
                if not Path(file).exists():
                    raise ConfigError(f"--entry {label}: no such file {file}")
                entries.append(C.Entry(label, Path(file)))
        else:
            entries = C.default_entries(s)
        if not entries:
            raise ConfigError(f"no tuned gains in {s.gains_dir} (run fjr-compare --tune) and no --entry")

        if not args.no_compare:
            t0 = time.perf_counter()
            log(f"fjr-compare: {len(entries)} entries on cases 1-3 -> {out}")
            res = C.run_comparison(entries, s, out, args.duration, not args.no_figures, progress=log)
            log(f"  table   {out / 'compare.md'}, {out / 'compare.json'}  ({time.perf_counter() - t0:.0f} s)")
            for p in res.get("figures", []):
                log(f"  figure  {p}")
        if args.montecarlo:
            mc = s.montecarlo
            draws = args.draws or mc.draws
            seed = mc.seed if args.seed is None else args.seed
            log(f"fjr-compare: Monte Carlo, {draws} plants (±{100 * mc.spread:g} %, seed {seed}) x "
                f"{len(entries)} entries -> {out}")
            res = C.run_montecarlo(entries, s, out, draws, seed, args.duration, not args.no_figures,
                                   progress=log)
            log(f"  table   {out / 'montecarlo.md'}, {out / 'montecarlo.json'}")
            for p in res.get("figures", []):
                log(f"  figure  {p}")
        return 0

    return run_cli("fjr-compare", body, out=lambda: Path(args.out) if args.out else None)


if __name__ == "__main__":
    sys.exit(main())
