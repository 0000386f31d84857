"""RunRecorder: the writer thread formats after each cycle's kick (maybe_flush) within a budget,
and still writes and flushes everything (lossless), in order."""
from __future__ import annotations

import time

import can

from fjr_rt.runtime.recorder import RunRecorder, read_trace


class TinyBudget(RunRecorder):
    DRAIN_BUDGET = 1e-6  # a kicked drain writes about one item


def _lines(path) -> int:
    return max(0, len(path.read_text().splitlines()) - 1)  # minus the header


def test_kicked_writer_with_a_tiny_budget_still_writes_everything(tmp_path):
    rec = TinyBudget(tmp_path, ("k", "x"), flush_interval=0.1)
    n = 3000
    for k in range(n):
        rec.row((k, k * 0.5))
        rec.frame(can.Message(arbitration_id=0x201, data=bytes([k % 256]), timestamp=time.time()))
        if k % 10 == 0:
            rec.maybe_flush()  # a kick every "cycle"
    end = time.monotonic() + 3.0  # kicks alone (~1 item each, 1 per ms) would need > 6 s
    while _lines(tmp_path / "trace.csv") < n and time.monotonic() < end:
        rec.maybe_flush()
        time.sleep(0.001)
    # the budget held each kicked drain to ~1 item; the overdue rule drained the rest and flushed
    assert _lines(tmp_path / "trace.csv") == n
    rec.close()
    cols, data = read_trace(tmp_path / "trace.csv")
    assert cols == ("k", "x")
    assert data[:, 0].tolist() == list(range(n)) and data[-1, 1] == (n - 1) * 0.5
    assert len((tmp_path / "frames.log").read_text().splitlines()) == n


def test_close_writes_what_the_kicks_left(tmp_path):
    rec = TinyBudget(tmp_path, ("k",), flush_interval=10.0)  # no overdue drain during the test
    for k in range(500):
        rec.row((k,))
    rec.maybe_flush()
    rec.close()
    _cols, data = read_trace(tmp_path / "trace.csv")
    assert data[:, 0].tolist() == list(range(500))
