"""Smoke test of the SocketCAN tier: vcan0, python-can socketcan, can-utils."""
from __future__ import annotations

import os
import shutil
import statistics
import sys
import time
from pathlib import Path

import can
import pytest

IN_GUEST = os.environ.get("FJR_VCAN_GUEST") == "1"
WHERE = "QEMU guest" if IN_GUEST else "host"


def test_vcan0_is_an_up_can_interface(vcan_channel):
    sysfs = Path("/sys/class/net") / vcan_channel
    assert int((sysfs / "type").read_text()) == 280  # ARPHRD_CAN
    assert int((sysfs / "flags").read_text(), 16) & 0x1  # IFF_UP
    assert (sysfs / "mtu").read_text().strip() in {"16", "72"}  # CAN / CAN FD


def test_python_can_frames_reach_a_second_bus(vcan_bus, vcan_report, time_scale):
    tx = vcan_bus()
    rx = vcan_bus()
    sent = [
        can.Message(arbitration_id=0x100 + i, is_extended_id=False, data=bytes([i] * (i % 9)))
        for i in range(16)
    ] + [
        can.Message(arbitration_id=0x1ABCDE00 + i, is_extended_id=True, data=bytes(range(8)))
        for i in range(4)
    ]
    rtts = []
    for msg in sent:
        t0 = time.perf_counter()
        tx.send(msg)
        got = rx.recv(timeout=2.0 * time_scale)
        rtts.append(time.perf_counter() - t0)
        assert got is not None, f"frame {msg} not received"
        assert got.arbitration_id == msg.arbitration_id
        assert got.is_extended_id == msg.is_extended_id
        assert bytes(got.data) == bytes(msg.data)
        assert got.dlc == msg.dlc
        assert not got.is_error_frame
    assert rx.recv(timeout=0.05) is None, "unexpected extra frame"
    vcan_report(f"python-can socketcan send->recv round trip: median {statistics.median(rtts) * 1e3:.3f} ms, "
                f"max {max(rtts) * 1e3:.3f} ms over {len(rtts)} frames "
                f"({WHERE})")


def test_own_frames_are_not_received_by_default(vcan_bus):
    bus = vcan_bus()
    bus.send(can.Message(arbitration_id=0x42, is_extended_id=False, data=b"\x01"))
    assert bus.recv(timeout=0.2) is None


@pytest.mark.parametrize("count", [50])
def test_candump_captures_python_can_frames(vcan_bus, candump, count, vcan_channel, time_scale):
    tx = vcan_bus()
    with candump() as cap:
        for i in range(count):
            tx.send(can.Message(arbitration_id=0x123, is_extended_id=False,
                                data=i.to_bytes(2, "big") + b"\xca\xfe"))
        tx.send(can.Message(arbitration_id=0x7FD, is_extended_id=False, data=b"\xee"))  # end marker
        assert cap.wait_for(lambda line: f"{vcan_channel} 7FD#EE" in line, 5.0 * time_scale), cap.lines
    frames = [f for f in cap.frames() if f[2].startswith("123#")]
    assert len(frames) == count, cap.lines
    assert [f[2] for f in frames] == [f"123#{i:04X}CAFE" for i in range(count)]
    assert all(f[1] == vcan_channel for f in frames)
    stamps = [f[0] for f in frames]
    assert stamps == sorted(stamps)
    assert cap.proc.returncode == 0, f"candump exited with {cap.proc.returncode}"


def test_cansend_reaches_python_can(vcan_bus, run_proc, vcan_channel, time_scale):
    exe = shutil.which("cansend")
    assert exe, "cansend not found (Debian package can-utils)"
    rx = vcan_bus()
    run_proc([exe, vcan_channel, "18FF1234#0102030405060708"], timeout=5)
    run_proc([exe, vcan_channel, "321#DEAD"], timeout=5)
    got = [rx.recv(timeout=2.0 * time_scale) for _ in range(2)]
    assert got[0] is not None and got[1] is not None
    assert (got[0].arbitration_id, got[0].is_extended_id, bytes(got[0].data)) == (0x18FF1234, True, bytes(range(1, 9)))
    assert (got[1].arbitration_id, got[1].is_extended_id, bytes(got[1].data)) == (0x321, False, b"\xde\xad")


NUMBA_PROBE = r"""
import time
t0 = time.perf_counter()
import numpy as np
import numba
t1 = time.perf_counter()

@numba.njit(cache=False)
def f(x):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i]
    return s

x = np.arange(1000, dtype=np.float64)
assert f(x) == float(np.dot(x, x))
t2 = time.perf_counter()
print(f"numpy {np.__version__} numba {numba.__version__}: import {t1 - t0:.1f} s, first njit compile+run {t2 - t1:.1f} s")
"""


def test_numpy_and_numba_work(run_proc, vcan_report):
    """The HIL processes use numpy/numba from the host venv: they must run here
    (in the guest: TCG with -cpu max; the default CPU dies with SIGILL)."""
    res = run_proc([sys.executable, "-c", NUMBA_PROBE], timeout=20)
    vcan_report(res.stdout.strip().splitlines()[-1] + f" ({WHERE})")
