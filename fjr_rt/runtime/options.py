"""Runtime options of the HIL processes (YAML section ``bus:``), strictly validated."""

from __future__ import annotations

from dataclasses import dataclass

from ..config import Config, build, choices, fail, limits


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
    prepare_ahead: bool = True  # real time: a cycle's work done when its input arrives (controller: feedback, emulator: command)
    on_drive_fault: str = "fault"  # controller policy on a drive fault: fault | reenable
    on_foreign_sender: str = "log"  # a frame with one of our IDs we did not send: log | fault
    rt_priority: int = 50  # SCHED_FIFO priority asked for in real-time mode
    lock_memory: bool = True  # mlockall in real-time mode
    idle_poll: bool = False  # real-time mode: a SCHED_IDLE busy loop per CPU, so that no CPU halts (runtime.idle)
    auth_key_file: str = ""  # shared key (hex or raw, mode 0600): authenticate every frame (CAN FD); "" = off


limits(RuntimeOptions, bitrate="[1e3, 1e7]", startup_timeout="(0, 3600]", lockstep_timeout="(0, 60]",
       watchdog_periods="[1, 1e5]", heartbeat_period="[1e-3, 10]", max_delta_counter="[1, 14]",
       emulator_step="[0, 1]", rt_priority="[1, 99]", session_timeout="(0, 3600]")
choices(RuntimeOptions, on_drive_fault=("fault", "reenable"), on_foreign_sender=("log", "fault"))

#: most real-time emulator steps per control period (bus.emulator_step = controller.ts / N)
MAX_EMULATOR_STEPS_PER_PERIOD = 1000


def runtime_options(cfg: Config) -> RuntimeOptions:
    """The validated ``bus:`` section of ``cfg`` (ranges: configs/default.yaml)."""
    opts = build(RuntimeOptions, cfg.extra.get("bus", {}), "bus")
    ts = cfg.controller.ts
    if opts.emulator_step and ts / opts.emulator_step > MAX_EMULATOR_STEPS_PER_PERIOD:
        fail("bus.emulator_step", f"must be 0 or >= controller.ts / {MAX_EMULATOR_STEPS_PER_PERIOD} "
             f"({ts / MAX_EMULATOR_STEPS_PER_PERIOD:g} s), got {opts.emulator_step}")
    if opts.auth_key_file:
        from ..protocol.secoc import AuthKeyError, load_key

        try:
            load_key(opts.auth_key_file)  # checked before any work starts; the key is not kept
        except AuthKeyError as exc:
            fail("bus.auth_key_file", str(exc))
    return opts


def bus_guard_options(cfg: Config, opts: RuntimeOptions, mode: str) -> dict:
    """BusNode keywords: receive errors for longer than the watchdog (real time:
    ``watchdog_periods``; lock-step: ``lockstep_timeout``) = bus down; a full transmit queue
    retried within half a control period; the foreign-sender policy."""
    ts = cfg.controller.ts
    down = opts.watchdog_periods * ts if mode == "realtime" else opts.lockstep_timeout
    return {"bus_down_after": down, "tx_retry": 0.5 * ts,
            "on_foreign_sender": opts.on_foreign_sender}
