"""The one-command HIL demo: emulator and controller as two processes on one bus."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .runtime.busio import vcan_available

#: What fjr-hil forwards to both children (and exits 128 + signal number on).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@dataclass
class HilResult:
    out: Path
    bus_args: list[str]
    controller_status: int
    emulator_status: int
    controller: dict = field(default_factory=dict)
    emulator: dict = field(default_factory=dict)
    stop_signal: int | None = None  # SIGINT/SIGTERM/SIGHUP that stopped the run (forwarded)

    @property
    def ok(self) -> bool:
        return self.controller_status == 0 and self.emulator_status == 0 and self.stop_signal is None


def default_bus_args(port: int | None = None) -> list[str]:
    """SocketCAN vcan0 when it exists, otherwise udp_multicast on a private group and port."""
    if vcan_available("vcan0"):
        return ["--interface", "socketcan", "--channel", "vcan0"]
    rnd = random.Random(os.getpid() ^ time.time_ns())
    port = port or rnd.randrange(20000, 60000)
    group = f"239.255.{rnd.randrange(1, 255)}.{rnd.randrange(1, 255)}"  # administratively scoped
    return ["--interface", "udp_multicast", "--channel", group, "--bus-kwargs", f"port={port}"]


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def run_hil(case: int = 1, mode: str = "lockstep", out: str | Path | None = None,
            duration: float | None = None, bus_args: list[str] | None = None,
            extra_args: list[str] | None = None, controller_args: list[str] | None = None,
            emulator_args: list[str] | None = None, timeout: float | None = None,
            quiet: bool = False) -> HilResult:
    """Start the emulator, then the controller; wait for the controller; stop the emulator."""
    out = Path(out or f"runs/hil-case{case}-{mode}")
    bus_args = bus_args or default_bus_args()
    common = bus_args + ["--mode", mode, "--case", str(case)] + (extra_args or [])
    emu_cmd = [sys.executable, "-m", "fjr_rt.cli.emulator", *common, "--out", str(out / "emulator"),
               *(emulator_args or [])]
    ctl_cmd = [sys.executable, "-m", "fjr_rt.cli.controller", *common, "--out", str(out / "controller"),
               *(["--duration", str(duration)] if duration else []), *(controller_args or [])]
    stderr = subprocess.DEVNULL if quiet else None
    children: list[subprocess.Popen] = []
    stop: list[int] = []

    def forward(signum, _frame) -> None:
        """SIGINT/SIGTERM/SIGHUP to fjr-hil: the same signal to both children (each stops
        cleanly: zero command, record, summary); then they are waited for as usual."""
        if not stop:
            stop.append(signum)
        for p in children:
            if p.poll() is None:
                p.send_signal(signum)

    saved = {}
    if threading.current_thread() is threading.main_thread():
        saved = {sig: signal.signal(sig, forward) for sig in STOP_SIGNALS}
    try:
        emu = subprocess.Popen(emu_cmd, stdin=subprocess.DEVNULL, stderr=stderr)
        children.append(emu)
        ctl = None
        try:
            time.sleep(0.3)  # let the emulator join the bus before the controller's first frames
            if not stop:
                ctl = subprocess.Popen(ctl_cmd, stdin=subprocess.DEVNULL, stderr=stderr)
                children.append(ctl)
                limit = timeout or (60.0 + 20.0 * (duration or 20.0))
                try:
                    ctl_status = _wait(ctl, limit)
                except subprocess.TimeoutExpired:
                    ctl.send_signal(signal.SIGTERM)
                    ctl_status = _wait(ctl, 10)
            else:
                ctl_status = -stop[0]
        except BaseException:
            for p in children:
                if p.poll() is None:
                    p.kill()
            for p in children:
                p.wait()
            raise
        if emu.poll() is None and not stop:
            emu.send_signal(signal.SIGTERM)
        try:
            emu_status = _wait(emu, 15)
        except subprocess.TimeoutExpired:
            emu.kill()
            emu_status = emu.wait()
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    return HilResult(out, bus_args, ctl_status, emu_status,
                     _read_json(out / "controller" / "summary.json"),
                     _read_json(out / "emulator" / "summary.json"), stop[0] if stop else None)


def _wait(p: subprocess.Popen, timeout: float) -> int:
    """Popen.wait that a forwarded signal does not interrupt (the handler returns)."""
    end = time.monotonic() + timeout
    while True:
        try:
            return p.wait(timeout=max(end - time.monotonic(), 0.0))
        except InterruptedError:  # pragma: no cover - PEP 475 retries, kept for clarity
            continue


def read_trace(path: str | Path) -> tuple[tuple[str, ...], np.ndarray]:
    """Columns and data of a run's trace.csv (complete rows only)."""
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip().split(",")
        rows = [line for line in f if line.endswith("\n") and line.count(",") == len(header) - 1]
    data = np.array([[float(v) for v in r.split(",")] for r in rows]) if rows else np.zeros((0, len(header)))
    return tuple(header), data


def compare_with_offline(out: str | Path, trace) -> tuple[int, float, float, float]:
    """Lock-step run vs offline trace: (cycles compared, max |dtheta|, max |du|, max |d||Theta|||).

    Rows are matched by their cycle/step index (a retried SYNC(0) repeats row 0)."""
    out = Path(out)
    cols, c = read_trace(out / "controller" / "trace.csv")
    ecols, e = read_trace(out / "emulator" / "trace.csv")
    ci = c[:, cols.index("cycle")].astype(int)
    ei = e[:, ecols.index("step")].astype(int)
    n_off = len(trace.data)
    ci_ok, ei_ok = ci < n_off, ei < n_off
    du = np.abs(c[ci_ok][:, [cols.index("u1"), cols.index("u2")]] - trace.pair("u")[ci[ci_ok]])
    dth = np.abs(e[ei_ok][:, [ecols.index("theta1"), ecols.index("theta2")]] - trace.pair("theta")[ei[ei_ok]])
    dTh = np.abs(c[ci_ok][:, [cols.index("Theta_norm1"), cols.index("Theta_norm2")]]
                 - trace.pair("Theta_norm")[ci[ci_ok]])
    n = len(set(ci[ci_ok].tolist()))
    m = lambda a: float(a.max()) if a.size else float("nan")  # noqa: E731
    return n, m(dth), m(du), m(dTh)
