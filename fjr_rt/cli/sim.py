"""fjr-sim: one 20 s offline closed-loop run of a case, with summary, trace and figures."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ..config import load_config
from .common import Parser, check_out_dir, run_cli

EXIT_DIVERGED = 3


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="fjr-sim", description=__doc__,
                epilog="Exit status: 0 done, 2 configuration or usage error (one line naming the key "
                       "or flag), 3 the run diverged (non-finite or outside the envelope; cost = "
                       "the divergence penalty), 1 internal error (traceback in the output directory).")
    ap.add_argument("--case", type=int, choices=(1, 2, 3), default=1, help="simulation case (docs/model.md §6)")
    ap.add_argument("--config", help="YAML overlay on the case configuration")
    ap.add_argument("--gains", help="YAML gains file (e.g. written by fjr-tune), applied last")
    ap.add_argument("--out", help="output directory (default runs/caseN)")
    ap.add_argument("--format", choices=("csv", "npz"), default="csv", help="trace file format")
    ap.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    out = Path(args.out or f"runs/case{args.case}")

    def body() -> int:
        cfg = load_config(args.config, args.gains, case=args.case)  # before numba: bad input exits fast
        from ..runtime.options import runtime_options

        runtime_options(cfg)  # a config shared with the HIL processes is checked whole
        check_out_dir(out)  # before the run, not after it
        from ..sim import simulate, summarize_trace, write_trace
        from ..metrics import format_summary

        t0 = time.perf_counter()
        trace = simulate(cfg)
        elapsed = time.perf_counter() - t0
        summary = summarize_trace(trace)
        g = cfg.controller.gains
        title = (f"fjr-sim case {args.case}: controller {cfg.controller.kind}, "
                 f"kp={g.kp:g} kd={g.kd:g} ki={g.ki:g}, Ts={cfg.controller.ts * 1e3:g} ms")
        print(format_summary(summary, title))
        out.mkdir(parents=True, exist_ok=True)
        trace_path = out / f"trace.{args.format}"
        write_trace(trace, trace_path)
        (out / "summary.json").write_text(json.dumps(summary.as_dict(), indent=2) + "\n")
        print(f"  trace             {trace_path}   ({elapsed * 1e3:.0f} ms incl. compile/cache load)")
        if not args.no_figures:
            from ..figures import case_figures

            paths = case_figures(trace, args.case, out)
            print(f"  figures           {', '.join(str(p) for p in paths)}")
        if trace.diverged:
            print(f"fjr-sim: the run diverged at t = {trace['t'][-1]:.4g} s (non-finite controller "
                  f"output or a state outside plant.envelope); cost = the penalty {trace.cost:g}",
                  file=sys.stderr)
            return EXIT_DIVERGED
        return 0

    return run_cli("fjr-sim", body, out=lambda: out)


if __name__ == "__main__":
    sys.exit(main())
