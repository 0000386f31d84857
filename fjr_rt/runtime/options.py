"""Runtime options of the HIL processes (YAML section ``bus:``), strictly validated."""

from __future__ import annotations

from dataclasses import dataclass

from ..config import Config, ConfigError, build


@dataclass(frozen=True)
class RuntimeOptions:
    """Timing, watchdog and bus options shared by fjr-controller and fjr-emulator."""

    interface: str = ""  # python-can interface ("" = command line / env / config files / socketcan)
    channel: str = ""  # python-can channel ("" = as for interface)
    bitrate: int = 1_000_000  # bit/s, for the bus-load budget (and hardware interfaces)
    startup_timeout: float = 10.0  # s without a peer before FAULT
    lockstep_timeout: float = 0.5  # s to wait for the lock-step reply before FAULT
    watchdog_periods: int = 3  # control periods without fresh valid data before the safe state
    heartbeat_period: float = 0.1  # s
    max_delta_counter: int = 2  # E2E: largest accepted counter gap (frames lost in between)
    emulator_step: float = 0.0  # s, real-time emulator step (0 = the control period)
    on_drive_fault: str = "fault"  # controller policy on a drive fault: fault | reenable
    on_foreign_sender: str = "log"  # a frame with one of our IDs we did not send: log | fault
    rt_priority: int = 50  # SCHED_FIFO priority asked for in real-time mode
    lock_memory: bool = True  # mlockall in real-time mode


def runtime_options(cfg: Config) -> RuntimeOptions:
    opts = build(RuntimeOptions, cfg.extra.get("bus", {}), "bus")
    for name in ("startup_timeout", "lockstep_timeout", "heartbeat_period"):
        if getattr(opts, name) <= 0:
            raise ConfigError(f"bus.{name}: must be > 0, got {getattr(opts, name)}")
    if opts.watchdog_periods < 1:
        raise ConfigError(f"bus.watchdog_periods: must be >= 1, got {opts.watchdog_periods}")
    if not 1 <= opts.max_delta_counter <= 14:
        raise ConfigError(f"bus.max_delta_counter: must be in 1..14, got {opts.max_delta_counter}")
    if opts.emulator_step < 0:
        raise ConfigError(f"bus.emulator_step: must be >= 0, got {opts.emulator_step}")
    if opts.on_drive_fault not in ("fault", "reenable"):
        raise ConfigError(f"bus.on_drive_fault: must be fault or reenable, got {opts.on_drive_fault!r}")
    if opts.on_foreign_sender not in ("log", "fault"):
        raise ConfigError(f"bus.on_foreign_sender: must be log or fault, got {opts.on_foreign_sender!r}")
    if opts.bitrate <= 0:
        raise ConfigError(f"bus.bitrate: must be > 0, got {opts.bitrate}")
    return opts


def bus_guard_options(cfg: Config, opts: RuntimeOptions, mode: str) -> dict:
    """BusNode keywords: receive errors for longer than the watchdog (real time:
    ``watchdog_periods``; lock-step: ``lockstep_timeout``) = bus down; a full transmit queue
    retried within half a control period; the foreign-sender policy."""
    ts = cfg.controller.ts
    down = opts.watchdog_periods * ts if mode == "realtime" else opts.lockstep_timeout
    return {"bus_down_after": down, "tx_retry": 0.5 * ts,
            "on_foreign_sender": opts.on_foreign_sender}
