"""fjr-hil: run a case with fjr-emulator and fjr-controller as two processes on one bus."""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any
from pathlib import Path

from .common import EXIT_CONFIG, Parser, check_out_dir, ranged, run_cli


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="fjr-hil", description=__doc__,
                epilog="The bus: SocketCAN vcan0 when it exists, else python-can udp_multicast on a "
                       "private loopback group. Exit status: 0 both processes stopped cleanly, 2 "
                       "configuration or usage error (nothing started), 1 a process failed; SIGINT, SIGTERM "
                       "and SIGHUP are forwarded to both processes, then 130 / 143 / 129.")
    ap.add_argument("--case", type=int, choices=(1, 2, 3), default=1,
                    help="simulation case (docs/model.md §6): 1 hand-set gains, nominal plant; 2 the "
                         "paper's published gains (tuned ones: --gains configs/gains/pso_best.yaml); "
                         "3 case 2 with disturbances and a perturbed plant (default 1)")
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                    help="lockstep: one SYNC per control period, the trajectory equals fjr-sim bit for "
                         "bit; realtime: both processes on wall-clock periods (default lockstep)")
    ap.add_argument("--duration", type=ranged("(0, 1e5]"), metavar="S",
                    help="run length in s, in (0, 1e5] (default: the case's 20 s)")
    ap.add_argument("--out", help="run directory (default runs/hil-caseN-MODE)")
    ap.add_argument("--config", action="append", default=[], help="YAML overlay for both processes")
    ap.add_argument("--gains", help="gains file for the controller")
    ap.add_argument("--no-auth", action="store_true",
                    help="no frame authentication (default: an ephemeral key per run, CAN FD frames)")
    ap.add_argument("--cpus", type=_cpu_pair, metavar="C,E",
                    help="real-time: pin the controller to CPU C and the emulator to CPU E (each "
                         "node's --cpu; default: no pinning)")
    ap.add_argument("--no-check", action="store_true",
                    help="lock-step: skip the comparison with the offline simulation")
    return ap


def _cpu_pair(text: str) -> tuple[int, int]:
    """``C,E``: two CPU numbers this process may run on."""
    import os

    allowed = sorted(os.sched_getaffinity(0))
    try:
        cpus = tuple(int(p) for p in text.split(","))
    except ValueError:
        cpus = ()
    if len(cpus) != 2:
        raise argparse.ArgumentTypeError(f"expected two CPU numbers C,E, got {text!r}")
    for c in cpus:
        if c not in allowed:
            raise argparse.ArgumentTypeError(f"CPU {c} is not one this process may run on ({allowed})")
    return cpus[0], cpus[1]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ..config import ConfigError, check_run_length, load_config
    from ..runtime.options import runtime_options

    extra = [a for c in args.config for a in ("--config", c)]
    out = Path(args.out or f"runs/hil-case{args.case}-{args.mode}")
    try:  # fail fast, in one line, on a bad configuration: before either process starts
        cfg = load_config(*args.config, args.gains, case=args.case)
        runtime_options(cfg)
        if args.duration is not None:
            check_run_length(args.duration, cfg.controller.ts, "--duration", cfg.simulation.substeps)
        check_out_dir(out)
    except ConfigError as exc:
        print(f"fjr-hil: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    return run_cli("fjr-hil", lambda: _run(args, cfg, extra, out), out=lambda: out)


def _run(args, cfg, extra, out) -> int:
    from ..hil import read_trace, run_hil
    from ..metrics import Summary, format_summary
    from ..runtime.node import format_counts
    from ..runtime.timing import format_timing

    res = run_hil(args.case, args.mode, out, args.duration, extra_args=extra + ["--quiet"],
                  controller_args=([*(["--gains", args.gains] if args.gains else []),
                                    *(["--cpu", str(args.cpus[0])] if args.cpus else [])]),
                  emulator_args=(["--cpu", str(args.cpus[1])] if args.cpus else []),
                  auth=not args.no_auth)
    ctl, emu = res.controller, res.emulator
    print(f"fjr-hil case {args.case}, {args.mode}, bus {' '.join(res.bus_args)}, "
          + ("authenticated (ephemeral key)" if res.auth else "not authenticated"))
    if "metrics" in ctl:
        m = ctl["metrics"]
        fields: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in m.items()}
        s = Summary(**fields)
        print(format_summary(s, "  tracking (E from the measured, quantized joint angle):"))
    for name, d in (("controller", ctl), ("emulator", emu)):
        if d.get("timing"):
            print(format_timing(name, d["timing"]))
            rx = d.get("frames_received", {}).get("counts", {})
            print(f"  {'':<10} frames sent {d.get('frames_sent_total', 0)}, received {format_counts(rx)}"
                  + f"; state {d.get('state')}" + (f" ({d['fault_reason']})" if d.get("fault_reason") else ""))
    if args.mode == "lockstep" and not args.no_check and res.ok:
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
    if res.stop_signal is not None:  # forwarded to both, which stopped cleanly (or say why not)
        print(f"fjr-hil: stopped by {signal.Signals(res.stop_signal).name} (forwarded to both processes); "
              f"controller exit {res.controller_status}, emulator exit {res.emulator_status}", file=sys.stderr)
        return 128 + res.stop_signal
    if not res.ok:
        print(f"fjr-hil: controller exit {res.controller_status}, emulator exit {res.emulator_status}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
