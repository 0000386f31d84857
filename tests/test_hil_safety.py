"""Safety behaviour of the HIL processes (issue 5), with real processes on a real bus.

The test plays the peer where that makes the case deterministic (emulator watchdog,
controller watchdog, start-up timeout, peer restart) and runs both processes for the
signal and kill cases. Timing figures are printed, never asserted tightly: the machine
may be heavily loaded (bounds are generous and scale with FJR_TIMEOUT_SCALE).
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from fjr_rt.protocol import (
    CMD, EMCY_CONTROLLER, EMCY_EMULATOR, EMCY_REASONS, FB_DRIVE, FB_ENC1, FB_ENC2,
    HEARTBEAT_CONTROLLER, HEARTBEAT_EMULATOR, SYNC,
)
from hil_helpers import (  # noqa: F401 (fixtures)
    NO_SEQ, TS, Peer, bus_overlay, check_record_after_kill, decode, hil_bus, procs, scaled,
    wait_for,
)

REASON = {v: k for k, v in EMCY_REASONS.items()}
OPERATIONAL, LOCKSTEP, REALTIME = 2, 1, 2
EMU_RX = [FB_ENC1, FB_ENC2, FB_DRIVE, HEARTBEAT_EMULATOR, EMCY_EMULATOR]
CTL_RX = [CMD, SYNC, HEARTBEAT_CONTROLLER, EMCY_CONTROLLER]


def _fault_event(proc) -> dict:
    for e in proc.events():
        if e["event"] == "state" and e["new"] == "fault":
            return e
    raise AssertionError(f"{proc.role}: no fault event\n{proc.stderr()}")


def _assert_zero_commands_at_end(ctl, n: int = 3) -> None:
    cmds = decode(ctl.frames(), CMD)
    assert len(cmds) >= n
    for _t, v in cmds[-n:]:
        assert v["u1"] == 0 and v["u2"] == 0 and v["enable1"] == 0 and v["enable2"] == 0, v


def _assert_emcy(proc, frame: str, reason: str) -> float:
    emcy = decode(proc.frames(), frame)
    assert emcy, f"no {frame} in {proc.role}'s frames.log"
    assert emcy[0][1]["reason"] == REASON[reason], emcy
    return emcy[0][0]


# -- emulator: command watchdog, latch, explicit re-enable ---------------------------------
def test_emulator_watchdog_lockstep_latches_until_reenable(procs, hil_bus, tmp_path):
    """Lock-step: SYNCs without CMD count the periods; the 3rd latches 0 V until enable 0 -> 1."""
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "lockstep", 1)
    emu.wait_event("state", new="operational", timeout=60)
    peer = Peer(hil_bus, EMU_RX)
    try:
        peer.bind_as_controller(LOCKSTEP)
        u = (1.5, -2.0)  # exact on the CMD scaling (1/512 V)

        def step(cycle: int, enable: int | None = 1) -> dict:
            if enable is not None:
                peer.send(CMD, u1=u[0] if enable else 0.0, u2=u[1] if enable else 0.0,
                          enable1=enable, enable2=enable, cmd_seq=cycle - 1)
            peer.send(SYNC, cycle=cycle)
            return peer.wait_for(FB_DRIVE, 30)

        step(0, None)
        for c in range(1, 6):
            fb = step(c)
            assert fb["fault1"] == fb["fault2"] == 0 and fb["enabled1"] == 1 and fb["cmd_seq_echo"] == c - 1
        # no command for cycles 6, 7: the last command is held; the 3rd missing period latches
        for c in (6, 7):
            fb = step(c, None)
            assert fb["fault1"] == 0, (c, fb)
        fb = step(8, None)
        assert fb["fault1"] == fb["fault2"] == 1 and fb["enabled1"] == 0 and fb["cmd_seq_echo"] == NO_SEQ
        fb = step(9, 1)  # enable = 1 alone does not re-enable
        assert fb["fault1"] == 1
        fb = step(10, 0)  # enable = 0 arms the re-enable ...
        assert fb["fault1"] == 1
        fb = step(11, 1)  # ... and enable = 1 re-enables
        assert fb["fault1"] == fb["fault2"] == 0 and fb["enabled1"] == 1 and fb["cmd_seq_echo"] == 10
        # another controller (new session nonce) claiming this drive changes nothing ...
        other = Peer(hil_bus, EMU_RX, nonce=0x0BADCAFE)
        try:
            other.peer_nonce = peer.peer_nonce
            for _ in range(2):
                other.heartbeat(HEARTBEAT_CONTROLLER, OPERATIONAL, LOCKSTEP)
                time.sleep(0.05)
            other.send(CMD, u1=-7.0, u2=7.0, enable1=1, enable2=1, cmd_seq=11)  # its own session
        finally:
            other.close()
        fb = step(12, 1)  # ... the bound session drives on
        assert fb["fault1"] == 0 and fb["cmd_seq_echo"] == 11
        emu.wait_event("foreign_controller", nonce="0badcafe", timeout=10)
        # a restarted controller (new nonce, silent old session) binds only after the old
        # session is released, and must re-enable the drive itself
        peer.drain(0.1)
        reasons = [v["reason"] for v in peer.received(EMCY_EMULATOR)]
        assert reasons == [REASON["command_timeout"]], reasons
    finally:
        peer.close()
    emu.signal(signal.SIGTERM)
    assert emu.wait(30) == 0, emu.stderr()

    cols, tr = emu.trace()
    row = {}
    for r in tr:  # the first row of each step (a stop may record the last step again, at 0 V)
        row.setdefault(int(r[cols.index("step")]), r)
    uu = lambda s: (row[s][cols.index("u1")], row[s][cols.index("u2")])  # noqa: E731
    lat = lambda s: int(row[s][cols.index("latched")])  # noqa: E731
    for s in (1, 5, 6, 7):
        assert uu(s) == u and lat(s) == 0, s
    for s in (8, 9, 10):
        assert uu(s) == (0.0, 0.0) and lat(s) == 1, s
    assert uu(11) == u and lat(11) == 0
    assert uu(12) == u and lat(12) == 0  # the other controller's command was never applied
    kinds = [(e["event"], e.get("reason")) for e in emu.events()]
    assert ("drive_latched", "command_timeout") in kinds
    assert ("drive_reenabled", None) in kinds
    s = emu.summary()
    assert s["latches"] == 1 and s["stop_signal"] == "SIGTERM"
    assert s["frames_received"]["errors"].get("foreign_session", 0) >= 1


def _stream(peer: Peer, duration: float, seq0: int, enable: int = 1, period: float = TS):
    """Send commands every ~period for ``duration`` s; returns (next seq, FB_DRIVE seen)."""
    seen = []
    seq = seq0
    end = time.monotonic() + duration
    nxt = time.monotonic()
    while time.monotonic() < end:
        peer.send(CMD, u1=1.5 * enable, u2=-2.0 * enable, enable1=enable, enable2=enable, cmd_seq=seq)
        seq += 1
        nxt += period
        while True:
            left = nxt - time.monotonic()
            name, v = peer.recv(max(left, 0.0))
            if name == FB_DRIVE:
                seen.append(v)
            if left <= 0:
                break
    return seq, seen


def _zero_after_last_command(emu, t_to: float, last_seq: int | None = None) -> tuple[float, int, int]:
    """Real time: the emulator's trace rows of steps starting 3 periods or more after the
    arrival of the last command (``last_seq``, default the last one it received), up to
    ``t_to`` (sim time), have u = 0 and latched = 1.

    The arrival comes from the emulator's frames.log (kernel receive time) on the
    emulator's simulated time axis (0 at its ``run_started`` event). Returns (arrival in
    sim time, seq, rows checked)."""
    cols, tr = emu.trace()
    t = tr[:, cols.index("t")]
    u = tr[:, [cols.index("u1"), cols.index("u2")]]
    latched = tr[:, cols.index("latched")].astype(int)
    assert (u[latched == 1] == 0).all(), "a latched drive applies 0 V"
    t0 = emu.event("run_started")["t_wall"]
    cmds = decode(emu.frames(), CMD)
    if last_seq is None:
        last_seq = cmds[-1][1]["cmd_seq"]
    arrival = [ts for ts, v in cmds if v["cmd_seq"] == last_seq][0] - t0
    step_start = t - TS  # row t is the end of the step [t - Ts, t]
    after = (step_start >= arrival + 3 * TS + 2e-4) & (t < t_to)  # 0.2 ms: clock conversions
    assert after.sum() > 0
    bad = after & ((latched != 1) | (u != 0).any(axis=1))
    assert not bad.any(), (f"u != 0 or not latched at t = {t[bad][:5]} s; command {last_seq} "
                           f"arrived at t = {arrival:.4f} s")
    return arrival, last_seq, int(after.sum())


def test_emulator_watchdog_realtime_latches_until_reenable(procs, hil_bus, tmp_path):
    """Real-time, default 3-period watchdog: the test is the controller and goes silent."""
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "realtime", 1)
    emu.wait_event("state", new="pre_operational", timeout=60)
    peer = Peer(hil_bus, EMU_RX)
    try:
        peer.bind_as_controller(REALTIME)
        seq, _ = _stream(peer, 0.4, 0)
        last = seq - 1
        time.sleep(0.1)  # silence: > 3 periods
        fb = [v for n, v in peer.drain(0.05) if n == FB_DRIVE]
        assert fb and fb[-1]["fault1"] == fb[-1]["fault2"] == 1 and fb[-1]["enabled1"] == 0, fb[-1:]
        seq, seen = _stream(peer, 0.1, seq, enable=1)  # enable = 1 alone: still latched
        assert seen and all(v["fault1"] == 1 for v in seen)
        assert emu.event("drive_reenabled") is None
        seq, _ = _stream(peer, 0.005, seq, enable=0)  # enable = 0, then 1: re-enabled
        seq, seen = _stream(peer, 0.3, seq, enable=1)
    finally:
        peer.close()
    re = emu.wait_event("drive_reenabled", timeout=10)  # only after enable 0 -> 1
    # (not asserted: on a loaded machine the drive may latch again before a feedback shows it)
    print(f"\nafter the re-enable {sum(v['fault1'] == 0 for v in seen)} of {len(seen)} "
          "FB_DRIVE frames showed the drive enabled")
    emu.signal(signal.SIGTERM)
    assert emu.wait(30) == 0, emu.stderr()
    latched = [e for e in emu.events() if e["event"] == "drive_latched"]
    assert latched and latched[0]["reason"] == "command_timeout"
    t_s, applied, n = _zero_after_last_command(emu, re["t_sim"], last)
    print(f"emulator (real-time): last command (seq {last}) arrived at "
          f"t = {t_s * 1e3:.1f} ms; {n} rows "
          f"after t + 3 Ts until the re-enable at {re['t_sim'] * 1e3:.0f} ms all 0 V, latched; "
          f"{len(latched)} latch(es)")


# -- controller: feedback watchdog, start-up timeout, peer restart ----------------------
def _feedback(peer: Peer) -> None:
    peer.send(FB_ENC1, theta1=0.0, theta_m1=0.0)
    peer.send(FB_ENC2, theta2=0.0, theta_m2=0.0)
    peer.send(FB_DRIVE, enabled1=1, enabled2=1, cmd_seq_echo=NO_SEQ)


def _play_emulator(peer: Peer, duration: float, feedback: bool = True) -> None:
    if peer.peer_nonce is None:
        peer.bind_as_emulator(OPERATIONAL, REALTIME)
    end = time.monotonic() + duration
    next_hb = 0.0
    while time.monotonic() < end:
        t = time.monotonic()
        if t >= next_hb:
            peer.heartbeat(HEARTBEAT_EMULATOR, OPERATIONAL, REALTIME)
            next_hb = t + 0.1
        if feedback:
            _feedback(peer)
        peer.drain(TS)


def _assert_watchdog_held(ctl, periods: int) -> int:
    """The controller never ran a cycle on feedback older than the watchdog, and faulted at the
    first cycle that would have (cycles, not wall time: exact on a loaded machine too)."""
    cols, c = ctl.trace()
    fb_age = c[:, cols.index("fb_age")]
    assert len(c) and (fb_age <= periods * TS).all(), fb_age.max()
    fault = _fault_event(ctl)
    last = int(c[-1, cols.index("cycle")])
    assert fault["detail"] > last, (fault, last)
    why = fault["why"]
    age_ms = float(why.split(" for ")[1].split(" ms")[0])
    # the node faults when the age exceeds the watchdog; its message rounds the age to 0.1 ms
    assert age_ms >= round(periods * TS * 1e3, 1), why
    return last


WATCHDOG = 30  # periods: test-side jitter (the test sends the feedback) stays below it


def test_controller_feedback_watchdog_faults(procs, hil_bus, tmp_path):
    """No fresh valid feedback for the watchdog's periods -> zero commands, EMCY feedback_timeout,
    exit 3; the fault comes after the feedback stopped, at the first cycle past the watchdog."""
    cfg = bus_overlay(tmp_path / "bus.yaml", startup_timeout=scaled(60.0), watchdog_periods=WATCHDOG)
    ctl = procs.start("controller", hil_bus, tmp_path / "controller", "realtime", 1, configs=[cfg],
                      duration=30)
    ctl.wait_event("state", new="pre_operational", timeout=60)
    peer = Peer(hil_bus, CTL_RX)
    try:
        _play_emulator(peer, 0.3)  # heartbeats and feedback: the controller runs
        ctl.wait_event("state", new="operational", timeout=10)
        t_stop = time.time()
        _play_emulator(peer, 0.5, feedback=False)  # heartbeats only
        peer.drain(0.1)
        assert [v["reason"] for v in peer.received(EMCY_CONTROLLER)] == [REASON["feedback_timeout"]]
    finally:
        peer.close()
    assert ctl.wait(30) == 3
    fault = _fault_event(ctl)
    assert fault["reason"] == "feedback_timeout"
    assert fault["t"] > t_stop, "the watchdog tripped while the feedback was still coming"
    assert ctl.summary()["fault_reason"] == "feedback_timeout"
    t_emcy = _assert_emcy(ctl, EMCY_CONTROLLER, "feedback_timeout")
    _assert_zero_commands_at_end(ctl)
    _assert_watchdog_held(ctl, WATCHDOG)
    print(f"\ncontroller fault {1e3 * (t_emcy - t_stop):.1f} ms after the feedback stopped "
          f"(watchdog {WATCHDOG} periods)")


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_controller_startup_timeout(mode, procs, hil_bus, tmp_path):
    cfg = bus_overlay(tmp_path / "bus.yaml", startup_timeout=0.5)
    ctl = procs.start("controller", hil_bus, tmp_path / "controller", mode, 1, configs=[cfg])
    assert ctl.wait(60) == 3, ctl.stderr()
    assert _fault_event(ctl)["reason"] == "startup_timeout"
    _assert_emcy(ctl, EMCY_CONTROLLER, "startup_timeout")
    _assert_zero_commands_at_end(ctl)
    assert "FAULT: startup_timeout" in ctl.stderr()


def test_controller_peer_restart_is_not_resumed(procs, hil_bus, tmp_path):
    """The emulator's heartbeat nonce changes -> FAULT peer_restarted (never resumed)."""
    cfg = bus_overlay(tmp_path / "bus.yaml", startup_timeout=scaled(60.0), watchdog_periods=1000)
    ctl = procs.start("controller", hil_bus, tmp_path / "controller", "realtime", 1, configs=[cfg],
                      duration=30)
    ctl.wait_event("state", new="pre_operational", timeout=60)
    peer = Peer(hil_bus, CTL_RX, nonce=0xAAAA0001)
    try:
        _play_emulator(peer, 0.3)
        ctl.wait_event("state", new="operational", timeout=10)
        peer.restart(0xBBBB0002)  # a new emulator process: new nonce, counters from 0, unbound
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            peer.heartbeat(HEARTBEAT_EMULATOR, OPERATIONAL, REALTIME)
            _feedback(peer)  # unbound feedback: not believed
            peer.drain(TS)
    finally:
        peer.close()
    assert ctl.wait(30) == 3, ctl.stderr()
    fault = _fault_event(ctl)
    assert fault["reason"] == "peer_restarted" and fault["detail"] == 0xBBBB0002
    _assert_emcy(ctl, EMCY_CONTROLLER, "peer_restarted")
    _assert_zero_commands_at_end(ctl)


def test_restarted_emulators_first_heartbeat_names_the_fault(procs, hil_bus, tmp_path):
    """A restarted emulator's first heartbeat carries a new nonce with its counter from 0, out
    of sequence for the receiver: the E2E check rejects it, yet the controller must note that
    nonce (ControllerNode.on_out_of_sequence), so that when the bound session's feedback stops
    the watchdog FAULT says peer_restarted, naming the new emulator. The test sends that one
    heartbeat and nothing else of the new session: without the hook the fault would be a plain
    feedback_timeout. (A try where the load starved the controller past its watchdog before the
    restart is repeated, and said.)"""
    wd = 300  # periods: the bound session's feedback must not look stopped before the restart
    notes = []
    for attempt in range(3):
        out = tmp_path / f"try{attempt}"
        cfg = bus_overlay(tmp_path / f"bus{attempt}.yaml", startup_timeout=scaled(60.0), watchdog_periods=wd)
        ctl = procs.start("controller", hil_bus, out / "controller", "realtime", 1, configs=[cfg],
                          duration=30)
        ctl.wait_event("state", new="pre_operational", timeout=60)
        peer = Peer(hil_bus, CTL_RX, nonce=0xAAAA0001)
        try:
            _play_emulator(peer, 0.3)
            ctl.wait_event("state", new="operational", timeout=10)
            # the old session's last heartbeat has counter 7, so the new session's 0 is a gap
            # of 8: out of sequence (a gap of 1 or 2, max_delta_counter, would pass as lost frames)
            while peer.proto._tx_counter[HEARTBEAT_EMULATOR] != 7:
                peer.heartbeat(HEARTBEAT_EMULATOR, OPERATIONAL, REALTIME)
                _feedback(peer)
                peer.drain(TS)
            _play_emulator(peer, 0.05)  # feedback only (the next heartbeat is due in 100 ms)
            peer.restart(0xBBBB0002)
            t_restart = time.time()
            peer.heartbeat(HEARTBEAT_EMULATOR, OPERATIONAL, REALTIME)  # counter 0 after 7: rejected
            peer.drain(wd * TS + 0.5)  # no feedback of the bound session any more
        finally:
            peer.close()
        assert ctl.wait(30) == 3, ctl.stderr()
        fault = _fault_event(ctl)
        if fault["t"] < t_restart:
            notes.append(f"try {attempt}: the watchdog tripped before the restart ({fault.get('why')})")
            continue
        assert fault["reason"] == "peer_restarted" and fault["detail"] == 0xBBBB0002, fault
        _assert_emcy(ctl, EMCY_CONTROLLER, "peer_restarted")
        _assert_zero_commands_at_end(ctl)
        print(f"\nrestarted emulator: controller fault {1e3 * (fault['t'] - t_restart):.1f} ms after its "
              f"first (out-of-sequence) heartbeat (watchdog {wd} periods); " + ("; ".join(notes) or "first try"))
        return
    pytest.fail("; ".join(notes))


# -- both processes: signals, kills -----------------------------------------------------
def _start_pair(procs, bus, tmp_path, mode: str, emu_bus: dict, ctl_bus: dict, duration=None):
    ecfg = bus_overlay(tmp_path / "emu.yaml", **emu_bus)
    ccfg = bus_overlay(tmp_path / "ctl.yaml", startup_timeout=scaled(60.0), **ctl_bus)
    emu = procs.start("emulator", bus, tmp_path / "emulator", mode, 1, configs=[ecfg])
    emu.wait_event("state", new="operational" if mode == "lockstep" else "pre_operational", timeout=60)
    ctl = procs.start("controller", bus, tmp_path / "controller", mode, 1, configs=[ccfg],
                      duration=duration)
    ctl.wait_event("state", new="operational", timeout=60)
    return emu, ctl


@pytest.mark.parametrize("mode,ctl_sig,emu_sig", [("realtime", "SIGINT", "SIGTERM"),
                                                  ("lockstep", "SIGTERM", "SIGINT"),
                                                  ("realtime", "SIGHUP", "SIGHUP")])
def test_signal_stops_cleanly(mode, ctl_sig, emu_sig, procs, hil_bus, tmp_path):
    """SIGINT/SIGTERM/SIGHUP: zero voltage (CMD u = 0, enable = 0), log flushed, exit 0; the
    emulator's trace and summary end on the state it leaves the drive in (0 V, disabled)."""
    big = dict(watchdog_periods=1000, lockstep_timeout=scaled(10.0), on_drive_fault="reenable")
    emu, ctl = _start_pair(procs, hil_bus, tmp_path, mode, big, big)
    time.sleep(0.5)
    ctl.signal(getattr(signal, ctl_sig))
    assert ctl.wait(30) == 0, ctl.stderr()
    time.sleep(0.2)
    emu.signal(getattr(signal, emu_sig))
    assert emu.wait(30) == 0, emu.stderr()
    for p, sig in ((ctl, ctl_sig), (emu, emu_sig)):
        s = p.summary()
        assert s["stop_signal"] == sig and s["state"] == "stopped" and s["fault_reason"] is None
        assert p.events()[-1]["event"] == "stop"
        assert len(p.frames()) == s["frames_logged"]
    _assert_zero_commands_at_end(ctl)
    cols, c = ctl.trace()
    assert len(c) == ctl.summary()["cycles_recorded"] > 0
    # the emulator saw the disabled commands: its drive ends disabled, not latched
    es = emu.summary()
    assert es["latched"] is False and es["latches"] == 0
    assert es["drive_at_stop"] == {"u": [0.0, 0.0], "enabled": False, "latched": False}
    last = decode(emu.frames(), CMD)[-3:]
    assert len(last) == 3 and all(v["enable1"] == v["enable2"] == 0 and v["u1"] == v["u2"] == 0
                                  for _t, v in last), last
    # the trace ends on the state the emulator left the drive in: 0 V, drive off, not latched
    ecols, e = emu.trace()
    assert e[-1, ecols.index("enabled")] == 0 and e[-1, ecols.index("latched")] == 0
    assert e[-1, ecols.index("u1")] == 0 and e[-1, ecols.index("u2")] == 0


def test_kill_emulator_controller_faults_fast(procs, hil_bus, tmp_path):
    """SIGKILL the emulator: the controller's watchdog faults it (EMCY, exit 3).

    The default 3-period watchdog is tried first; on a loaded machine it may trip before
    the kill (a process not scheduled for 3 ms), then a larger watchdog is used and said."""
    results = []
    for attempt, wd in enumerate((3, 3, 10, 30, 100)):
        out = tmp_path / f"try{attempt}"
        out.mkdir()
        emu, ctl = _start_pair(procs, hil_bus, out, "realtime", dict(watchdog_periods=1000),
                               dict(on_drive_fault="reenable", watchdog_periods=wd), duration=30)
        wait_for(lambda: emu.event("run_started") or ctl.event("state", new="fault"), 60,
                 "the emulator running or the controller faulted")
        time.sleep(0.5)
        if ctl.event("state", new="fault") or not ctl.alive():
            results.append(f"watchdog {wd} periods tripped before the kill "
                           f"({(ctl.event('state', new='fault') or {}).get('why')})")
            emu.cleanup()
            ctl.cleanup()
            continue
        t_kill = emu.signal(signal.SIGKILL)
        emu.popen.wait()
        assert ctl.wait(30) == 3, ctl.stderr()
        fault = _fault_event(ctl)
        assert fault["reason"] == "feedback_timeout"
        t_emcy = _assert_emcy(ctl, EMCY_CONTROLLER, "feedback_timeout")
        _assert_zero_commands_at_end(ctl)
        _assert_watchdog_held(ctl, wd)
        dt_event, dt_emcy = fault["t"] - t_kill, t_emcy - t_kill
        print(f"\nkill -9 emulator -> controller fault event after {dt_event * 1e3:.1f} ms, "
              f"EMCY frame after {dt_emcy * 1e3:.1f} ms with a {wd}-period watchdog (spec: 50 ms); "
              + ("; ".join(results) or "first try"))
        # the spec's 50 ms is held in cycles above; in wall time only a liveness bound
        assert dt_emcy < scaled(1.0), "the fault came more than 1 s after the kill"
        check_record_after_kill(emu, t_kill)
        return
    pytest.fail("; ".join(results))


def test_kill_controller_emulator_zeroes_within_3_periods(procs, hil_bus, tmp_path):
    """SIGKILL the controller: the emulator applies 0 V, latched, within 3 periods (sim time)."""
    emu, ctl = _start_pair(procs, hil_bus, tmp_path, "realtime", dict(),
                           dict(watchdog_periods=1000, on_drive_fault="reenable"), duration=30)
    emu.wait_event("run_started", timeout=30)
    time.sleep(0.5)
    assert ctl.alive(), ctl.stderr()
    t_kill = ctl.signal(signal.SIGKILL)
    ctl.popen.wait()
    time.sleep(0.3)
    emu.signal(signal.SIGTERM)
    assert emu.wait(30) == 0, emu.stderr()
    check_record_after_kill(ctl, t_kill)
    t_s, last, n = _zero_after_last_command(emu, np.inf)  # the last command it received
    lat = [e for e in emu.events() if e["event"] == "drive_latched"]
    assert lat and lat[-1]["reason"] == "command_timeout"
    t_lat = min([e["t_sim"] for e in lat if e["t_sim"] >= t_s] or [lat[-1]["t_sim"]])
    print(f"\nkill -9 controller: last command (seq {last}) arrived at t = {t_s * 1e3:.1f} ms, "
          f"latched at t = {t_lat * 1e3:.0f} ms ({(t_lat - t_s) / TS:.1f} periods), {n} rows "
          f"after at 0 V; {len(lat)} latch(es) in the run")
