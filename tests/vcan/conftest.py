"""SocketCAN tier: tests that need a real ``vcan0`` (python-can ``socketcan``).

Run it with ``make test-vcan`` (``tools/vcan/test_vcan.sh``): directly on a host
that has ``vcan0``, otherwise inside a QEMU guest (see docs/vcan.md).

Collection policy
-----------------
The main suite (``pytest`` from the repository root, ``testpaths = tests``) must
neither fail nor silently pass because of this directory, so it is *not
collected* unless ``FJR_VCAN=1`` (the tier script sets it).  A line in the
terminal summary says so.  When ``FJR_VCAN=1`` and ``vcan0`` is missing or
unusable, every test here ERRORS: the tier fails, it never skips.

Fixtures for HIL tests in this directory
----------------------------------------
``vcan_channel``   "vcan0" (or ``$FJR_VCAN_CHANNEL``), checked to be usable.
``vcan_bus``       factory: ``vcan_bus()`` -> a python-can socketcan Bus, shut down after the test.
``time_scale``     factor by which wall-clock budgets must be stretched (about 15-40 in
                   the emulated guest, 1 on a real host; ``$FJR_VCAN_TIME_SCALE``).
``guest_timeout``  ``guest_timeout(seconds_on_host)`` -> scaled timeout in seconds.
``run_proc``       ``run_proc(args, timeout=seconds_on_host, **popen_kw)`` runs a
                   subprocess with a scaled timeout, kills its process group on
                   timeout and fails the test with its output.
``candump``        ``with candump() as cap: ...; cap.lines`` captures ``candump -L`` output
                   (``candump_module``: the same for module-scoped fixtures).
``vcan_link``      ``vcan_link("down")``/``("up")``: ``ip link set``; vcan0 is up again after the test.
``vcan_report``    ``vcan_report("text")`` adds a line to the tier's terminal summary
                   (for measurements that are reported, not asserted).
"""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest

ENABLED = os.environ.get("FJR_VCAN") == "1"
IN_GUEST = os.environ.get("FJR_VCAN_GUEST") == "1"
CHANNEL = os.environ.get("FJR_VCAN_CHANNEL", "vcan0")
NOT_AVAILABLE = "SocketCAN vcan0 not available on this host; run `make test-vcan`"

if not ENABLED:
    # Keep the whole directory out of the main suite (see module docstring).
    collect_ignore_glob = ["*"]

_REPORT: list[str] = []


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not ENABLED:
        terminalreporter.write_line(
            f"NOTE: tests/vcan (SocketCAN tier) not collected: {NOT_AVAILABLE} "
            "(or set FJR_VCAN=1)", yellow=True)
        return
    if _REPORT:
        terminalreporter.section("SocketCAN tier report (measured, not asserted)")
        for line in _REPORT:
            terminalreporter.write_line(line)


def _default_time_scale() -> float:
    env = os.environ.get("FJR_VCAN_TIME_SCALE")
    if env:
        return float(env)
    # TCG emulation: CPU-bound Python ~14x slower, process start + imports over
    # 9p ~30-40x slower than on the host (docs/vcan.md).
    return 30.0 if IN_GUEST else 1.0


TIME_SCALE = _default_time_scale()


def vcan_problem(channel: str = CHANNEL) -> str | None:
    """None if ``channel`` is a usable SocketCAN interface, else why not."""
    sysfs = Path("/sys/class/net") / channel
    if not sysfs.exists():
        return f"network interface {channel} does not exist"
    try:
        if int((sysfs / "type").read_text()) != 280:  # ARPHRD_CAN
            return f"{channel} is not a CAN interface"
        if not int((sysfs / "flags").read_text(), 16) & 0x1:  # IFF_UP
            return f"{channel} is down (ip link set up {channel})"
    except OSError as exc:
        return f"cannot read {sysfs}: {exc}"
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind((channel,))
    except (OSError, AttributeError) as exc:
        return f"cannot open a CAN_RAW socket on {channel}: {exc}"
    return None


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    problem = vcan_problem(CHANNEL)
    if problem:
        if ENABLED:
            pytest.fail(f"SocketCAN tier: {problem} ({NOT_AVAILABLE})", pytrace=False)
        pytest.skip(f"{NOT_AVAILABLE}: {problem}")
    return CHANNEL


@pytest.fixture(autouse=True)
def _require_vcan(vcan_channel):
    """Every test of the tier needs vcan0; without it they error (under FJR_VCAN=1)."""


@pytest.fixture
def vcan_bus(vcan_channel):
    import can

    buses = []

    def make(**kwargs):
        kwargs.setdefault("interface", "socketcan")
        kwargs.setdefault("channel", vcan_channel)
        bus = can.Bus(**kwargs)
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        bus.shutdown()


@pytest.fixture(scope="session")
def time_scale() -> float:
    return TIME_SCALE


@pytest.fixture(scope="session")
def guest_timeout():
    def scaled(seconds_on_host: float) -> float:
        return seconds_on_host * TIME_SCALE

    return scaled


def _kill_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)


@pytest.fixture
def run_proc():
    """Run a subprocess (own process group) with a time-scaled timeout."""

    def run(args, timeout: float = 10.0, check: bool = True, **kwargs) -> subprocess.CompletedProcess:
        limit = timeout * TIME_SCALE
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.STDOUT)
        kwargs.setdefault("text", True)
        proc = subprocess.Popen(args, start_new_session=True, **kwargs)
        try:
            out, err = proc.communicate(timeout=limit)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            out, err = proc.communicate()
            pytest.fail(f"{args!r} did not finish within {limit:.0f} s "
                        f"({timeout} s x time scale {TIME_SCALE}); output:\n{out}\n{err or ''}",
                        pytrace=False)
        result = subprocess.CompletedProcess(args, proc.returncode, out, err)
        if check and proc.returncode != 0:
            pytest.fail(f"{args!r} exited with {proc.returncode}; output:\n{out}\n{err or ''}",
                        pytrace=False)
        return result

    return run


class CandumpCapture:
    """``candump -L <channel>`` in the background; lines collected in ``self.lines``.

    ``ready()`` returns once candump demonstrably receives (a probe frame shows
    up), so no frame sent afterwards is missed.  On exit the probe lines are
    dropped from ``lines`` (probe id: ``PROBE_ID``, 11-bit).
    """

    PROBE_ID = 0x7FE

    def __init__(self, channel: str, extra_args=()):
        exe = shutil.which("candump")
        if exe is None:
            pytest.fail("candump not found (Debian package can-utils)", pytrace=False)
        args = [exe, "-L", *extra_args, channel]
        if shutil.which("stdbuf"):
            args = [shutil.which("stdbuf"), "-oL", *args]  # line-buffered through the pipe
        self.channel = channel
        self.args = args
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.proc: subprocess.Popen | None = None

    def _reader(self):
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def wait_for(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not any(predicate(line) for line in self.lines):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
        return True

    def ready(self, timeout_on_host: float = 5.0) -> None:
        import can

        probe = f"{self.channel} {self.PROBE_ID:03X}#"
        with can.Bus(interface="socketcan", channel=self.channel) as bus:
            deadline = time.monotonic() + timeout_on_host * TIME_SCALE
            while time.monotonic() < deadline:
                bus.send(can.Message(arbitration_id=self.PROBE_ID, is_extended_id=False, data=b""))
                if self.wait_for(lambda line: probe in line, 0.2):
                    return
                if self.proc is not None and self.proc.poll() is not None:
                    break
        pytest.fail(f"candump did not start receiving on {self.channel}: {self.lines!r}", pytrace=False)

    def __enter__(self):
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, start_new_session=True)
        self._thread = threading.Thread(target=self._reader, daemon=True)
        self._thread.start()
        self.ready()
        return self

    def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # candump flushes and exits cleanly
            try:
                self.proc.wait(timeout=5 * TIME_SCALE)
            except subprocess.TimeoutExpired:
                _kill_group(self.proc)
                self.proc.wait()
        self._thread.join(timeout=5 * TIME_SCALE)
        probe = f"{self.channel} {self.PROBE_ID:03X}#"
        with self._cond:
            self.lines = [line for line in self.lines if probe not in line]

    def __exit__(self, *exc):
        self.stop()
        return False

    def frames(self) -> list[tuple[float, str, str]]:
        """Parsed ``(timestamp, channel, "ID#DATA")`` of the captured lines."""
        out = []
        for line in self.lines:
            parts = line.split()
            if len(parts) == 3 and parts[0].startswith("("):
                out.append((float(parts[0].strip("()")), parts[1], parts[2]))
        return out


@pytest.fixture
def candump(vcan_channel):
    captures: list[CandumpCapture] = []

    def make(channel: str | None = None, extra_args=()):
        cap = CandumpCapture(channel or vcan_channel, extra_args)
        captures.append(cap)
        return cap

    yield make
    for cap in captures:
        cap.stop()


@pytest.fixture(scope="module")
def candump_module(vcan_channel):
    """As ``candump``, for module-scoped fixtures (one capture shared by several tests)."""
    captures: list[CandumpCapture] = []

    def make(channel: str | None = None, extra_args=()):
        cap = CandumpCapture(channel or vcan_channel, extra_args)
        captures.append(cap)
        return cap

    yield make
    for cap in captures:
        cap.stop()


def _ip_link_set(channel: str, state: str) -> None:
    res = subprocess.run(["ip", "link", "set", channel, state], capture_output=True, text=True,
                         timeout=10 * TIME_SCALE)
    if res.returncode != 0:
        pytest.fail(f"ip link set {channel} {state}: {res.stderr.strip()}", pytrace=False)


@pytest.fixture
def vcan_link(vcan_channel):
    """``vcan_link("down")`` / ``vcan_link("up")``: ``ip link set vcan0 ...`` (root).
    Whatever the test did, vcan0 is up again after it (checked: an error otherwise)."""

    def set_state(state: str) -> None:
        _ip_link_set(vcan_channel, state)

    yield set_state
    if vcan_problem(vcan_channel):
        _ip_link_set(vcan_channel, "up")
    problem = vcan_problem(vcan_channel)
    if problem:
        pytest.fail(f"{vcan_channel} not restored after the test: {problem}", pytrace=False)


@pytest.fixture(scope="session")
def vcan_report():
    def add(text: str) -> None:
        _REPORT.append(text)

    return add
