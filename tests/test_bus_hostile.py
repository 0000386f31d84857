"""A hostile bus (issue 12): malformed datagrams, floods, foreign senders, signals.

Real processes on udp_multicast (a private group and port per test); the third node is
:mod:`fjr_rt.hostile`. SocketCAN versions (kernel filters, ENOBUFS, flood timing) are in
tests/vcan/. No assert on timing.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from fjr_rt import hostile
from fjr_rt.protocol import CMD, FB_ENC1, Protocol
from fjr_rt.runtime.guard import FOREIGN_SAMPLE, GuardedBus, peek_udp_id

from hil_helpers import REPO, bus_overlay, new_bus, procs, read_events, scaled, wait_for  # noqa: F401

PROTO = Protocol()
MALFORMED_REJECTS = {"not_msgpack": 3, "not_a_frame": 1, "invalid_frame": 3}  # per round of _malformed()


def _rss_kb(pid: int) -> int:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for {pid}")


# -- the guard on a real udp_multicast bus -------------------------------------------------
def test_peek_reads_the_id_of_python_can_datagrams_without_decoding():
    for fid, ext in ((0x0, False), (0x7F, False), (0x80, False), (0x181, False), (0x7FF, False),
                     (0x1ABCDEF0, True), (0x1FFFFFFF, True)):
        assert peek_udp_id(hostile.datagram(fid, b"\1" * 8, ext)) == (fid, ext)
    for data in hostile._malformed().values():
        assert peek_udp_id(data) is None or peek_udp_id(data)[0] in PROTO.by_id


def test_guard_rejects_malformed_filters_foreign_and_tells_echo_from_another_sender():
    b = new_bus()
    raw = b.open()
    seen: list[tuple[str, str]] = []
    cmd_id = PROTO.frame_id(CMD)
    guard = GuardedBus(raw, PROTO.by_id, {cmd_id}, on_reject=lambda r, d: seen.append((r, d)))
    other = b.open()
    try:
        sent = hostile.malformed(b.channel, b.port, repeat=2, gap=0.002)
        assert sent["total"] == 14
        res = hostile.flood("udp_multicast", b.channel, b.port, "ext", 1_000, 0.1)  # fits the socket buffer
        zero = {s: 0 for s in PROTO.signal_names(CMD)}
        mine = PROTO.make_message(CMD, zero)
        guard.send(mine)  # looped back to us: an echo
        rogue = PROTO.make_message(CMD, {**zero, "cmd_seq": 7})
        other.send(rogue)  # the same ID from another node
        copy = PROTO.make_message(CMD, zero)
        got = []
        end = time.monotonic() + scaled(2.0)
        while time.monotonic() < end:
            m = guard.recv(0.05)
            if m is not None:
                got.append(m)
        st = guard.stats()
        assert st["rejected_by_reason"] == {k: 2 * v for k, v in MALFORMED_REJECTS.items()}, st
        assert len(seen) == 14 and all(d for _r, d in seen)
        assert st["foreign"] == res["sent"], (st, res)  # every one counted, none decoded
        assert len(st["foreign_ids_sample"]) == FOREIGN_SAMPLE
        assert st["own_echoes"] == 1
        assert [bytes(m.data) for m in got] == [bytes(rogue.data)], got
        assert copy.data != rogue.data
    finally:
        guard.shutdown()
        other.shutdown()


# -- processes -------------------------------------------------------------------------
def _pair(procs, tmp_path, duration=None, ctl_bus=None, emu_bus=None, mode="realtime"):
    bus = new_bus()
    wd = dict(watchdog_periods=1000, startup_timeout=scaled(60.0))
    ecfg = bus_overlay(tmp_path / "emu.yaml", **{**wd, **(emu_bus or {})})
    ccfg = bus_overlay(tmp_path / "ctl.yaml", **{**wd, **(ctl_bus or {})})
    emu = procs.start("emulator", bus, tmp_path / "emulator", mode, 1, configs=[ecfg])
    emu.wait_event("state", new="pre_operational" if mode == "realtime" else "operational", timeout=scaled(120))
    ctl = procs.start("controller", bus, tmp_path / "controller", mode, 1, configs=[ccfg], duration=duration)
    ctl.wait_event("state", new="operational", timeout=scaled(120))
    return bus, emu, ctl


PATIENT = dict(watchdog_periods=100_000, session_timeout=3600.0)  # a loaded host stalls for > 1 s


def test_malformed_datagrams_are_rejected_and_the_pair_runs_on(procs, tmp_path):
    # before issue 12 the first of these datagrams faulted both (bus_error, exit 3) at once;
    # the watchdogs are out of reach so that a scheduling stall cannot stand in for that
    bus, emu, ctl = _pair(procs, tmp_path, duration=3.0, ctl_bus=PATIENT, emu_bus=PATIENT)
    rounds = 3
    hostile.malformed(bus.channel, bus.port, repeat=rounds, gap=0.005)
    # the same by unicast to the port (reaches one of the sockets bound to it)
    uni = hostile.UdpSender("127.0.0.1", bus.port)
    for data in hostile._malformed().values():
        uni.send(data)
    uni.close()
    assert ctl.wait(scaled(60)) == 0, ctl.stderr()
    emu.signal(signal.SIGTERM)
    assert emu.wait(scaled(30)) == 0, emu.stderr()
    for p in (ctl, emu):
        s = p.summary()
        assert s["state"] == "stopped" and s["fault_reason"] is None, s
        iface = s["interface"]
        for reason, n in MALFORMED_REJECTS.items():
            assert iface["rejected_by_reason"].get(reason, 0) >= rounds * n, iface
        assert iface["rejected"] <= (rounds + 1) * sum(MALFORMED_REJECTS.values())
        ev = [e for e in p.events() if e["event"] == "rx_rejected"]
        assert len(ev) == iface["rejected"] and all(e["detail"] for e in ev)
        assert not [e for e in p.events() if e["event"] in ("bus_error", "bus_down")]
        assert "Traceback" not in p.stderr()
    assert ctl.summary()["cycles_recorded"] > 0


def test_foreign_id_flood_keeps_memory_and_summary_bounded(procs, tmp_path):
    """Main-suite version (two 5 s floods, in-run reference); the 30 s flood against an
    unflooded run is a row of the reliability suite (python -m fjr_rt.reliability --only hostile).

    Bounded means: the first flood may take the heap to its working size (with mlockall every
    new allocator arena is resident at once; 0.1-4.4 MB here, once 6.9 MB on a fresh clone whose
    kernels compiled in the process), under 16 MB; the second, as long, must add less than 5 MB
    (0.01-2 MB here): a leak of 6 bytes per frame of its ~800 000 would show."""
    # watchdogs and session timeout out of reach: on a loaded machine a flood at the highest
    # rate starves both processes for seconds (a fail-safe then is right, but this test
    # measures memory, which needs them alive); stopped by SIGTERM after the flood
    patient = dict(watchdog_periods=100_000, session_timeout=3600.0)
    bus, emu, ctl = _pair(procs, tmp_path, duration=120.0, ctl_bus={**patient, "on_drive_fault": "reenable"},
                          emu_bus=patient)
    time.sleep(1.0)

    def flood() -> dict:
        fl = subprocess.run([sys.executable, "-m", "fjr_rt.hostile", "flood", "--channel", bus.channel,
                             "--port", str(bus.port), "--ids", "ext", "--rate", "0", "--duration", "5"],
                            capture_output=True, text=True, timeout=scaled(60), cwd=REPO)
        return json.loads(fl.stdout)

    before = {p.role: _rss_kb(p.popen.pid) for p in (ctl, emu)}
    res = flood()
    mid = {p.role: _rss_kb(p.popen.pid) for p in (ctl, emu)}
    res2 = flood()
    after = {p.role: _rss_kb(p.popen.pid) for p in (ctl, emu)}
    assert ctl.alive() and emu.alive(), ctl.stderr() + emu.stderr()
    ctl.signal(signal.SIGTERM)
    assert ctl.wait(scaled(60)) == 0, ctl.stderr()
    emu.signal(signal.SIGTERM)
    assert emu.wait(scaled(30)) == 0, emu.stderr()
    for p in (ctl, emu):
        s = p.summary()
        size = (p.out / "summary.json").stat().st_size
        iface = s["interface"]
        assert iface["foreign"] > 0 and len(iface["foreign_ids_sample"]) <= FOREIGN_SAMPLE, iface
        assert iface["early_filter"] == "udp datagram ID before decode"
        assert size < 64 * 1024, size
        assert set(s["frames_received"]["by_id"]) <= {f"{i:#05x}" for i in PROTO.by_id} | {"foreign"}
        assert after[p.role] - before[p.role] < 16 * 1024, (p.role, before, mid, after, res, res2)
        assert after[p.role] - mid[p.role] < 5 * 1024, (p.role, before, mid, after, res, res2)
    print(f"floods {res} {res2}; RSS kB before/between/after {before} / {mid} / {after}")


def _rogue(bus, frame: str, count: int) -> dict:
    out = subprocess.run([sys.executable, "-m", "fjr_rt.hostile", "rogue", "--channel", bus.channel,
                          "--port", str(bus.port), "--frame", frame, "--count", str(count), "--gap", "0.002"],
                         capture_output=True, text=True, timeout=scaled(180), cwd=REPO)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.parametrize("policy", ["log", "fault"])
def test_foreign_sender_of_the_controllers_ids_is_seen(policy, procs, tmp_path):
    """A third node sends CMD (the controller's ID): each frame is in the controller's
    frames.log, counted, an event; ``on_foreign_sender: fault`` faults the controller."""
    bus = new_bus()
    cfg = bus_overlay(tmp_path / "ctl.yaml", startup_timeout=scaled(30.0), on_foreign_sender=policy)
    ctl = procs.start("controller", bus, tmp_path / "controller", "realtime", 1, configs=[cfg])
    ctl.wait_event("state", new="pre_operational", timeout=scaled(120))
    r = _rogue(bus, CMD, 40)
    if policy == "fault":
        assert ctl.wait(scaled(120)) == 3, ctl.stderr()
        s = ctl.summary()
        assert s["state"] == "fault" and s["fault_reason"] == "foreign_sender", s
        assert ctl.event("state", new="fault", reason="foreign_sender")
        return
    wait_for(lambda: len([e for e in read_events(ctl.out / "events.jsonl") if e["event"] == "foreign_sender"]) >= 20,
             scaled(20), "foreign_sender events")
    ctl.signal(signal.SIGTERM)
    assert ctl.wait(scaled(30)) == 0, ctl.stderr()
    s = ctl.summary()
    assert s["foreign_sender"]["frames"] == r["sent"] == 40, s["foreign_sender"]
    cmd_id = PROTO.frame_id(CMD)
    logged = [m for m in ctl.frames() if m.arbitration_id == cmd_id]
    # the controller sent CMD only at its stop (3 zero commands); the rest are the rogue's, in full
    assert len(logged) == r["sent"] + s["frames_sent"].get(CMD, 0)
    ev = [e for e in ctl.events() if e["event"] == "foreign_sender"]
    assert ev[0]["id"] == f"{cmd_id:#05x}" and len(ev[0]["data"]) == 16


def test_foreign_sender_of_the_emulators_ids_faults_the_emulator(procs, tmp_path):
    bus = new_bus()
    cfg = bus_overlay(tmp_path / "emu.yaml", on_foreign_sender="fault")
    emu = procs.start("emulator", bus, tmp_path / "emulator", "realtime", 1, configs=[cfg])
    emu.wait_event("state", new="pre_operational", timeout=scaled(120))
    _rogue(bus, FB_ENC1, 5)
    assert emu.wait(scaled(120)) == 3, emu.stderr()
    s = emu.summary()
    assert s["fault_reason"] == "foreign_sender" and s["latched"] is True, s
    assert s["drive_at_stop"] == {"u": [0.0, 0.0], "enabled": False, "latched": True}
    assert emu.event("drive_latched", reason="foreign_sender")


# -- fjr-hil and signals ---------------------------------------------------------------------
def _pids_alive(pids) -> list[int]:
    alive = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().split(") ")[-1].split()[0] != "Z":
                    alive.append(pid)
        except OSError:
            pass
    return alive


@pytest.mark.parametrize("sig,code,pin", [(signal.SIGTERM, 143, False), (signal.SIGINT, 130, True),
                                          (signal.SIGHUP, 129, False)])
def test_fjr_hil_forwards_stop_signals_and_leaves_no_orphan(sig, code, pin, tmp_path):
    cfg = bus_overlay(tmp_path / "bus.yaml", watchdog_periods=1000, startup_timeout=scaled(60.0))
    out = tmp_path / "hil"
    allowed = sorted(os.sched_getaffinity(0))
    cpus = {"controller": allowed[-1], "emulator": allowed[0]}  # --cpus C,E (one CPU: both on it)
    pin_args = ["--cpus", f"{cpus['controller']},{cpus['emulator']}"] if pin else []
    # fjr-hil picks its own bus (vcan0, else a private udp_multicast group)
    p = subprocess.Popen([sys.executable, "-m", "fjr_rt.cli.hil", "--case", "1", "--mode", "realtime",
                          "--duration", "60", "--config", str(cfg), "--out", str(out), *pin_args],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)  # only fjr-hil gets the signal (not a terminal's group)
    try:
        def children():
            pids = {}
            for role in ("controller", "emulator"):
                ev = [e for e in read_events(out / role / "events.jsonl") if e["event"] == "state"
                      and e.get("new") == "operational"]
                cfg_ev = [e for e in read_events(out / role / "events.jsonl") if e["event"] == "config"]
                if ev and cfg_ev:
                    pids[role] = cfg_ev[0]["pid"]
            return pids if len(pids) == 2 else None

        pids = wait_for(children, scaled(120), "both children operational")
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=scaled(120))
        t_exit = time.monotonic()
        assert p.returncode == code, (p.returncode, stderr)
        while time.monotonic() < t_exit + 2.0 and _pids_alive(pids.values()):
            time.sleep(0.05)
        assert not _pids_alive(pids.values()), f"orphan children {pids} alive 2 s after fjr-hil exited"
        assert "Traceback" not in stderr, stderr
        assert f"stopped by {sig.name}" in stderr, stderr
        for role in ("controller", "emulator"):
            s = json.loads((out / role / "summary.json").read_text())
            assert s["stop_signal"] == sig.name and s["state"] == "stopped", s
        e = json.loads((out / "emulator" / "summary.json").read_text())
        assert e["drive_at_stop"]["u"] == [0.0, 0.0] and e["drive_at_stop"]["enabled"] is False
        for role in ("controller", "emulator"):  # --cpus reached each node (its --cpu)
            rt = [ev for ev in read_events(out / role / "events.jsonl") if ev["event"] == "realtime"]
            assert rt and rt[0]["affinity"] == (f"CPU {cpus[role]}" if pin else "none requested"), rt
        assert "record" in stdout
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_on_foreign_sender_is_validated():
    from fjr_rt.config import ConfigError, config_from_mapping
    from fjr_rt.runtime.options import runtime_options

    assert runtime_options(config_from_mapping({"bus": {"on_foreign_sender": "fault"}})).on_foreign_sender == "fault"
    assert runtime_options(config_from_mapping({})).on_foreign_sender == "log"
    with pytest.raises(ConfigError, match=r"^bus\.on_foreign_sender: must be one of log, fault, got 'maybe'$"):
        runtime_options(config_from_mapping({"bus": {"on_foreign_sender": "maybe"}}))
