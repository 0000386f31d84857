"""Command-line front of the two HIL processes (fjr-controller, fjr-emulator)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from ..config import ConfigError, load_config
from ..protocol import Protocol
from ..protocol.busload import bus_load
from .busio import add_bus_arguments, bus_config, describe, open_bus
from .guard import GuardedBus
from .options import runtime_options
from .recorder import RunRecorder
from .timing import setup_realtime


def _busload_line() -> str:
    try:
        from ..protocol import REALTIME_SET, LOCKSTEP_SET, Protocol

        proto = Protocol()
        rt = bus_load([proto.codecs[n].length for n in REALTIME_SET], 0.001, 1_000_000)
        ls = bus_load([proto.codecs[n].length for n in LOCKSTEP_SET], 0.001, 1_000_000)
        return (f"Bus load at 1 Mbit/s and a 1 ms period, worst-case bit stuffing: real-time "
                f"frame set {100 * rt:.1f} %, lock-step (+SYNC) {100 * ls:.1f} % "
                f"(python -m fjr_rt.protocol.busload for other periods and bitrates).")
    except Exception:  # noqa: BLE001 - help text must never fail
        return ""


def build_parser(prog: str, role: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=prog,
        description=("Robot emulator: the plant, drives and sensors on a CAN bus." if role == "emulator"
                     else "Controller: adaptive fuzzy inner loop, PID outer loop, on a CAN bus."),
        epilog=_busload_line(),
    )
    add_bus_arguments(ap)
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                    help="timing mode (SYSTEM.md §7)")
    ap.add_argument("--case", type=int, choices=(1, 2, 3), help="case configuration (configs/cases)")
    ap.add_argument("--config", action="append", default=[], help="YAML overlay (repeatable)")
    if role == "controller":
        ap.add_argument("--gains", help="YAML gains file (e.g. from fjr-tune), applied last")
    ap.add_argument("--duration", type=float,
                    help="run length, s (controller default: the config's simulation.duration; "
                         "emulator default: until SIGINT/SIGTERM/SIGHUP)")
    ap.add_argument("--out", help=f"run directory (default runs/{role}-<time>)")
    ap.add_argument("--cpu", type=int, help="pin to this CPU (real-time mode)")
    ap.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO/mlockall")
    ap.add_argument("--fault", action="append", default=[], metavar="SPEC",
                    help="fault injection on this process's bus, e.g. drop=0.05,seed=1 (see fjr_rt.faults)")
    return ap


class _StoppedEarly(Exception):
    """A stop signal before the node's own handlers were installed (start-up, compiling)."""


def _stop_early(signum, _frame) -> None:
    raise _StoppedEarly(signum)


def run_process(role: str, argv: list[str] | None = None) -> int:
    """The process: SIGINT/SIGTERM/SIGHUP before the node runs end it at once, in one line
    (exit 128 + signal number, no traceback); from then on the node stops cleanly on them."""
    from .node import STOP_SIGNALS

    for sig in STOP_SIGNALS:
        signal.signal(sig, _stop_early)
    try:
        return _run_process(role, argv)
    except _StoppedEarly as exc:
        signum = exc.args[0]
        print(f"fjr-{role}: stopped by {signal.Signals(signum).name} during start-up", file=sys.stderr)
        return 128 + signum


def _run_process(role: str, argv: list[str] | None = None) -> int:
    prog = f"fjr-{role}"
    args = build_parser(prog, role).parse_args(argv)
    bus = None
    try:
        cfg = load_config(*args.config, getattr(args, "gains", None), case=args.case)
        opts = runtime_options(cfg)
        ns = argparse.Namespace(**vars(args))
        if "interface" not in ns and opts.interface:
            ns.interface = opts.interface
        if "channel" not in ns and opts.channel:
            ns.channel = opts.channel
        bcfg = bus_config(ns)
        if args.duration is not None and not args.duration > 0:
            raise ConfigError(f"--duration: must be > 0, got {args.duration}")
        fault_specs = list(args.fault)
        bus = open_bus(bcfg)
        # innermost: kernel filters / pre-decode ID filter, interface rejects, echo matching
        bus = GuardedBus(bus, Protocol().by_id)
        if fault_specs:
            from ..faults import FaultInjectingBus, parse_fault_spec

            bus = FaultInjectingBus(bus, parse_fault_spec(",".join(fault_specs)))
    except ConfigError as exc:
        print(f"{prog}: config error: {exc}", file=sys.stderr)
        if bus is not None:
            bus.shutdown()
        return 2
    out = Path(args.out or f"runs/{role}-{time.strftime('%Y%m%d-%H%M%S')}")
    rec = RunRecorder(out, _columns(role), channel=str(bcfg.get("channel", "can0")))
    rec.event("config", bus=describe(bcfg), case=args.case, mode=args.mode, pid=os.getpid())
    if role == "controller":
        from .controller_node import ControllerNode as Node
    else:
        from .emulator_node import EmulatorNode as Node
    try:
        node = Node(bus, rec, cfg, opts, args.mode, args.duration)
    except _StoppedEarly as exc:  # stopped while compiling: nothing was driven; say so
        name = signal.Signals(exc.args[0]).name
        rec.write_summary({"role": role, "mode": args.mode, "state": "boot", "stop_signal": name,
                           "frames_sent_total": 0,
                           **({"drive_at_stop": {"u": [0.0, 0.0], "enabled": False, "latched": False}}
                              if role == "emulator" else {})})
        rec.event("stop", state="boot", signal=name)
        rec.close()
        bus.shutdown()
        raise
    node.install_signal_handlers()
    if args.mode == "realtime" and not args.no_rt:
        granted = setup_realtime(opts.rt_priority, args.cpu, opts.lock_memory)
    else:
        import gc

        gc.collect()
        gc.freeze()
        granted = {"sched": "not requested", "gc": "frozen after start-up"}
    rec.event("realtime", **granted)
    print(f"{prog}: {args.mode} on {describe(bcfg)}, record in {out}; "
          + ", ".join(f"{k}: {v}" for k, v in granted.items()), file=sys.stderr, flush=True)
    try:
        status = node.run()
    finally:
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
    print(node.timing_report(), file=sys.stderr, flush=True)
    if node.fault_reason:
        print(f"{prog}: FAULT: {node.fault_reason}", file=sys.stderr, flush=True)
    return status


def _columns(role: str):
    if role == "controller":
        from .controller_node import TRACE_COLUMNS
    else:
        from .emulator_node import TRACE_COLUMNS
    return TRACE_COLUMNS
