"""The lean real-time cycle's pieces: CPUs kept from halting (idle pollers, cpu_dma_latency),
frames sent as bytes (python-can's udp_multicast datagram from a template, the record built
off the hot path), and a real-time pair that runs with the idle pollers and leaves none behind."""
from __future__ import annotations

import os
import random
import signal
import struct
import subprocess
import sys
from pathlib import Path

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from fjr_rt.hil import run_hil
from fjr_rt.pair import private_bus
from fjr_rt.protocol import Protocol
from fjr_rt.runtime.guard import GuardedBus, udp_datagram_template
from fjr_rt.runtime.idle import CpuDmaLatency, IdlePollers, node_cpus
from fjr_rt.runtime.recorder import RunRecorder, read_events

from hil_helpers import wait_for


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


# -- idle pollers --------------------------------------------------------------------------
def test_idle_pollers_are_sched_idle_one_per_cpu_and_stop():
    cpus = sorted(os.sched_getaffinity(0))
    with IdlePollers(cpus) as pollers:
        assert len(pollers.procs) == len(cpus), pollers.granted
        assert pollers.granted.startswith(f"{len(cpus)} SCHED_IDLE poller")
        for cpu, p in zip(cpus, pollers.procs):
            assert os.sched_getscheduler(p.pid) == os.SCHED_IDLE
            assert os.sched_getaffinity(p.pid) == {cpu}
        pids = [p.pid for p in pollers.procs]
    assert pollers.procs == [] and not any(_alive(pid) for pid in pids)


def test_an_idle_poller_dies_with_its_parent(tmp_path):
    """A node killed with SIGKILL (no finally block runs) leaves no poller spinning."""
    pidfile = tmp_path / "pids"
    code = ("import os, sys, time\n"
            "from fjr_rt.runtime.idle import IdlePollers\n"
            "p = IdlePollers({0})\n"
            f"open({str(pidfile)!r}, 'w').write(' '.join(str(q.pid) for q in p.procs))\n"
            "time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", code])
    try:
        wait_for(lambda: pidfile.exists() and pidfile.read_text(), 30, "the pollers' pids")
        pids = [int(x) for x in pidfile.read_text().split()]
        assert pids and all(_alive(pid) for pid in pids)
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    wait_for(lambda: not any(_alive(pid) for pid in pids), 10, "the pollers to exit with their parent")


def test_node_cpus_is_the_pinned_cpu_or_the_affinity_set():
    assert node_cpus(0) == {0}
    assert node_cpus(None) == set(os.sched_getaffinity(0))


def test_cpu_dma_latency_writes_the_request_and_reports_a_refusal(tmp_path):
    f = tmp_path / "qos"
    f.write_bytes(b"")
    held = CpuDmaLatency(0, path=str(f))
    assert held.granted == "0 us (held)" and held.fd is not None
    assert f.read_bytes() == b"\x00\x00\x00\x00"  # one native int32: 0 us
    held.close()
    assert held.fd is None
    refused = CpuDmaLatency(0, path=str(tmp_path / "missing" / "qos"))
    assert refused.fd is None and refused.granted.startswith("not held (")


# -- frames as bytes -----------------------------------------------------------------------
@pytest.mark.parametrize("fd", [False, True])
def test_the_udp_datagram_template_is_python_cans_datagram(fd):
    rng = random.Random(7 + fd)
    lengths = (1, 8, 12, 16, 64) if fd else (1, 2, 7, 8)
    for _ in range(300):
        fid, n = rng.randrange(0, 0x800), rng.choice(lengths)
        channel = rng.choice(("udp0", "vcan0", "239.255.0.1"))
        head, mid, tail = udp_datagram_template(fid, n, fd, channel)
        ts = rng.choice((0.0, rng.uniform(0, 2e9), -1.5, 1e-300))
        data = bytes(rng.randrange(256) for _ in range(n))
        msg = can.Message(arbitration_id=fid, data=data, is_extended_id=False, is_fd=fd,
                          bitrate_switch=fd, timestamp=ts, channel=channel, is_rx=False)
        assert head + struct.pack(">d", ts) + mid + data + tail == pack_message(msg)


def test_no_template_for_an_empty_frame():
    with pytest.raises(ValueError, match="no udp_multicast template"):
        udp_datagram_template(0x10, 0, False, "udp0")


def test_send_data_reaches_another_bus_and_its_echo_is_dropped():
    port = random.randrange(43000, 47000)
    ch = "239.74.163.11"
    raw_tx = can.Bus(interface="udp_multicast", channel=ch, port=port, hop_limit=0, fd=True)
    rx = can.Bus(interface="udp_multicast", channel=ch, port=port, hop_limit=0, fd=True)
    ids = Protocol().by_id
    fid = next(iter(ids))
    tx = GuardedBus(raw_tx, ids, own_ids=[fid])
    try:
        data = bytes(range(16))
        tx.send_data(fid, data, 1234.5, True, "udp0")
        got = wait_for(lambda: rx.recv(0.1), 5, "the frame on the other bus")
        assert (got.arbitration_id, bytes(got.data), got.is_fd, got.bitrate_switch) == (fid, data, True, True)
        assert not got.is_extended_id and got.channel == "udp0"
        # the sender's own copy comes back (udp_multicast) and is matched as its echo; it
        # counts as read (a node's drain goes on past it), an empty receive does not
        assert tx.reads == 0
        assert wait_for(lambda: tx.recv(0.1) is None and tx.own_echoes, 5, "the echo") == 1
        assert tx.reads == 1 and tx.recv(0.0) is None and tx.reads == 1
        classic = GuardedBus(can.Bus(interface="udp_multicast", channel=ch, port=port, hop_limit=0,
                                     fd=False), ids)
        try:
            with pytest.raises(can.CanOperationError, match="CAN FD disabled"):
                classic.send_data(fid, data, 0.0, True, "udp0")
        finally:
            classic.shutdown()
    finally:
        tx.shutdown()
        rx.shutdown()


def test_without_a_template_send_data_sends_through_python_can(monkeypatch):
    import fjr_rt.runtime.guard as guard

    def refuse(*a, **k):
        raise ValueError("no udp_multicast template: python-can's datagram differs")

    monkeypatch.setattr(guard, "udp_datagram_template", refuse)
    port = random.randrange(43000, 47000)
    ch = "239.74.163.12"
    tx = GuardedBus(can.Bus(interface="udp_multicast", channel=ch, port=port, hop_limit=0), Protocol().by_id)
    rx = can.Bus(interface="udp_multicast", channel=ch, port=port, hop_limit=0)
    try:
        tx.send_data(0x123, b"\x01\x02", 5.0, False, "udp0")
        got = wait_for(lambda: rx.recv(0.1), 5, "the frame on the other bus")
        assert (got.arbitration_id, bytes(got.data), got.is_fd) == (0x123, b"\x01\x02", False)
        assert tx._templates == {(0x123, 2, False, "udp0"): ()}  # tried once, then python-can's send
    finally:
        tx.shutdown()
        rx.shutdown()


def test_a_frame_recorded_from_its_parts_logs_as_its_message(tmp_path):
    msg = can.Message(arbitration_id=0x21, data=bytes(range(16)), is_extended_id=False, is_fd=True,
                      bitrate_switch=True, timestamp=1797624147.125, is_rx=False)
    for name, record in (("a", lambda r: r.frame(msg)),
                         ("b", lambda r: r.frame_data(msg.timestamp, 0x21, bytes(msg.data), True))):
        rec = RunRecorder(tmp_path / name, ("x",), channel="vcan0", writer_thread=False)
        record(rec)
        assert rec.frames_written == 1
        rec.close()
    line = (tmp_path / "a" / "frames.log").read_text()
    assert line and line == (tmp_path / "b" / "frames.log").read_text()


# -- a real-time pair with idle pollers ------------------------------------------------------
def test_a_realtime_pair_with_idle_pollers_reports_them_and_leaves_none(tmp_path):
    ov = tmp_path / "bus.yaml"
    ov.write_text("bus:\n  watchdog_periods: 200\n  idle_poll: true\n")
    before = _children_polling()
    res = run_hil(1, "realtime", tmp_path / "run", 1.0, bus=private_bus(), quiet=True,
                  extra_args=["--config", str(ov)])
    assert res.controller_status == 0 and res.emulator_status == 0, res.controller.get("fault_reason")
    ncpu = len(os.sched_getaffinity(0))
    for role in ("controller", "emulator"):
        rt = [e for e in read_events(tmp_path / "run" / role / "events.jsonl") if e["event"] == "realtime"]
        assert len(rt) == 1 and "cpu_dma_latency" in rt[0]
        assert rt[0]["idle_poll"].startswith(f"{ncpu} SCHED_IDLE poller"), rt[0]
    assert _children_polling() <= before
    # the controller aligned its deadlines to the feedback's phase once, early in the run
    ph = [e for e in read_events(tmp_path / "run" / "controller" / "events.jsonl") if e["event"] == "phase"]
    assert len(ph) == 1 and ph[0]["cycle"] < 30, ph
    assert ph[0]["feedback_sets"] >= 10 and 0.0 <= ph[0]["shift_us"] < 1000.0


def _children_polling() -> set[int]:
    """Processes on this host running the idle poller's code."""
    found = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            if b"PR_SET_PDEATHSIG" in cmd:
                found.add(int(d.name))
    return found
