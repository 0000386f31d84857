"""fjr-hil: run a case with fjr-emulator and fjr-controller as two processes on one bus."""

from __future__ import annotations

import argparse
import sys

import numpy as np


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fjr-hil", description=__doc__)
    ap.add_argument("--case", type=int, choices=(1, 2, 3), default=1)
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--duration", type=float, help="s (default: the case's 20 s)")
    ap.add_argument("--out", help="run directory (default runs/hil-caseN-MODE)")
    ap.add_argument("--config", action="append", default=[], help="YAML overlay for both processes")
    ap.add_argument("--gains", help="gains file for the controller")
    ap.add_argument("--no-check", action="store_true",
                    help="lock-step: skip the comparison with the offline simulation")
    return ap


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # Ctrl-C before the children were started or after they ended
        print("fjr-hil: interrupted", file=sys.stderr)
        return 130


def _main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ..config import ConfigError, load_config
    from ..hil import read_trace, run_hil
    from ..metrics import Summary, format_summary
    from ..runtime.timing import format_timing

    extra = [a for c in args.config for a in ("--config", c)]
    try:  # fail fast, in one line, on a bad configuration
        cfg = load_config(*args.config, args.gains, case=args.case)
    except ConfigError as exc:
        print(f"fjr-hil: config error: {exc}", file=sys.stderr)
        return 2
    res = run_hil(args.case, args.mode, args.out, args.duration, extra_args=extra,
                  controller_args=(["--gains", args.gains] if args.gains else []))
    import signal

    def report_stop() -> int:
        name = signal.Signals(res.stop_signal).name
        print(f"fjr-hil: stopped by {name} (forwarded to both processes); controller exit "
              f"{res.controller_status}, emulator exit {res.emulator_status}", file=sys.stderr)
        return 128 + res.stop_signal
    ctl, emu = res.controller, res.emulator
    print(f"fjr-hil case {args.case}, {args.mode}, bus {' '.join(res.bus_args)}")
    if "metrics" in ctl:
        m = ctl["metrics"]
        s = Summary(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in m.items()})
        print(format_summary(s, "  tracking (E from the measured, quantized joint angle):"))
    for name, d in (("controller", ctl), ("emulator", emu)):
        if d.get("timing"):
            print(format_timing(name, d["timing"]))
            rx = d.get("frames_received", {}).get("counts", {})
            print(f"  {'':<10} frames sent {d.get('frames_sent_total', 0)}, received "
                  + ", ".join(f"{k} {v}" for k, v in rx.items() if v)
                  + f"; state {d.get('state')}" + (f" ({d['fault_reason']})" if d.get("fault_reason") else ""))
    if args.mode == "lockstep" and not args.no_check and res.ok:  # not after a stop signal
        from ..sim import simulate

        import dataclasses

        if args.duration:  # the offline run over the same horizon as the HIL run
            cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, duration=args.duration))
        tr = simulate(cfg)
        cols, c = read_trace(res.out / "controller" / "trace.csv")
        ecols, e = read_trace(res.out / "emulator" / "trace.csv")
        from ..hil import compare_with_offline

        n, dth, du, dTh = compare_with_offline(res.out, tr)
        print(f"  lock-step vs fjr-sim over {n} cycles: max |dtheta| {dth:.3g} rad, max |du| {du:.3g} V, "
              f"max |d||Theta||| {dTh:.3g}" + ("  (bit for bit)" if dth == du == dTh == 0 else ""))
    print(f"  record            {res.out}/controller, {res.out}/emulator")
    if res.stop_signal is not None:
        return report_stop()
    if not res.ok:
        print(f"fjr-hil: controller exit {res.controller_status}, emulator exit {res.emulator_status}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
