"""The one-command HIL demo: emulator and controller as two processes on one bus.

The processes are started and stopped by the pair harness (:mod:`fjr_rt.pair`)."""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
import signal
import threading
import time
from signal import SIGTERM
from collections.abc import Sequence

import numpy as np

from .pair import JOIN_DELAY, Pair, PairBus, default_bus
from .runtime.recorder import read_trace

#: What fjr-hil forwards to both processes (and exits 128 + the signal number on).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

__all__ = ["HilResult", "compare_with_offline", "default_bus_args", "read_trace", "run_hil"]


@dataclass
class HilResult:
    out: Path
    bus_args: list[str]
    controller_status: int
    emulator_status: int
    controller: dict = field(default_factory=dict)
    emulator: dict = field(default_factory=dict)
    auth: bool = False  # the pair authenticated its frames with an ephemeral key
    stop_signal: int | None = None  # SIGINT/SIGTERM/SIGHUP forwarded to both (the run was stopped)

    @property
    def ok(self) -> bool:
        return self.controller_status == 0 and self.emulator_status == 0 and self.stop_signal is None


def default_bus_args() -> list[str]:
    """SocketCAN vcan0 when it exists, otherwise udp_multicast on a private group and port."""
    return default_bus().args


def run_hil(case: int = 1, mode: str = "lockstep", out: str | Path | None = None,
            duration: float | None = None, bus: PairBus | None = None,
            extra_args: Sequence[str] = (), controller_args: Sequence[str] = (),
            emulator_args: Sequence[str] = (), timeout: float | None = None,
            quiet: bool = False, auth: bool = False) -> HilResult:
    """Start the emulator, then the controller; wait for the controller; stop the emulator.

    ``extra_args`` go to both processes; the controller runs ``duration`` s (default: the
    config's). Past ``timeout`` (default 60 s + 20 x the duration) the controller is stopped.
    SIGINT, SIGTERM and SIGHUP (in the main thread) are forwarded to both processes, which stop
    cleanly; both are waited for as usual and ``stop_signal`` says which signal it was.
    ``auth``: an ephemeral key for this pair only (a 0600 file in a private temporary
    directory, removed afterwards); every frame is authenticated (CAN FD)."""
    keydir = tempfile.mkdtemp(prefix="fjr-key-") if auth else None
    try:
        if keydir is not None:
            from .protocol.secoc import write_key

            key = write_key(Path(keydir) / "pair.key")
            overlay = Path(keydir) / "auth.yaml"
            overlay.write_text("bus: " + json.dumps({"auth_key_file": str(key)}) + "\n")
            extra_args = [*extra_args, "--config", str(overlay)]
        res = _run_pair(case, mode, out, duration, bus, extra_args, controller_args, emulator_args,
                        timeout, quiet)
        res.auth = auth
        return res
    finally:
        if keydir is not None:
            shutil.rmtree(keydir, ignore_errors=True)


def _run_pair(case, mode, out, duration, bus, extra_args, controller_args, emulator_args,
              timeout, quiet) -> HilResult:
    out = Path(out or f"runs/hil-case{case}-{mode}")
    pair = Pair(out, bus, mode=mode, case=case, args=extra_args,
                controller_args=[*(["--duration", str(duration)] if duration else []), *controller_args],
                emulator_args=emulator_args, output="devnull" if quiet else "inherit")
    stop: list[int] = []

    def forward(signum, _frame) -> None:
        if not stop:
            stop.append(signum)
        pair.signal_all(signum)

    saved = {}
    if threading.current_thread() is threading.main_thread():
        saved = {sig: signal.signal(sig, forward) for sig in STOP_SIGNALS}
    try:
        pair.start("emulator")
        time.sleep(JOIN_DELAY)
        if not stop:  # a stop signal while the emulator was joining: no controller
            pair.start("controller")
        status = pair.finish(timeout or (60.0 + 20.0 * (duration or 20.0)))
    except BaseException:  # anything else: stop both the way a user would (their records close)
        for p in pair.alive():
            p.stop(SIGTERM)
        raise
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        pair.cleanup()
    ctl = pair.procs.get("controller")
    return HilResult(out, pair.bus.args, status.get("controller", -stop[0] if stop else -1), status["emulator"],
                     ctl.summary() if ctl else {}, pair.procs["emulator"].summary(),
                     stop_signal=stop[0] if stop else None)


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
