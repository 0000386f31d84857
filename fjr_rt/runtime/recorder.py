"""Run records that survive a crash: append-only files flushed at least every 100 ms.

A run directory holds
    frames.log    every frame sent and received, candump -L format (python-can
                  CanutilsLogWriter; readable by can-utils and ``python -m cantools decode``)
    trace.csv     one row per control cycle (or emulator step), floats as shortest repr
    events.jsonl  state changes, faults, start/stop, one JSON object per line (flushed at once)
    summary.json  written at the end: counters and timing statistics
After a kill the files are complete up to the last flush; after a clean stop, complete.

The real-time cycle only appends: :meth:`RunRecorder.row` queues the values as they are and
:meth:`RunRecorder.frame` queues the message; a writer thread formats them (shortest-repr
CSV, candump lines) and writes them. It runs when the cycle is done: :meth:`maybe_flush`,
called after each cycle, kicks it, and it formats for at most ``DRAIN_BUDGET`` (the cycle
sleeps in the bus until its next deadline meanwhile), yielding the interpreter every 100 us.
Without kicks, and whenever ``flush_interval / 2`` (50 ms by default) has passed since the
queues were last empty, it drains them completely; the files are flushed at least every
``flush_interval / 2`` while anything is written. Lossless: the queues are unbounded between
drains and :meth:`close` drains what is left.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any
from collections.abc import Iterable, Sequence

import can
import numpy as np

from ..files import atomic_write_text
from .busio import data_frame

FLUSH_INTERVAL = 0.1  # s


def _fmt(v: Any) -> str:
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(int(v))
    return repr(float(v))


def log_channel(channel: str) -> str:
    """A channel name candump-log readers accept (``[A-Za-z0-9]+``, e.g. vcan0).

    cantools' candump-log pattern rejects a udp_multicast group such as 239.255.1.2;
    such channels are logged as ``udp0`` (the group is in events.jsonl)."""
    channel = str(channel)
    return channel if re.fullmatch(r"[A-Za-z][A-Za-z0-9]*", channel) else "udp0"


class RunRecorder:
    """Records of one run (see the module docstring); ``row``/``frame`` are cheap appends."""

    #: formatting time between two yields of the interpreter to the cycle, s: one row or
    #: frame takes 5-20 us, so the cycle waits about this long for the GIL (with 32 items
    #: between yields, as first written, up to ~0.5 ms: the p99 of its compute and period
    #: error; with one item, a busy lock-step cycle starved the writer, whose record then
    #: lagged by most of a second)
    YIELD_AFTER = 1e-4
    #: formatting time the writer spends after each cycle's :meth:`maybe_flush` (its kick),
    #: s: right after a cycle the loop sleeps in the bus until its next deadline, so the
    #: writer formats while the cycle does not need the interpreter; what is left waits for
    #: the next kick (one row or frame takes 5-20 us: 1 kHz of kicks drains ~10x the rate a
    #: 1 ms pair records). Without kicks (a lock-step wait, the start) it drains every
    #: flush_interval / 2 as before, and always completely once that long has passed.
    DRAIN_BUDGET = 3e-4

    def __init__(self, out_dir: str | Path, columns: Sequence[str], channel: str = "can0",
                 flush_interval: float = FLUSH_INTERVAL, writer_thread: bool = True) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.channel = log_channel(channel)
        self.columns = tuple(columns)
        self._frames = open(self.dir / "frames.log", "w", buffering=1 << 16)
        self._frame_writer = can.CanutilsLogWriter(self._frames, channel=self.channel)
        self._trace = open(self.dir / "trace.csv", "w", buffering=1 << 16)
        if self._trace.tell() == 0:
            self._trace.write(",".join(self.columns) + "\n")
        self._events = open(self.dir / "events.jsonl", "w", buffering=1)
        # deque.append / popleft are atomic: the cycle appends, the writer pops
        self._pending_rows: deque = deque()
        self._pending_frames: deque = deque()
        self._drain_lock = threading.Lock()
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self.rows_written = 0
        self.frames_written = 0
        self.closed = False
        self._stop = threading.Event()
        self._kick = threading.Event()
        self._last_full_drain = time.monotonic()
        self._writer: threading.Thread | None = None
        self.writer_error: BaseException | None = None
        if writer_thread:
            self._writer = threading.Thread(target=self._writer_loop, name="fjr-recorder",
                                            daemon=True)
            self._writer.start()

    # -- recording (hot path: appends only) -----------------------------------------
    def frame(self, msg: can.Message) -> None:
        """Log one frame (sent or received); ``msg.timestamp`` must be set."""
        msg.channel = self.channel  # udp_multicast reports its group address as the channel
        self._pending_frames.append(msg)
        self.frames_written += 1

    def frame_data(self, timestamp: float, fid: int, data: bytes, fd: bool) -> None:
        """Log one frame this process sent (standard ID; bitrate switch with FD) from its
        parts: the writer thread builds the message (:meth:`frame` without one on the hot path)."""
        self._pending_frames.append((timestamp, fid, data, fd))
        self.frames_written += 1

    def row(self, values: Iterable[Any]) -> None:
        """One trace row; floats as their shortest round-trip repr (bit-exact on reading)."""
        self._pending_rows.append(values if isinstance(values, tuple) else tuple(values))
        self.rows_written += 1

    def event(self, kind: str, **fields: Any) -> None:
        rec = {"t": time.time(), "event": kind, **fields}
        self._events.write(json.dumps(rec, default=str) + "\n")

    # -- writing (writer thread, or the caller without one) -----------------------------
    def _drain(self, yield_between_chunks: bool, budget: float | None = None) -> None:
        """Format and write what is queued (at most ``budget`` s of it, if given), then flush
        the files unless this was a budgeted drain less than flush_interval / 2 after the
        last flush."""
        with self._drain_lock:
            rows = self._pending_rows
            frames = self._pending_frames
            lines: list[str] = []
            start = time.perf_counter()
            end = math.inf if budget is None else start + budget
            slice_end = start + self.YIELD_AFTER

            def pace() -> bool:
                """Yield the interpreter every YIELD_AFTER; False once the budget is spent."""
                nonlocal slice_end
                t = time.perf_counter()
                if yield_between_chunks and t >= slice_end:
                    time.sleep(0)
                    t = time.perf_counter()
                    slice_end = t + self.YIELD_AFTER
                return t < end

            while rows:
                lines.append(",".join(map(_fmt, rows.popleft())))
                if not pace():
                    break
            if lines:
                self._trace.write("\n".join(lines) + "\n")
            while frames and time.perf_counter() < end:
                msg = frames.popleft()
                if type(msg) is tuple:  # frame_data()
                    ts, fid, data, fd = msg
                    msg = data_frame(fid, data, ts, fd, self.channel)
                self._frame_writer.on_message_received(msg)
                if not pace():
                    break
            t = time.monotonic()
            if not rows and not frames:
                self._last_full_drain = t
            if budget is None or t - self._last_flush >= self.flush_interval / 2:
                self._trace.flush()
                self._frames.flush()
                self._events.flush()
                self._last_flush = t

    def _writer_loop(self) -> None:
        try:
            while not self._stop.is_set():
                kicked = self._kick.wait(self.flush_interval / 2)
                self._kick.clear()
                if self._stop.is_set():
                    break
                overdue = time.monotonic() - self._last_full_drain >= self.flush_interval / 2
                self._drain(True, self.DRAIN_BUDGET if kicked and not overdue else None)
        except BaseException as exc:  # noqa: BLE001 - kept for close(); the cycle must not die
            self.writer_error = exc

    def maybe_flush(self, t: float | None = None) -> None:
        """Called after each cycle: lets the writer thread format now, while the cycle waits
        for its next deadline; without a writer thread, flushes if ``flush_interval`` has
        passed."""
        if self._writer is not None and self._writer.is_alive():
            self._kick.set()
            return
        t = time.monotonic() if t is None else t
        if t - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Format and write everything queued, then flush the files (synchronous)."""
        self._drain(False)

    def write_summary(self, summary: dict) -> None:
        atomic_write_text(self.dir / "summary.json", json.dumps(summary, indent=2, default=str) + "\n")

    def close(self) -> None:
        if self.closed:
            return
        self._stop.set()
        self._kick.set()
        if self._writer is not None:
            self._writer.join()
        self.flush()
        for f in (self._trace, self._frames, self._events):
            f.close()
        self.closed = True


def read_events(path: str | Path) -> list[dict]:
    """The complete, parseable lines of an ``events.jsonl`` (a killed run may end mid-line)."""
    try:
        text = Path(path).read_text()
    except OSError:
        return []
    out = []
    for line in text.splitlines(keepends=True):
        if line.endswith("\n"):
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out


def read_trace(path: str | Path) -> tuple[tuple[str, ...], np.ndarray]:
    """Columns and data of a run's trace.csv (complete rows only: a killed run may end mid-line)."""
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip().split(",")
        rows = [line for line in f if line.endswith("\n") and line.count(",") == len(header) - 1]
    data = np.array([[float(v) for v in r.split(",")] for r in rows]) if rows else np.zeros((0, len(header)))
    return tuple(header), data
