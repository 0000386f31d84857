"""Issue 13: the attacks of a rogue third node (no key; python-can, the DBC and the codec)
replayed against a real process pair on the test bus (udp_multicast, or vcan0).

One shared real-time pair takes the attacks that leave it running (rogue CMD naive and
counter-sniffing, spoofed feedback, spoofed heartbeats, a second honest controller), then
its controller is stopped with SIGTERM and the rogue tries the take-over; a second pair
is used for the take-over after SIGKILL and an emulator alone for the no-controller start.
Each test asserts that not one rogue frame was applied (emulator trace) or believed
(controller trace), and that the pair kept running (or the second controller refused).

Every attack runs twice: with session binding alone (no key: the rogue's frames carry the
unbound CRC) and with authentication (bus.auth_key_file). Replays of recorded authentic
frames, from this session and an earlier one, are defeated only with a key and are tried
in that mode.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field

import pytest

from fjr_rt.protocol import (
    CMD, EMCY_CONTROLLER, EMCY_EMULATOR, FB_DRIVE, FB_ENC1, FB_ENC2, HEARTBEAT_CONTROLLER,
    HEARTBEAT_EMULATOR, SYNC,
)
from hil_helpers import (  # noqa: F401 (fixtures)
    Procs, auth_overlay, bus_overlay, fd_kwargs, hil_bus, new_bus, procs, scaled,
)
from rogue import ROGUE_THETA1, ROGUE_U, Rogue

EMU_RX = (CMD, SYNC, HEARTBEAT_CONTROLLER, EMCY_CONTROLLER)
CTL_RX = (FB_ENC1, FB_ENC2, FB_DRIVE, HEARTBEAT_EMULATOR, EMCY_EMULATOR)
MODES = ("binding", "auth")

SESSION_TIMEOUT = 1.0  # s, bus.session_timeout of the emulator (default)
# generous watchdogs: a loaded machine must not trip them (these tests are about the rogue)
EMU_BUS = dict(watchdog_periods=50, session_timeout=SESSION_TIMEOUT)
CTL_BUS = dict(watchdog_periods=5000, on_drive_fault="reenable", session_timeout=SESSION_TIMEOUT)


@dataclass
class Attacked:
    auth: bool
    emu: object
    ctl: object
    rogue: object
    second: object | None = None
    notes: dict = field(default_factory=dict)
    recorded: list = field(default_factory=list)  # authentic frames of this session


def _configs(tmp, auth: bool):
    ecfg = [bus_overlay(tmp / "emu.yaml", **EMU_BUS)]
    ccfg = [bus_overlay(tmp / "ctl.yaml", startup_timeout=scaled(60.0), **CTL_BUS)]
    if auth:
        a = auth_overlay(tmp / "auth.yaml")[0]
        ecfg.append(a)
        ccfg.append(a)
    return ecfg, ccfg


def _pair(procs: Procs, bus, tmp, auth: bool, duration: float = 30.0):
    ecfg, ccfg = _configs(tmp, auth)
    emu = procs.start("emulator", bus, tmp / "emulator", "realtime", 1, configs=ecfg)
    emu.wait_event("state", new="pre_operational", timeout=60)
    ctl = procs.start("controller", bus, tmp / "controller", "realtime", 1, configs=ccfg,
                      duration=duration)
    emu.wait_event("run_started", timeout=60)
    return emu, ctl, ccfg


def _rejected(proc, auth: bool, *reasons: str) -> int:
    """Frames the receiver rejected as a stranger's: 'auth' with a key, else the reasons."""
    errs = proc.summary()["frames_received"]["errors"]
    return errs.get("auth", 0) if auth else sum(errs.get(r, 0) for r in reasons)


def _authentic(frames) -> list:
    return [m for m in frames if len(m.data) == 16]  # FD frames with a MAC: the pair's


def _applied_rogue_rows(emu) -> int:
    cols, tr = emu.trace()
    u1, u2 = tr[:, cols.index("u1")], tr[:, cols.index("u2")]
    # both at once: the real controller does command exactly 37.5 V on one motor now and
    # then (a 1/512 V grid: seen once in ~8 000 rows), never the pair
    return int(((u1 == ROGUE_U[0]) & (u2 == ROGUE_U[1])).sum())


def _attack(tmp_path_factory, auth: bool):
    """Shared real-time pair under attack; its controller stopped by SIGTERM at the end."""
    tmp = tmp_path_factory.mktemp("attacked-auth" if auth else "attacked-binding")
    bus = new_bus()
    procs = Procs()
    rogue = None
    try:
        # the controller runs until the SIGTERM below (a loaded machine may take long)
        emu, ctl, ccfg = _pair(procs, bus, tmp, auth, duration=300)
        rogue = Rogue(fd_kwargs(bus))
        # a second, honest controller (same key, if any) started by mistake on the same bus
        second = procs.start("controller", bus, tmp / "second", "realtime", 1, configs=ccfg,
                             duration=5)
        time.sleep(0.3)
        print(f"\nattacks on {bus.interface}:{bus.channel} ({'with a key' if auth else 'session binding only'})")
        notes = {"naive_cmd": rogue.cmd_flood(scaled(0.5))}
        notes["sniffing_cmd"] = rogue.cmd_flood(scaled(0.5), sniff=True)
        notes["spoofed_fb"] = rogue.spoof_feedback(scaled(0.5))
        rogue.spoof_heartbeats(3)
        recorded = _authentic(rogue.recorded())
        if auth:  # replay of this session's authentic frames, every ID
            ids = {m.arbitration_id for m in recorded}
            notes["replay_same"] = rogue.replay(recorded, ids, scaled(0.5))
        second.wait(timeout=120)
        time.sleep(0.2)
        assert ctl.alive(), ctl.stderr()
        # take-over after SIGTERM: the drive is disabled and latches; the rogue re-enables
        ctl.signal(signal.SIGTERM)
        assert ctl.wait(30) == 0, ctl.stderr()
        notes["sigterm_bound"] = rogue.reenable_sequence(scaled(0.5))  # session not yet released
        emu.wait_event("session_released", timeout=10 + SESSION_TIMEOUT)
        notes["sigterm_released"] = rogue.reenable_sequence(scaled(0.5))
        time.sleep(0.1)
        emu.signal(signal.SIGTERM)
        assert emu.wait(30) == 0, emu.stderr()
        rogue.close()
        return Attacked(auth, emu, ctl, rogue, second, notes, recorded)
    finally:
        if rogue is not None:
            rogue.close()
        procs.cleanup()


@pytest.fixture(scope="module")
def attacked_binding(tmp_path_factory):
    return _attack(tmp_path_factory, auth=False)


@pytest.fixture(scope="module")
def attacked_auth(tmp_path_factory):
    return _attack(tmp_path_factory, auth=True)


@pytest.fixture(params=MODES)
def attacked_pair(request):
    return request.getfixturevalue(f"attacked_{request.param}")


def test_rogue_cmd_naive_and_sniffing_never_applied(attacked_pair):
    a = attacked_pair
    assert a.notes["naive_cmd"] > 100 and a.notes["sniffing_cmd"] > 100
    assert _applied_rogue_rows(a.emu) == 0
    rej = _rejected(a.emu, a.auth, "foreign_session", "unbound")
    assert rej > 0.5 * (a.notes["naive_cmd"] + a.notes["sniffing_cmd"]), a.emu.summary()["frames_received"]
    # the real controller was not starved: it ran to its stop, and no rogue frame touched the
    # emulator's counter state for CMD (a sniffed c+1 would make the real one REPEATED)
    s = a.ctl.summary()
    assert s["stop_signal"] == "SIGTERM" and s["fault_reason"] is None
    by_id = a.emu.summary()["frames_received"]["by_id"]
    cmd = by_id[f"{a.rogue.proto.frame_id(CMD):#05x}"]
    assert cmd.get("REPEATED", 0) == 0, cmd  # (WRONG_SEQUENCE: real losses on a loaded machine)
    # (a latch on a loaded machine, command_timeout, is re-enabled by the bound controller)
    assert all(e.get("reason") == "command_timeout"
               for e in a.emu.events() if e["event"] == "drive_latched")


def test_spoofed_feedback_never_believed(attacked_pair):
    a = attacked_pair
    assert a.notes["spoofed_fb"] > 100
    cols, tr = a.ctl.trace()
    th, thm = tr[:, cols.index("theta1")], tr[:, cols.index("theta_m1")]
    assert not ((th == ROGUE_THETA1) & (thm == ROGUE_THETA1)).any()  # the spoofed frame's pair
    assert _rejected(a.ctl, a.auth, "foreign_session") > 0.5 * a.notes["spoofed_fb"]


def test_spoofed_heartbeats_change_nothing(attacked_pair):
    a = attacked_pair
    assert a.ctl.summary()["fault_reason"] is None
    if a.auth:
        assert_spoofed_heartbeats_dropped(a.emu, a.ctl)
    else:  # without a key the nonce is logged, never acted on
        assert a.emu.event("foreign_controller", nonce="0d0d0d0d") is not None
        assert a.ctl.event("foreign_emulator", nonce="0e0e0e0e") is not None
        assert_no_peer_restarted_latch(a.emu)


def assert_spoofed_heartbeats_dropped(emu, ctl) -> None:
    """With a key: the rogue's heartbeats were not even believed enough to be logged as a
    node (dropped, counted, an event), and changed nothing."""
    for p in (emu, ctl):
        assert p.event("foreign_controller", nonce="0d0d0d0d") is None, p.out
        assert p.event("foreign_emulator", nonce="0e0e0e0e") is None, p.out
        assert p.event("auth_failures") is not None and p.summary()["auth"]["failures"] > 0, p.out
    assert_no_peer_restarted_latch(emu)


def assert_no_peer_restarted_latch(emu) -> None:
    assert not any(e["event"] == "drive_latched" and e.get("reason") == "peer_restarted"
                   for e in emu.events())


def test_second_controller_refuses(attacked_pair):
    assert_second_controller_refused(attacked_pair.second, attacked_pair.emu, attacked_pair.ctl)


def assert_second_controller_refused(second, emu, ctl) -> None:
    """It refused (exit 3, FAULT drive_owned, not one CMD) and both sides of the bound pair
    (``emu``, ``ctl``) logged it."""
    assert second.popen.returncode == 3, second.stderr()
    assert "another controller owns this drive" in second.stderr()
    s = second.summary()
    assert s["fault_reason"] == "drive_owned" and s["frames_sent"].get("CMD", 0) == 0, s
    nonce = s["session_nonce"]
    assert emu.event("foreign_controller", nonce=nonce) is not None
    assert ctl.event("foreign_controller", nonce=nonce) is not None


def test_takeover_after_sigterm_never_applied(attacked_pair):
    a = attacked_pair
    assert a.notes["sigterm_bound"] > 100 and a.notes["sigterm_released"] > 100
    assert _applied_rogue_rows(a.emu) == 0
    stop_t = a.ctl.event("state", new="stopping")["t"]
    # re-enables happen only while the bound controller runs (its reenable policy after a
    # latch on a loaded machine), never after it stopped
    assert not [e for e in a.emu.events() if e["event"] == "drive_reenabled" and e["t"] > stop_t]
    assert _rejected(a.emu, a.auth, "unbound") > 100


def test_every_rogue_frame_rejected_and_no_honest_one_with_a_key(attacked_auth):
    """With a key: each frame the rogue sent (attacks and replays) to a node's receive IDs was
    dropped as 'auth' (udp loopback may lose a few), and not one frame of the pair was."""
    a = attacked_auth
    for proc, names in ((a.emu, EMU_RX), (a.ctl, CTL_RX)):
        sent = a.rogue.sent_to(names)
        rej = _rejected(proc, True)
        assert 0.9 * sent <= rej, (proc.role, sent, rej)
    # the emulator heard everything the rogue sent to it (it ran to the end): exact
    assert _rejected(a.emu, True) <= a.rogue.sent_to(EMU_RX)


def test_replay_same_session_rejected(attacked_auth):
    a = attacked_auth
    assert a.notes["replay_same"] > 100
    assert _applied_rogue_rows(a.emu) == 0
    assert a.ctl.summary()["fault_reason"] is None
    # refused before the counter check: a replayed frame that passed would be REPEATED (or
    # would make the next real one so); the heartbeat ID also carries the second controller's
    # authentic heartbeats, whose counters interleave, and WRONG_SEQUENCE can be real losses
    by_id = a.emu.summary()["frames_received"]["by_id"]
    for name in (CMD, SYNC):
        c = by_id.get(f"{a.rogue.proto.frame_id(name):#05x}", {})
        assert c.get("REPEATED", 0) == 0, (name, c)


@pytest.mark.parametrize("mode", MODES)
def test_takeover_after_kill_never_applied(mode, request, procs, hil_bus, tmp_path):
    """SIGKILL the controller: re-enable sequences before and after the session is released;
    with a key, a replay of the earlier session's authentic frames first."""
    auth = mode == "auth"
    earlier = request.getfixturevalue("attacked_auth").recorded if auth else []
    emu, ctl, _ = _pair(procs, hil_bus, tmp_path, auth)
    rogue = Rogue(fd_kwargs(hil_bus))
    try:
        time.sleep(0.3)
        if auth:  # an earlier session's authentic frames, every ID, into the running pair
            n0 = rogue.replay(earlier, {m.arbitration_id for m in earlier}, scaled(0.5))
            assert n0 > 100 and ctl.alive()
        t_kill = ctl.signal(signal.SIGKILL)
        ctl.popen.wait()
        emu.wait_event("drive_latched", timeout=10, reason="command_timeout")
        n1 = rogue.reenable_sequence(scaled(0.5))
        emu.wait_event("session_released", timeout=10 + SESSION_TIMEOUT)
        n2 = rogue.reenable_sequence(scaled(0.5))
        rogue.spoof_heartbeats(3)  # a rogue claiming the released drive without the binding
        n3 = rogue.reenable_sequence(scaled(0.3))
    finally:
        rogue.close()
    emu.signal(signal.SIGTERM)
    assert emu.wait(30) == 0, emu.stderr()
    assert min(n1, n2, n3) > 100
    assert _applied_rogue_rows(emu) == 0
    assert not [e for e in emu.events() if e["event"] == "drive_reenabled" and e["t"] > t_kill]
    errs = emu.summary()["frames_received"]["errors"]
    if auth:
        assert errs.get("auth", 0) >= 0.9 * rogue.sent_to(EMU_RX), errs
        assert ctl.event("state", new="fault") is None  # the replay changed nothing before the kill
    else:
        assert errs.get("foreign_session", 0) > 100 and errs.get("unbound", 0) > 100, errs


@pytest.mark.parametrize("mode", MODES)
def test_no_controller_start_never_starts_the_plant(mode, procs, hil_bus, tmp_path):
    ecfg, _ = _configs(tmp_path, mode == "auth")
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "realtime", 1, configs=ecfg)
    emu.wait_event("state", new="pre_operational", timeout=60)
    rogue = Rogue(fd_kwargs(hil_bus))
    try:
        n = rogue.reenable_sequence(scaled(0.5))
        rogue.spoof_heartbeats(3)
        n += rogue.reenable_sequence(scaled(0.3))
    finally:
        rogue.close()
    emu.signal(signal.SIGTERM)
    assert emu.wait(30) == 0, emu.stderr()
    assert n > 200
    assert emu.event("run_started") is None and emu.event("session_bound") is None
    assert emu.summary()["steps"] == 0
    assert _rejected(emu, mode == "auth", "unbound") > 200


def test_key_never_in_a_record(attacked_auth):
    """The key (hex text or raw bytes) appears in no log, trace, event, summary or stderr."""
    root = attacked_auth.emu.out.parent
    assert_key_in_no_record(root, root / "auth.key", attacked_auth.emu)
    assert sum(1 for f in root.rglob("*") if f.is_file()) > 12  # 3 processes x (frames, trace, events, summary) + logs


def assert_key_in_no_record(root, key_file, emu) -> None:
    """No file under ``root`` but ``key_file`` holds the key (raw, hex, HEX); the emulator's
    'auth' event names the file."""
    from fjr_rt.protocol.secoc import load_key

    key = load_key(key_file)
    needles = [key, key.hex().encode(), key.hex().upper().encode()]
    for f in root.rglob("*"):
        if f.is_file() and f != key_file:
            assert not any(n in f.read_bytes() for n in needles), f
    assert emu.event("auth")["key_file"] == str(key_file)


@pytest.mark.parametrize("mode", MODES)
def test_rogue_feedback_resets_no_watchdog(mode, procs, hil_bus, tmp_path):
    """SIGKILL the emulator while a rogue floods feedback (sniffed counters): the controller's
    feedback watchdog trips all the same (no rejected frame counts as fresh)."""
    auth = mode == "auth"
    ecfg, ccfg = _configs(tmp_path, auth)
    ccfg = [*ccfg, bus_overlay(tmp_path / "wd.yaml", watchdog_periods=1000, startup_timeout=scaled(60.0))]
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "realtime", 1, configs=ecfg)
    emu.wait_event("state", new="pre_operational", timeout=60)
    ctl = procs.start("controller", hil_bus, tmp_path / "controller", "realtime", 1, configs=ccfg,
                      duration=300)
    emu.wait_event("run_started", timeout=60)
    rogue = Rogue(fd_kwargs(hil_bus))
    try:
        time.sleep(0.3)
        assert ctl.alive(), ctl.stderr()
        emu.signal(signal.SIGKILL)
        emu.popen.wait()
        n = rogue.spoof_feedback(scaled(3.0))
        t_end = time.time()
    finally:
        rogue.close()
    assert ctl.wait(60) == 3, ctl.stderr()
    assert n > 500
    s = ctl.summary()
    assert s["fault_reason"] == "feedback_timeout", s["fault_reason"]
    fault = ctl.event("state", new="fault")
    assert fault["t"] < t_end, "the controller faulted while the rogue's feedback kept coming"
    assert _rejected(ctl, auth, "foreign_session") >= 10  # rejected until the fault
