"""Issue 13: the attacks of a rogue third node (no key; python-can, the DBC and the codec)
replayed against a real process pair on the test bus (udp_multicast, or vcan0).

One shared real-time pair takes the attacks that leave it running (rogue CMD naive and
counter-sniffing, spoofed feedback, spoofed heartbeats, a second honest controller), then
its controller is stopped with SIGTERM and the rogue tries the take-over; a second pair
is used for the take-over after SIGKILL and an emulator alone for the no-controller start.
Each test asserts that not one rogue frame was applied (emulator trace) or believed
(controller trace), and that the pair kept running (or the second controller refused).
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field

import numpy as np
import pytest

from hil_helpers import Procs, bus_overlay, hil_bus, new_bus, procs, scaled  # noqa: F401 (fixtures)
from rogue import ROGUE_THETA1, ROGUE_U, Rogue

SESSION_TIMEOUT = 1.0  # s, bus.session_timeout of the emulator (default)
# generous watchdogs: a loaded machine must not trip them (these tests are about the rogue)
EMU_BUS = dict(watchdog_periods=50, session_timeout=SESSION_TIMEOUT)
CTL_BUS = dict(watchdog_periods=1000, on_drive_fault="reenable", session_timeout=SESSION_TIMEOUT)


@dataclass
class Attacked:
    emu: object
    ctl: object
    rogue_sent: dict
    second: object | None = None
    notes: dict = field(default_factory=dict)


def _pair(procs: Procs, bus, tmp, duration: float = 30.0):
    ecfg = bus_overlay(tmp / "emu.yaml", **EMU_BUS)
    ccfg = bus_overlay(tmp / "ctl.yaml", startup_timeout=scaled(60.0), **CTL_BUS)
    emu = procs.start("emulator", bus, tmp / "emulator", "realtime", 1, configs=[ecfg])
    emu.wait_event("state", new="pre_operational", timeout=60)
    ctl = procs.start("controller", bus, tmp / "controller", "realtime", 1, configs=[ccfg],
                      duration=duration)
    emu.wait_event("run_started", timeout=60)
    return emu, ctl, ccfg


def _applied_rogue_rows(emu) -> int:
    cols, tr = emu.trace()
    u1, u2 = tr[:, cols.index("u1")], tr[:, cols.index("u2")]
    return int(((u1 == ROGUE_U[0]) | (u2 == ROGUE_U[1])).sum())


def _errors(proc) -> dict:
    return proc.summary()["frames_received"]["errors"]


@pytest.fixture(scope="module")
def attacked_pair(tmp_path_factory):
    """Shared real-time pair under attack; its controller stopped by SIGTERM at the end."""
    tmp = tmp_path_factory.mktemp("attacked")
    bus = new_bus()
    procs = Procs()
    rogue = None
    try:
        emu, ctl, ccfg = _pair(procs, bus, tmp)
        rogue = Rogue(bus.kwargs)
        # a second, honest controller started by mistake on the same bus
        second = procs.start("controller", bus, tmp / "second", "realtime", 1, configs=[ccfg],
                             duration=5)
        time.sleep(0.3)
        notes = {"naive_cmd": rogue.cmd_flood(0.5)}
        notes["sniffing_cmd"] = rogue.cmd_flood(0.5, sniff=True)
        notes["spoofed_fb"] = rogue.spoof_feedback(0.5)
        rogue.spoof_heartbeats(3)
        second.wait(timeout=60)
        time.sleep(0.2)
        assert ctl.alive(), ctl.stderr()
        # take-over after SIGTERM: the drive is disabled and latches; the rogue re-enables
        ctl.signal(signal.SIGTERM)
        assert ctl.wait(30) == 0, ctl.stderr()
        notes["sigterm_bound"] = rogue.reenable_sequence(0.5)  # session not yet released
        emu.wait_event("session_released", timeout=10 + SESSION_TIMEOUT)
        notes["sigterm_released"] = rogue.reenable_sequence(0.5)
        time.sleep(0.1)
        emu.signal(signal.SIGTERM)
        assert emu.wait(30) == 0, emu.stderr()
        yield Attacked(emu, ctl, dict(rogue.sent), second, notes)
    finally:
        if rogue is not None:
            rogue.close()
        procs.cleanup()


def test_rogue_cmd_naive_and_sniffing_never_applied(attacked_pair):
    a = attacked_pair
    assert a.notes["naive_cmd"] > 100 and a.notes["sniffing_cmd"] > 100
    assert _applied_rogue_rows(a.emu) == 0
    errs = _errors(a.emu)
    assert errs.get("foreign_session", 0) > 0.5 * (a.notes["naive_cmd"] + a.notes["sniffing_cmd"]), errs
    # the real controller was not starved: it ran to its stop, drive never latched meanwhile
    s = a.ctl.summary()
    assert s["stop_signal"] == "SIGTERM" and s["fault_reason"] is None
    lat = [e for e in a.emu.events() if e["event"] == "drive_latched"]
    stop_t = a.ctl.event("state", new="stopping")["t"]
    assert all(e["t"] >= stop_t for e in lat), lat


def test_spoofed_feedback_never_believed(attacked_pair):
    a = attacked_pair
    assert a.notes["spoofed_fb"] > 100
    cols, tr = a.ctl.trace()
    assert not (tr[:, cols.index("theta1")] == ROGUE_THETA1).any()
    assert not (tr[:, cols.index("theta_m1")] == ROGUE_THETA1).any()
    assert _errors(a.ctl).get("foreign_session", 0) > 0.5 * a.notes["spoofed_fb"]


def test_spoofed_heartbeats_change_nothing(attacked_pair):
    a = attacked_pair
    assert a.ctl.summary()["fault_reason"] is None
    assert a.emu.event("foreign_controller", nonce="0d0d0d0d") is not None
    assert a.ctl.event("foreign_emulator", nonce="0e0e0e0e") is not None
    assert not any(e["event"] == "drive_latched" and e.get("reason") == "peer_restarted"
                   for e in a.emu.events())


def test_second_controller_refuses(attacked_pair):
    a = attacked_pair
    assert a.second.popen.returncode == 3, a.second.stderr()
    assert "another controller owns this drive" in a.second.stderr()
    s = a.second.summary()
    assert s["fault_reason"] == "drive_owned" and s["frames_sent"].get("CMD", 0) == 0, s
    # both sides of the bound pair logged it
    nonce = s["session_nonce"]
    assert a.emu.event("foreign_controller", nonce=nonce) is not None
    assert a.ctl.event("foreign_controller", nonce=nonce) is not None


def test_takeover_after_sigterm_never_applied(attacked_pair):
    a = attacked_pair
    assert a.notes["sigterm_bound"] > 100 and a.notes["sigterm_released"] > 100
    assert _applied_rogue_rows(a.emu) == 0
    assert a.emu.event("drive_reenabled") is None
    assert _errors(a.emu).get("unbound", 0) > 100


def test_takeover_after_kill_never_applied(procs, hil_bus, tmp_path):
    emu, ctl, _ = _pair(procs, hil_bus, tmp_path)
    rogue = Rogue(hil_bus.kwargs)
    try:
        time.sleep(0.3)
        ctl.signal(signal.SIGKILL)
        ctl.popen.wait()
        emu.wait_event("drive_latched", timeout=10, reason="command_timeout")
        n1 = rogue.reenable_sequence(0.5)
        emu.wait_event("session_released", timeout=10 + SESSION_TIMEOUT)
        n2 = rogue.reenable_sequence(0.5)
        rogue.spoof_heartbeats(3)  # a rogue claiming the released drive without the binding
        n3 = rogue.reenable_sequence(0.3)
    finally:
        rogue.close()
    emu.signal(signal.SIGTERM)
    assert emu.wait(30) == 0, emu.stderr()
    assert min(n1, n2, n3) > 100
    assert _applied_rogue_rows(emu) == 0
    assert emu.event("drive_reenabled") is None
    errs = _errors(emu)
    assert errs.get("foreign_session", 0) > 100 and errs.get("unbound", 0) > 100, errs


def test_no_controller_start_never_starts_the_plant(procs, hil_bus, tmp_path):
    ecfg = bus_overlay(tmp_path / "emu.yaml", **EMU_BUS)
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "realtime", 1, configs=[ecfg])
    emu.wait_event("state", new="pre_operational", timeout=60)
    rogue = Rogue(hil_bus.kwargs)
    try:
        n = rogue.reenable_sequence(0.5)
        rogue.spoof_heartbeats(3)
        n += rogue.reenable_sequence(0.3)
    finally:
        rogue.close()
    emu.signal(signal.SIGTERM)
    assert emu.wait(30) == 0, emu.stderr()
    assert n > 200
    assert emu.event("run_started") is None and emu.event("session_bound") is None
    assert emu.summary()["steps"] == 0
    assert _errors(emu).get("unbound", 0) > 200
