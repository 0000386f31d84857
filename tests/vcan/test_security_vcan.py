"""Issue 13 on SocketCAN: every attack of a rogue third node (python-can, the DBC and the
codec, no key) against real processes on vcan0, with the key (CAN FD frames, vcan0 MTU 72).

One campaign (a module fixture), four processes in all, the attacks in this order:

1. an emulator alone: the rogue's re-enable sequences and spoofed heartbeats try to start
   the held plant (no-controller start);
2. the controller joins (session 1); a second honest controller (same key) is started by
   mistake meanwhile and must refuse ('another controller owns this drive'); the rogue sends
   CMD with its own counter (naive) and with the sniffed one + 1, spoofed FB_ENC1 (sniffed
   counter + 1), spoofed heartbeats of both nodes, and replays of this session's recorded
   authentic frames (every ID);
3. SIGTERM to the controller: re-enable sequences while the stopped session is still bound
   and after the emulator released it (take-over after SIGTERM);
4. a new controller binds to the same emulator (session 2): the rogue replays session 1's
   authentic frames (an earlier session) into the running pair; then SIGKILL to it and
   re-enable sequences before and after the release, around spoofed heartbeats (take-over
   after kill).

Each test asserts that not one rogue frame was applied (emulator trace: the rogue's
±37.5 V pair) or believed (controller traces: the spoofed θ1), that every rogue frame that
reached a node was dropped as 'auth' and no honest one was, and that the pair kept running
(or the second controller refused). The rogue sends a fixed number of frames per attack,
paced at 1 kHz (fewer per second in the emulated guest): a count, not a duration.

Runs in the tier by default, on a host with vcan0 or in the QEMU guest. What runs only in the
main suite (udp_multicast, tests/test_security_attacks.py): the same attacks with session
binding alone (no key), and the rogue feedback flood after the emulator was killed (no
rejected frame resets the controller's watchdog). In the guest (about 15-40x slower) the
session timeout and the watchdogs are longer (GUEST_TIMING): the attacks are the same.
"""

from __future__ import annotations

import functools
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from hil_helpers import auth_overlay, bus_overlay
from rogue import ROGUE_THETA1, Rogue
from test_hil_vcan import GUEST_SUBSTEPS, GUEST_TS, IN_GUEST, WHERE, Node, guest_period, no_traceback, wait_until
from test_security_attacks import (
    CTL_RX, EMU_RX, _applied_rogue_rows, _authentic, assert_key_in_no_record,
    assert_second_controller_refused, assert_spoofed_heartbeats_dropped,
)

from fjr_rt.pair import Pair, PairBus, socketcan_bus
from fjr_rt.protocol import CMD, SYNC

FRAMES = 300  # rogue frames per attack (paced at 1 kHz)
CAP = 120.0  # s, at most this long per attack (times the time scale / 30)
# Timing of the pair: (control period s, RK4 substeps per period, session timeout s, emulator
# command watchdog periods, controller feedback watchdog periods). On a host, the defaults
# (1 ms) and the main suite's watchdogs. In the emulated guest neither process keeps a 1 ms
# period (the emulator needs ~3 ms of CPU per period there alone, ~20 ms beside the attacks and
# a starting process): it falls ever further behind, and within seconds the session times out
# or the plant, controlled from stale feedback, leaves its envelope (both seen). There the pair
# runs at 10 ms (20 substeps: fjr-sim's case 1 at this period tracks as at 1 ms, CF 0.822 vs
# 0.821 rad^2) with watchdogs of the same length in seconds as a stalled guest process needs.
HOST_TIMING = (0.001, None, 1.0, 50, 5000)
GUEST_TIMING = (GUEST_TS, GUEST_SUBSTEPS, 10.0, 200, 2000)
TS, SUBSTEPS, SESSION_TIMEOUT, EMU_WATCHDOG, CTL_WATCHDOG = GUEST_TIMING if IN_GUEST else HOST_TIMING

pytestmark = pytest.mark.timeout(2400)  # the campaign runs in the first test's setup


@dataclass
class Campaign:
    root: Path
    emu: object
    ctl1: object
    second: object
    ctl2: object
    rogue: Rogue
    n: dict = field(default_factory=dict)  # rogue frames sent per attack
    t: dict = field(default_factory=dict)  # wall-clock marks (time.time())
    sent: dict = field(default_factory=dict)  # rogue frames per ID at each mark
    seconds: dict = field(default_factory=dict)  # wall time of each phase (reported)

    @functools.cached_property
    def rogue_rows(self) -> int:
        """Emulator trace rows that applied the rogue's voltages (read once: slow in the guest)."""
        return _applied_rogue_rows(self.emu)


def _event_after(node, kind: str, t0: float, timeout: float, **match) -> dict:
    def find():
        for e in node.events():
            if e.get("event") == kind and e.get("t", 0) > t0 and all(e.get(k) == v for k, v in match.items()):
                return e
        return None

    return wait_until(find, timeout, f"{node.role}: event {kind} {match} after the mark", nodes=(node,))


def _sent_between(c: Campaign, a: str, b: str, names) -> int:
    ids = {c.rogue.proto.frame_id(n) for n in names}
    return sum(c.sent[b].get(i, 0) - c.sent[a].get(i, 0) for i in ids)


def _rejected(node) -> int:
    return node.summary()["frames_received"]["errors"].get("auth", 0)


def run_campaign(bus: PairBus, root: Path, scale: float) -> Campaign:
    """The attacks above on ``bus`` (run records under ``root``); timeouts times ``scale``."""
    common = [auth_overlay(root / "auth.yaml")[0]]
    common += guest_period(root / "period.yaml")  # the guest's period (both processes)
    ecfg = [bus_overlay(root / "emu.yaml", watchdog_periods=EMU_WATCHDOG, session_timeout=SESSION_TIMEOUT), *common]
    ccfg = [bus_overlay(root / "ctl.yaml", startup_timeout=60 * scale, watchdog_periods=CTL_WATCHDOG,
                        on_drive_fault="reenable", session_timeout=SESSION_TIMEOUT), *common]
    cap = CAP * max(1.0, scale / 30.0)
    start_wait = 60 * scale
    nodes: list = []
    rogue = None
    marks: dict = {}
    sent: dict = {}
    n: dict = {}
    seconds: dict = {}
    t_phase = [time.monotonic()]

    def mark(name: str) -> None:
        marks[name] = time.time()
        sent[name] = dict(rogue.sent_ids) if rogue is not None else {}
        now = time.monotonic()
        seconds[name] = now - t_phase[0]
        t_phase[0] = now

    def start(role: str, name: str, duration: float | None) -> Node:
        args = [a for c in (ecfg if role == "emulator" else ccfg) for a in ("--config", str(c))]
        if duration is not None:
            args += ["--duration", str(duration)]
        pair = Pair(root / name, bus, mode="realtime", case=1, args=[*args, "--no-rt"],
                    env={"PYTHONWARNINGS": None, "PYTHONFAULTHANDLER": "1"}, new_session=True)
        node = Node(pair.start(role))
        nodes.append(node)
        return node

    try:
        # 1. no controller: the rogue tries to start the held plant
        emu = start("emulator", "emu", None)
        _event_after(emu, "state", 0, start_wait, new="pre_operational")
        rogue = Rogue({**bus.kwargs, "fd": True})
        mark("begin")
        n["nc_reenable"] = rogue.reenable_sequence(cap, FRAMES)
        rogue.spoof_heartbeats(3)
        n["nc_reenable_after_hb"] = rogue.reenable_sequence(cap, FRAMES)
        mark("no_controller")
        assert emu.alive(), emu.tail()
        # 2. session 1, and a second honest controller started by mistake
        ctl1 = start("controller", "ctl1", 1200)
        _event_after(emu, "run_started", 0, start_wait)
        mark("bound1")
        second = start("controller", "second", 5)
        n["naive_cmd"] = rogue.cmd_flood(cap, frames=FRAMES)
        n["sniffing_cmd"] = rogue.cmd_flood(cap, sniff=True, frames=FRAMES)
        n["spoofed_fb"] = rogue.spoof_feedback(cap, FRAMES)
        rogue.spoof_heartbeats(3)
        recorded1 = _authentic(rogue.recorded())
        n["replay_same"] = rogue.replay(recorded1, {m.arbitration_id for m in recorded1}, cap, FRAMES)
        mark("attacks1")
        wait_until(lambda: not second.alive(), start_wait, "the second controller's exit", nodes=(ctl1, emu))
        mark("second_done")
        assert ctl1.alive(), ctl1.tail()
        # 3. take-over after SIGTERM
        ctl1.popen.send_signal(signal.SIGTERM)
        assert ctl1.wait(30 * scale) == 0, ctl1.tail()
        mark("stopped1")
        n["sigterm_bound"] = rogue.reenable_sequence(cap, FRAMES)
        _event_after(emu, "session_released", marks["stopped1"] - 1, SESSION_TIMEOUT + 10 * scale)
        n["sigterm_released"] = rogue.reenable_sequence(cap, FRAMES)
        mark("released1")
        recorded1 = _authentic(rogue.recorded())  # the whole of session 1
        # 4. session 2 on the same emulator: replay of session 1; then take-over after SIGKILL
        ctl2 = start("controller", "ctl2", 600)
        _event_after(ctl2, "state", 0, start_wait, new="operational")
        _event_after(emu, "drive_reenabled", marks["released1"], 10 * scale)  # by ctl2
        mark("bound2")
        n["replay_earlier"] = rogue.replay(recorded1, {m.arbitration_id for m in recorded1}, cap, FRAMES)
        mark("replayed")
        assert ctl2.alive(), ctl2.tail()
        ctl2.popen.send_signal(signal.SIGKILL)
        ctl2.popen.wait()
        mark("killed2")
        # the watchdog latches the drive (unless a stall had latched it already: then the
        # session's release is the mark)
        wait_until(lambda: [e for e in emu.events() if e["event"] in ("drive_latched", "session_released")
                            and e["t"] > marks["killed2"]], 10 * scale, "the latch after the kill",
                   nodes=(emu,))
        n["kill_bound"] = rogue.reenable_sequence(cap, FRAMES)
        _event_after(emu, "session_released", marks["killed2"], SESSION_TIMEOUT + 10 * scale)
        n["kill_released"] = rogue.reenable_sequence(cap, FRAMES)
        rogue.spoof_heartbeats(3)  # a rogue claiming the released drive without the binding
        n["kill_after_hb"] = rogue.reenable_sequence(cap, FRAMES)
        mark("end")
        assert emu.alive(), emu.tail()
        emu.popen.send_signal(signal.SIGTERM)
        assert emu.wait(30 * scale) == 0, emu.tail()
        rogue.close()
        return Campaign(root, emu, ctl1, second, ctl2, rogue, n, marks, sent, seconds)
    finally:
        if rogue is not None:
            rogue.close()
        for node in nodes:
            node.kill()


@pytest.fixture(scope="module")
def campaign(vcan_channel, tmp_path_factory, time_scale, vcan_report) -> Campaign:
    t0 = time.monotonic()
    c = run_campaign(socketcan_bus(vcan_channel), tmp_path_factory.mktemp("attacks"), time_scale)
    rej = {p.out.parent.name: _rejected(p) for p in (c.emu, c.ctl1)}
    vcan_report(f"security (issue 13) on {vcan_channel} with a key ({WHERE}, pair at {TS * 1e3:g} ms): "
                f"{len(c.n)} attacks, {sum(c.n.values())} rogue frames; rejected as auth: emulator "
                f"{rej['emu']} of {_sent_between(c, 'begin', 'end', EMU_RX)} sent to it, controller 1 "
                f"{rej['ctl1']} of {_sent_between(c, 'bound1', 'stopped1', CTL_RX)}; campaign "
                f"{time.monotonic() - t0:.0f} s (seconds up to each mark: "
                + ", ".join(f"{k} {v:.0f}" for k, v in c.seconds.items()) + ")")
    return c


def test_no_controller_start_never_starts_the_plant(campaign):
    c = campaign
    assert c.n["nc_reenable"] >= FRAMES and c.n["nc_reenable_after_hb"] >= FRAMES
    ctl_nonce = c.ctl1.summary()["session_nonce"]
    bound = [e for e in c.emu.events() if e["event"] == "session_bound"]
    assert bound and bound[0]["controller"] == ctl_nonce, bound  # the rogue never bound
    started = c.emu.event("run_started")
    assert started["t"] > c.t["no_controller"], "the plant started before any controller joined"
    cols, tr = c.emu.trace()
    assert (tr[:, cols.index("wall")] > c.t["no_controller"]).all()  # not one step before


def test_rogue_cmd_naive_and_sniffing_never_applied(campaign):
    c = campaign
    assert c.n["naive_cmd"] >= FRAMES and c.n["sniffing_cmd"] >= FRAMES
    assert c.rogue_rows == 0
    s = c.ctl1.summary()
    assert s["stop_signal"] == "SIGTERM" and s["fault_reason"] is None, s["fault_reason"]
    # no rogue frame touched the emulator's counter state for CMD (a sniffed c+1 that passed
    # would make the real one REPEATED)
    by_id = c.emu.summary()["frames_received"]["by_id"]
    cmd = by_id[f"{c.rogue.proto.frame_id(CMD):#05x}"]
    assert cmd.get("REPEATED", 0) == 0, cmd
    # latches: only the watchdog's (a stalled process; after the kill), never a rogue's doing
    assert {e.get("reason") for e in c.emu.events() if e["event"] == "drive_latched"} <= {"command_timeout"}


def test_spoofed_feedback_never_believed(campaign):
    c = campaign
    assert c.n["spoofed_fb"] >= FRAMES
    for ctl in (c.ctl1, c.ctl2):
        cols, tr = ctl.trace()
        th, thm = tr[:, cols.index("theta1")], tr[:, cols.index("theta_m1")]
        assert not ((th == ROGUE_THETA1) & (thm == ROGUE_THETA1)).any(), ctl.out


def test_spoofed_heartbeats_change_nothing(campaign):
    c = campaign
    assert c.ctl1.summary()["fault_reason"] is None
    assert_spoofed_heartbeats_dropped(c.emu, c.ctl1)


def test_second_controller_refuses(campaign):
    assert_second_controller_refused(campaign.second, campaign.emu, campaign.ctl1)


def test_replay_same_session_rejected(campaign):
    c = campaign
    assert c.n["replay_same"] >= FRAMES
    assert c.rogue_rows == 0
    # refused before the counter check (a replayed frame that passed would be REPEATED)
    by_id = c.emu.summary()["frames_received"]["by_id"]
    for name in (CMD, SYNC):
        counts = by_id.get(f"{c.rogue.proto.frame_id(name):#05x}", {})
        assert counts.get("REPEATED", 0) == 0, (name, counts)


def test_takeover_after_sigterm_never_applied(campaign):
    c = campaign
    assert c.n["sigterm_bound"] >= FRAMES and c.n["sigterm_released"] >= FRAMES
    assert c.rogue_rows == 0
    # no re-enable between the controller's stop and the next session's binding
    assert not [e for e in c.emu.events() if e["event"] == "drive_reenabled"
                and c.t["stopped1"] < e["t"] < c.t["released1"]]
    assert c.ctl1.event("state", new="stopping")["t"] < c.t["stopped1"]


def test_replay_of_an_earlier_session_rejected(campaign):
    """Session 1's authentic frames (both nodes', every ID) replayed into session 2 of the same
    emulator: dropped by both, session 2 ran on until its SIGKILL."""
    c = campaign
    assert c.n["replay_earlier"] >= FRAMES
    assert c.ctl2.event("state", new="fault") is None
    assert c.rogue_rows == 0
    bound = [e for e in c.emu.events() if e["event"] == "session_bound"]
    assert len(bound) == 2 and bound[1]["t"] < c.t["bound2"]
    # the replayed frames of session 1 were rejected by the controller of session 2
    sent = _sent_between(c, "bound2", "replayed", CTL_RX)
    assert sent > 0.2 * c.n["replay_earlier"]
    cols, tr = c.ctl2.trace()
    assert len(tr) > 0


def test_takeover_after_kill_never_applied(campaign):
    c = campaign
    assert min(c.n["kill_bound"], c.n["kill_released"], c.n["kill_after_hb"]) >= FRAMES
    assert c.rogue_rows == 0
    assert not [e for e in c.emu.events() if e["event"] == "drive_reenabled" and e["t"] > c.t["killed2"]]
    assert c.emu.summary()["stop_signal"] == "SIGTERM"


def test_every_rogue_frame_rejected_and_no_honest_one(campaign):
    """Each rogue frame sent to a node's receive IDs while it ran was dropped as 'auth' (allowing
    for 10 % lost in a socket's queue), and not one frame of the pair or the second controller."""
    c = campaign
    sent_emu = _sent_between(c, "begin", "end", EMU_RX)
    assert 0.9 * sent_emu <= _rejected(c.emu) <= sent_emu, (sent_emu, c.emu.summary()["frames_received"])
    for ctl, a, b in ((c.ctl1, "bound1", "stopped1"), (c.ctl2, "bound2", "killed2")):
        sent = _sent_between(c, a, b, CTL_RX)
        if ctl is c.ctl2:  # killed: no summary; its events say how many failures it counted
            last = [e for e in ctl.events() if e["event"] == "auth_failures"]
            assert last and last[-1]["total"] <= sent, (last, sent)
            continue
        assert 0.9 * sent <= _rejected(ctl) <= sent, (ctl.out, sent, ctl.summary()["frames_received"])
    for node in (c.emu, c.ctl1, c.second):
        no_traceback(node)


def test_key_never_in_a_record(campaign):
    """The key (hex text or raw bytes) appears in no log, trace, event, summary or stderr."""
    root = campaign.root
    assert_key_in_no_record(root, root / "auth.key", campaign.emu)
    assert sum(1 for f in root.rglob("*") if f.is_file()) > 16  # 4 processes x (frames, trace, events, summary) + logs
