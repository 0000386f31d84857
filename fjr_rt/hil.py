"""The one-command HIL demo: emulator and controller as two processes on one bus."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .runtime.busio import vcan_available


@dataclass
class HilResult:
    out: Path
    bus_args: list[str]
    controller_status: int
    emulator_status: int
    controller: dict = field(default_factory=dict)
    emulator: dict = field(default_factory=dict)
    auth: bool = False

    @property
    def ok(self) -> bool:
        return self.controller_status == 0 and self.emulator_status == 0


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
            quiet: bool = False, auth: bool = False) -> HilResult:
    """Start the emulator, then the controller; wait for the controller; stop the emulator.

    ``auth``: an ephemeral key for this pair only (a 0600 file in a private temporary
    directory, removed afterwards); every frame is authenticated (CAN FD)."""
    keydir = tempfile.mkdtemp(prefix="fjr-key-") if auth else None
    try:
        auth_args: list[str] = []
        if keydir is not None:
            from .protocol.secoc import write_key

            key = write_key(Path(keydir) / "pair.key")
            overlay = Path(keydir) / "auth.yaml"
            overlay.write_text("bus: " + json.dumps({"auth_key_file": str(key)}) + "\n")
            auth_args = ["--config", str(overlay)]
        res = _run_pair(case, mode, out, duration, bus_args, (extra_args or []) + auth_args,
                        controller_args, emulator_args, timeout, quiet)
        res.auth = auth
        return res
    finally:
        if keydir is not None:
            shutil.rmtree(keydir, ignore_errors=True)


def _run_pair(case, mode, out, duration, bus_args, extra_args, controller_args, emulator_args,
              timeout, quiet) -> HilResult:
    out = Path(out or f"runs/hil-case{case}-{mode}")
    bus_args = bus_args or default_bus_args()
    common = bus_args + ["--mode", mode, "--case", str(case)] + (extra_args or [])
    emu_cmd = [sys.executable, "-m", "fjr_rt.cli.emulator", *common, "--out", str(out / "emulator"),
               *(emulator_args or [])]
    ctl_cmd = [sys.executable, "-m", "fjr_rt.cli.controller", *common, "--out", str(out / "controller"),
               *(["--duration", str(duration)] if duration else []), *(controller_args or [])]
    stderr = subprocess.DEVNULL if quiet else None
    emu = subprocess.Popen(emu_cmd, stdin=subprocess.DEVNULL, stderr=stderr)
    try:
        time.sleep(0.3)  # let the emulator join the bus before the controller's first frames
        ctl = subprocess.Popen(ctl_cmd, stdin=subprocess.DEVNULL, stderr=stderr)
        limit = timeout or (60.0 + 20.0 * (duration or 20.0))
        try:
            ctl_status = ctl.wait(timeout=limit)
        except subprocess.TimeoutExpired:
            ctl.send_signal(signal.SIGTERM)
            ctl_status = ctl.wait(timeout=10)
    except BaseException:
        for p in (emu,):
            p.kill()
        raise
    emu.send_signal(signal.SIGTERM)
    try:
        emu_status = emu.wait(timeout=15)
    except subprocess.TimeoutExpired:
        emu.kill()
        emu_status = emu.wait()
    return HilResult(out, bus_args, ctl_status, emu_status,
                     _read_json(out / "controller" / "summary.json"),
                     _read_json(out / "emulator" / "summary.json"))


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
