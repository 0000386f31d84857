"""Fixed-period timing on absolute deadlines, cycle statistics, and real-time process setup."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

now = time.monotonic
RTT_SAMPLES = 100_000  # round-trip samples kept for the summary (the newest)


class Deadlines:
    """Absolute deadlines on a fixed grid first, first + period, ...

    When a cycle ends after the next deadline has already passed, the missed deadlines
    are skipped and the grid phase is kept (as ros2_control's controller manager does),
    rather than firing a burst of catch-up cycles.
    """

    def __init__(self, period: float, first: float) -> None:
        self.period = period
        self.deadline = first
        self.skipped = 0

    def advance(self, t_now: float) -> int:
        """Move to the next deadline not yet passed at ``t_now``; returns deadlines skipped."""
        self.deadline += self.period
        if t_now > self.deadline:
            missed = int((t_now - self.deadline) // self.period) + 1
            self.deadline += missed * self.period
            self.skipped += missed
            return missed
        return 0


def phase_shift(offsets: np.ndarray | list[float], period: float, target: float) -> float:
    """How much later (s, in [0, period)) a grid of deadlines must move so that events seen
    ``offsets`` s after a deadline (any whole number of periods off: the offsets count mod
    ``period``) come ``target`` s after one: their circular mean minus ``target``, mod period."""
    a = np.asarray(offsets, dtype=float) % period * (2 * np.pi / period)
    mean = np.arctan2(np.sin(a).mean(), np.cos(a).mean()) / (2 * np.pi) * period
    return float((mean - target) % period)


@dataclass
class CycleStats:
    """Per-cycle timing samples (seconds), kept in preallocated arrays."""

    capacity: int = 1 << 20
    lateness: np.ndarray = field(init=False)
    compute: np.ndarray = field(init=False)
    sending: np.ndarray = field(init=False)  # of compute: the time inside bus.send calls
    ahead: np.ndarray = field(init=False)  # not in compute: the cycle's work done before its deadline
    # newest round trips only: a list grew by one float per cycle (~2 MB/min at 1 kHz, soak)
    rtt: deque[float] = field(default_factory=lambda: deque(maxlen=RTT_SAMPLES))
    n: int = 0
    paced: bool = True  # cycles run on deadlines (real-time); False in lock-step
    overruns: int = 0  # cycles that woke after their deadline had passed by > one period
    skipped: int = 0  # whole periods skipped to keep phase

    def __post_init__(self) -> None:
        self.lateness = np.zeros(self.capacity)
        self.compute = np.zeros(self.capacity)
        self.sending = np.zeros(self.capacity)
        self.ahead = np.zeros(self.capacity)

    def add(self, lateness: float, compute: float, sending: float = 0.0, ahead: float = 0.0) -> None:
        """One cycle: how late it woke, how long its work took (s), how much of that work
        was spent inside the interface's send calls (the kernel and python-can's packing:
        the transport's share, which the node's own code cannot shorten), and how long the
        part of its work prepared before its deadline took (0: none was)."""
        i = self.n % self.capacity
        self.lateness[i] = lateness
        self.compute[i] = compute
        self.sending[i] = sending
        self.ahead[i] = ahead
        self.n += 1

    def summary(self) -> dict:
        m = min(self.n, self.capacity)

        def q(a: np.ndarray) -> dict:
            if m == 0:
                return {"median_us": None, "p99_us": None, "max_us": None}
            return _quantiles(a[:m])

        rtt = np.array(self.rtt)
        ahead = self.ahead[:m]
        used = ahead > 0
        return {
            "cycles": self.n,
            # lock-step cycles have no deadline: no period error to report
            "period_error": q(self.lateness) if self.paced else None,
            "compute": q(self.compute),
            # of compute: inside bus.send (transport), and the rest (the node's own work)
            "compute_sending": q(self.sending),
            "compute_own": q(self.compute - self.sending),
            # work done before the deadline (bus.prepare_ahead: the step, prepared when its
            # input arrived), and the cycle's whole work: compute plus that
            "prepared_ahead": {"cycles": int(used.sum()),
                               **(_quantiles(ahead[used]) if used.any() else {})},
            "compute_with_ahead": q(self.compute + self.ahead),
            "overruns": self.overruns,
            "skipped_periods": self.skipped,
            "round_trip": {**_quantiles(rtt), "samples": int(rtt.size)} if rtt.size else None,
        }


def _quantiles(a: np.ndarray) -> dict:
    a = a * 1e6
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max())}


def format_timing(name: str, s: dict) -> str:
    def f(d: dict | None, key: str) -> str:
        return "n/a" if not d or d.get(key) is None else f"{d[key]:.0f}"

    pe, cp, rt = s["period_error"], s["compute"], s.get("round_trip")
    timing = (f"period error median/p99/max {f(pe, 'median_us')}/{f(pe, 'p99_us')}/{f(pe, 'max_us')} us"
              f"  overruns {s['overruns']}" if pe else "lock-step (no deadlines)")
    line = (f"  {name:<10} cycles {s['cycles']:>6}  {timing}"
            f"  compute median/p99 {f(cp, 'median_us')}/{f(cp, 'p99_us')} us")
    if rt:
        line += f"  round trip median/p99 {f(rt, 'median_us')}/{f(rt, 'p99_us')} us"
    return line


#: GIL switch interval of a node process, s (see :func:`set_gil_switch_interval`)
GIL_SWITCH_INTERVAL = 1e-4


def setup_realtime(priority: int = 50, cpu: int | None = None, lock_memory: bool = True) -> dict:
    """Ask for SCHED_FIFO, CPU affinity, locked memory and a frozen GC; report what was granted.

    Every request falls back cleanly when not permitted (unprivileged user, container).
    """
    granted: dict[str, str] = {}
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        granted["sched"] = f"SCHED_FIFO {priority}"
    except (PermissionError, OSError, AttributeError) as exc:
        granted["sched"] = f"SCHED_OTHER (SCHED_FIFO refused: {getattr(exc, 'strerror', exc)})"
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            granted["affinity"] = f"CPU {cpu}"
        except (OSError, ValueError) as exc:
            granted["affinity"] = f"none ({getattr(exc, 'strerror', exc)})"
    else:
        granted["affinity"] = "none requested"
    if lock_memory:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            MCL_CURRENT, MCL_FUTURE = 1, 2
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
                granted["memory"] = "locked (mlockall)"
            else:
                granted["memory"] = f"not locked ({os.strerror(ctypes.get_errno())})"
        except OSError as exc:
            granted["memory"] = f"not locked ({exc})"
    gc.collect()
    gc.freeze()
    granted["gc"] = "frozen after start-up"
    return granted


def set_gil_switch_interval() -> str:
    """A thread that holds the GIL (the recorder's writer) hands it to the cycle within
    GIL_SWITCH_INTERVAL when the cycle asks (Python's default, 5 ms, is five periods), and a
    busy lock-step cycle gives it back as often (else the writer starves). Every node, any mode."""
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    return f"switch interval {sys.getswitchinterval() * 1e6:.0f} us"
