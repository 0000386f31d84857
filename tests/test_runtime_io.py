"""The real-time processes' bus options (udp_multicast stays on this host) and the cycle
statistics' split of compute into the interface's send calls and the node's own work."""
from __future__ import annotations

import argparse
import random
import time

import can
import pytest

from fjr_rt.runtime.busio import UDP_HOP_LIMIT, bus_config, open_bus
from fjr_rt.runtime.timing import CycleStats, phase_shift


def _ns(**kw) -> argparse.Namespace:
    return argparse.Namespace(**kw)


def test_udp_multicast_frames_stay_on_this_host_unless_asked():
    cfg = bus_config(_ns(interface="udp_multicast", channel="239.74.163.9"))
    assert cfg["hop_limit"] == UDP_HOP_LIMIT == 0 and cfg["fd"] is False
    cfg = bus_config(_ns(interface="udp_multicast", channel="239.74.163.9", bus_kwargs={"hop_limit": 1}))
    assert cfg["hop_limit"] == 1  # --bus-kwargs hop_limit=1: onto the network, as python-can's default
    assert "hop_limit" not in bus_config(_ns(interface="socketcan", channel="vcan0"))


def test_a_host_local_frame_reaches_another_process_bus():
    # TTL 0: the kernel still delivers the looped-back copy to every member on this host
    port = random.randrange(43000, 47000)
    cfg = bus_config(_ns(interface="udp_multicast", channel="239.74.163.9", bus_kwargs={"port": port}))
    assert cfg["hop_limit"] == 0
    tx, rx = open_bus(cfg), can.Bus(interface="udp_multicast", channel="239.74.163.9", port=port)
    try:
        tx.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        end, got = time.monotonic() + 5.0, None
        while got is None and time.monotonic() < end:
            got = rx.recv(0.1)
        assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x01\x02"
    finally:
        tx.shutdown()
        rx.shutdown()


def test_cycle_stats_split_compute_into_sending_and_own_work():
    st = CycleStats(capacity=8)
    for i in range(5):
        st.add(1e-6 * i, 100e-6 + 10e-6 * i, 60e-6)
    s = st.summary()
    assert s["compute"]["median_us"] == pytest.approx(120.0)
    assert s["compute_sending"]["median_us"] == pytest.approx(60.0)
    assert s["compute_own"]["median_us"] == pytest.approx(60.0)
    assert s["compute_own"]["max_us"] == pytest.approx(80.0)


def test_phase_shift_puts_the_events_target_after_a_deadline():
    ts = 1e-3
    # feedback 20 us before each deadline (offset -20 us = 980 us): move 480 us later
    assert phase_shift([-20e-6, -21e-6, -19e-6, 980e-6 - 2 * ts], ts, 0.5 * ts) == pytest.approx(480e-6)
    # offsets on both sides of the wrap average to the wrap, not to half a period
    assert phase_shift([990e-6, 10e-6], ts, 0.5 * ts) == pytest.approx(500e-6)
    assert phase_shift([500e-6], ts, 0.5 * ts) == pytest.approx(0.0, abs=1e-12)
    rng = random.Random(3)
    for _ in range(200):
        centre, target = rng.uniform(0, ts), rng.uniform(0, ts)
        offs = [centre + rng.gauss(0, 30e-6) + rng.randrange(-3, 4) * ts for _ in range(20)]
        s = phase_shift(offs, ts, target)
        assert 0.0 <= s < ts
        after = [(o - s) % ts for o in offs]  # the offsets from the moved deadlines
        err = (phase_shift(after, ts, target) + ts / 2) % ts - ts / 2
        assert abs(err) < 1e-9
