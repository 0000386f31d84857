"""Command-line front of the two HIL processes (fjr-controller, fjr-emulator)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from ..front import EXIT_CONFIG, Parser, check_out_dir, internal_error, ranged
from ..config import ConfigError, check_number, check_run_length, load_config
from ..protocol import Protocol
from ..protocol.busload import bus_load
from .busio import add_bus_arguments, bus_config, describe, open_bus
from .controller_node import TRACE_COLUMNS as CONTROLLER_COLUMNS
from .controller_node import ControllerNode
from .emulator_node import TRACE_COLUMNS as EMULATOR_COLUMNS
from .emulator_node import EmulatorNode
from .guard import GuardedBus
from .idle import CpuDmaLatency, IdlePollers, node_cpus
from .options import runtime_options
from .recorder import RunRecorder
from .timing import set_gil_switch_interval, setup_realtime


def _busload_line() -> str:
    try:
        from ..protocol import LOCKSTEP_SET, REALTIME_SET, Protocol

        proto = Protocol()
        rt = bus_load([proto.codecs[n].length for n in REALTIME_SET], 0.001, 1_000_000)
        ls = bus_load([proto.codecs[n].length for n in LOCKSTEP_SET], 0.001, 1_000_000)
        return (f"Bus load at 1 Mbit/s and a 1 ms period, worst-case bit stuffing: real-time "
                f"frame set {100 * rt:.1f} %, lock-step (+SYNC) {100 * ls:.1f} % "
                f"(python -m fjr_rt.protocol.busload for other periods and bitrates).")
    except Exception:  # noqa: BLE001 - help text must never fail
        return ""


def build_parser(prog: str, role: str) -> argparse.ArgumentParser:
    ap = Parser(
        prog=prog,
        description=("Robot emulator: the plant, drives and sensors on a CAN bus." if role == "emulator"
                     else "Controller: adaptive fuzzy inner loop, PID outer loop, on a CAN bus."),
        epilog=_busload_line(),
    )
    add_bus_arguments(ap)
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                    help="lockstep: one SYNC per control period, deterministic (= fjr-sim bit for bit); "
                         "realtime: wall-clock periods on absolute deadlines (docs/model.md §7)")
    ap.add_argument("--case", type=int, choices=(1, 2, 3), help="case configuration (configs/cases)")
    ap.add_argument("--config", action="append", default=[], help="YAML overlay (repeatable)")
    if role == "controller":
        ap.add_argument("--gains", help="YAML gains file (e.g. from fjr-tune), applied last")
    ap.add_argument("--duration", type=ranged("(0, 1e5]"), metavar="S",
                    help="run length, s, in (0, 1e5] and at most 5 368 709 control periods "
                         "(controller default: the config's simulation.duration; "
                         "emulator default: until SIGINT/SIGTERM/SIGHUP)")
    ap.add_argument("--out", help=f"run directory (default runs/{role}-<time>)")
    ap.add_argument("--cpu", type=ranged(f"[0, {max(os.cpu_count() or 1, 1) - 1}]", integer=True),
                    help="pin to this CPU (real-time mode), 0 .. cores - 1")
    ap.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO/mlockall")
    ap.add_argument("--fault", action="append", default=[], metavar="SPEC",
                    help="fault injection on this process's bus, e.g. drop=0.05,seed=1 (see fjr_rt.faults)")
    ap.add_argument("--quiet", action="store_true",
                    help="no timing report at exit (fjr-hil prints both processes' reports itself)")
    return ap


#: valid ranges of python-can's numeric bus options (bus_config key, flag, range)
BUS_FLAG_RANGES = (("bitrate", "--bitrate", "[1e3, 1e7]"), ("data_bitrate", "--data-bitrate", "[1e3, 1e7]"),
                   ("port", "--bus-kwargs port", "[1, 65535]"))

#: what to do about a FAULT reported at the end of a run (printed after its reason)
FAULT_HINTS = {
    "startup_timeout": "no peer answered; is the other process running on the same bus "
                       "(same -i/-c/--bus-kwargs)? fjr-hil starts both",
    "feedback_timeout": "the emulator's feedback stopped; a loaded or virtual host may need "
                        "--config configs/bus/tolerant.yaml",
    "command_timeout": "the controller's commands stopped",
    "peer_restarted": "the peer restarted (new session nonce); start the pair again",
}

BUS_HINT = ("no SocketCAN here? use python-can's udp_multicast on both processes, e.g. "
            "-i udp_multicast -c 239.255.0.1 --bus-kwargs port=43113, or fjr-hil, which picks a bus")


class _StoppedEarly(BaseException):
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
    out = Path(args.out or f"runs/{role}-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        cfg = load_config(*args.config, getattr(args, "gains", None), case=args.case)
        opts = runtime_options(cfg)
        if args.duration is not None:
            check_run_length(args.duration, cfg.controller.ts, "--duration", cfg.simulation.substeps)
        ns = argparse.Namespace(**vars(args))
        if "interface" not in ns and opts.interface:
            ns.interface = opts.interface
        if "channel" not in ns and opts.channel:
            ns.channel = opts.channel
        bcfg = bus_config(ns)
        for opt_key, flag, rng in BUS_FLAG_RANGES:  # python-can's own numeric bus options
            if bcfg.get(opt_key) is not None:
                check_number(bcfg[opt_key], flag, rng, integer=True)
        fault_specs = list(args.fault)
        key: bytes | None = None
        if opts.auth_key_file:
            from ..protocol.secoc import AuthKeyError, load_key

            try:
                key = load_key(opts.auth_key_file)
            except AuthKeyError as exc:
                raise ConfigError(f"bus.auth_key_file: {exc}") from None
            bcfg["fd"] = True  # authenticated frames are CAN FD (16 bytes)
        if fault_specs:
            from ..faults import parse_fault_spec

            spec = parse_fault_spec(",".join(fault_specs))
        check_out_dir(out)
        try:
            bus = open_bus(bcfg, Protocol().by_id)
        except ConfigError as exc:
            raise ConfigError(f"{exc}; {BUS_HINT}" if bcfg.get("interface") == "socketcan" else str(exc)) from None
        # innermost: kernel filters / pre-decode ID filter, interface rejects, echo matching
        bus = GuardedBus(bus, Protocol().by_id)
        if fault_specs:
            from ..faults import FaultInjectingBus

            bus = FaultInjectingBus(bus, spec)
    except ConfigError as exc:
        print(f"{prog}: config error: {exc}", file=sys.stderr)
        if bus is not None:
            bus.shutdown()
        return EXIT_CONFIG
    node = None
    pollers: IdlePollers | None = None
    dma_latency: CpuDmaLatency | None = None
    try:
        rec = RunRecorder(out, _columns(role), channel=str(bcfg.get("channel", "can0")))
        rec.event("config", bus=describe(bcfg), case=args.case, mode=args.mode, pid=os.getpid())
        node_class = ControllerNode if role == "controller" else EmulatorNode
        try:
            node = node_class(bus, rec, cfg, opts, args.mode, args.duration)
        except _StoppedEarly as exc:  # stopped while compiling: nothing was driven; say so
            name = signal.Signals(exc.args[0]).name
            rec.write_summary({"role": role, "mode": args.mode, "state": "boot", "stop_signal": name,
                               "frames_sent_total": 0,
                               **({"drive_at_stop": {"u": [0.0, 0.0], "enabled": False, "latched": False}}
                                  if role == "emulator" else {})})
            rec.event("stop", state="boot", signal=name)
            rec.close()
            raise
        if key is not None:
            node.enable_auth(key)
            del key
        rec.event("auth", enabled=node.auth is not None,
                  key_file=opts.auth_key_file or None)  # the file's name, never its content
        node.install_signal_handlers()
        if args.mode == "realtime" and not args.no_rt:
            # before SCHED_FIFO: a poller inherits the policy until it has taken SCHED_IDLE
            if opts.idle_poll:
                pollers = IdlePollers(node_cpus(args.cpu))
            dma_latency = CpuDmaLatency(0)
            granted = setup_realtime(opts.rt_priority, args.cpu, opts.lock_memory)
            granted["cpu_dma_latency"] = dma_latency.granted
            granted["idle_poll"] = pollers.granted if pollers is not None else "off (bus.idle_poll)"
        else:
            import gc

            gc.collect()
            gc.freeze()
            granted = {"sched": "not requested", "gc": "frozen after start-up"}
        granted["gil"] = set_gil_switch_interval()
        rec.event("realtime", **granted)
        print(f"{prog}: {args.mode} on {describe(bcfg)}, record in {out}; "
              + ", ".join(f"{k}: {v}" for k, v in granted.items()), file=sys.stderr, flush=True)
        if isinstance(node, EmulatorNode):  # says on the console when a controller joins
            node.announce = not args.quiet
        if role == "emulator" and not args.quiet:
            print(f"{prog}: waiting for a controller (fjr-controller with the same bus arguments); "
                  "Ctrl-C stops", file=sys.stderr, flush=True)
        status = node.run()
    except Exception as exc:  # noqa: BLE001 - one line; the traceback goes into the run directory
        return internal_error(prog, exc, out)
    finally:
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
        if pollers is not None:
            pollers.stop()
        if dma_latency is not None:
            dma_latency.close()
    if not args.quiet:
        print(node.timing_report(), file=sys.stderr, flush=True)
    if node.fault_reason == "drive_owned":
        print(f"{prog}: refused: another controller owns this drive (FAULT: drive_owned)",
              file=sys.stderr, flush=True)
    elif node.fault_reason:
        why = getattr(node, "fault_why", None)
        hint = FAULT_HINTS.get(node.fault_reason)
        print(f"{prog}: FAULT: {node.fault_reason}" + (f" ({why})" if why else "")
              + (f"; {hint}" if hint else ""), file=sys.stderr, flush=True)
    return status


def _columns(role: str) -> tuple[str, ...]:
    return CONTROLLER_COLUMNS if role == "controller" else EMULATOR_COLUMNS
