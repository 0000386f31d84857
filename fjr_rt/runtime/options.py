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
    session_timeout: float = 1.0  # s without a frame of the bound session before the emulator releases it
    max_delta_counter: int = 2  # E2E: largest accepted counter gap (frames lost in between)
    emulator_step: float = 0.0  # s, real-time emulator step (0 = the control period)
    on_drive_fault: str = "fault"  # controller policy on a drive fault: fault | reenable
    rt_priority: int = 50  # SCHED_FIFO priority asked for in real-time mode
    lock_memory: bool = True  # mlockall in real-time mode
    auth_key_file: str = ""  # shared key (hex or raw, mode 0600): authenticate every frame (CAN FD); "" = off


def runtime_options(cfg: Config) -> RuntimeOptions:
    opts = build(RuntimeOptions, cfg.extra.get("bus", {}), "bus")
    for name in ("startup_timeout", "lockstep_timeout", "heartbeat_period", "session_timeout"):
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
    if opts.bitrate <= 0:
        raise ConfigError(f"bus.bitrate: must be > 0, got {opts.bitrate}")
    if opts.auth_key_file:
        from ..protocol.secoc import AuthKeyError, load_key

        try:
            load_key(opts.auth_key_file)  # checked before any work starts; the key is not kept
        except AuthKeyError as exc:
            raise ConfigError(f"bus.auth_key_file: {exc}") from None
    return opts
