"""The one HIL pair harness: fjr-emulator and fjr-controller as two processes on one bus.

Used by ``fjr-hil`` (:func:`fjr_rt.hil.run_hil`), the reliability suite
(``python -m fjr_rt.reliability``) and the HIL tests. Three pieces:

* :class:`PairBus` — the bus both processes open: SocketCAN vcan0 when it is usable,
  otherwise ``udp_multicast`` on a group and port private to this run (:func:`private_bus`);
* :class:`NodeProcess` — one started process and its run record (events, summary, trace);
* :class:`Pair` — starts, waits for and stops the processes of one run. Every child is
  spawned by :meth:`Pair.start` (one place for the command line and the environment) and
  every child still running when the pair is left is killed (:meth:`Pair.cleanup`, also on
  leaving a ``with`` block), so a pair never leaves an orphan behind.

The ordinary run (:meth:`Pair.run`): the emulator, a short pause for it to join the bus,
the controller; wait for the controller; then SIGTERM to the rest.
"""

from __future__ import annotations

import itertools
import json
import os
import random
from signal import SIGKILL, SIGTERM
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any
from collections.abc import Iterable, Mapping, Sequence

from .runtime.busio import UDP_HOP_LIMIT, vcan_available
from .runtime.recorder import read_events, read_trace

#: Working directory of the children (the checkout: relative config paths resolve).
REPO = Path(__file__).resolve().parent.parent
MODULES = {"emulator": "fjr_rt.cli.emulator", "controller": "fjr_rt.cli.controller"}
ROLES = tuple(MODULES)
JOIN_DELAY = 0.3  # s between the emulator's start and the controller's (it joins the bus first)
TERM_WAIT = 15.0  # s a process gets to exit after SIGTERM before SIGKILL


# -- the bus ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class PairBus:
    """The bus of one run: command-line arguments for the processes and can.Bus kwargs."""

    interface: str
    channel: str
    port: int | None = None

    @property
    def args(self) -> list[str]:
        a = ["--interface", self.interface, "--channel", self.channel]
        if self.port is not None:
            a += ["--bus-kwargs", f"port={self.port}"]
        return a

    @property
    def kwargs(self) -> dict[str, Any]:
        kw: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.port is not None:  # a third node's frames stay on this host, as the pair's do
            kw.update(port=self.port, fd=False, hop_limit=UDP_HOP_LIMIT)
        return kw

    def open(self) -> Any:
        """A python-can bus on the same channel (the test as a third node)."""
        import can

        return can.Bus(**self.kwargs)

    @property
    def echoes(self) -> bool:
        """udp_multicast delivers a node's own frames back to it."""
        return self.interface == "udp_multicast"


_rng = random.Random(os.getpid() ^ time.time_ns())
_port_base = _rng.randrange(0, 20000)
_runs = itertools.count()


def private_bus() -> PairBus:
    """udp_multicast on an administratively scoped group and a port no other run of this
    process uses (and, drawn at random per process, unlikely to be another process's)."""
    n = next(_runs)
    port = 20000 + (_port_base + 2 * n) % 40000
    group = f"239.255.{1 + _rng.randrange(250)}.{1 + n % 250}"
    return PairBus("udp_multicast", group, port)


def socketcan_bus(channel: str = "vcan0") -> PairBus:
    return PairBus("socketcan", channel)


def default_bus() -> PairBus:
    """SocketCAN vcan0 when it exists and is up, otherwise :func:`private_bus`."""
    return socketcan_bus() if vcan_available("vcan0") else private_bus()


# -- one process -----------------------------------------------------------------------------
@dataclass
class NodeProcess:
    """One started fjr-emulator or fjr-controller and its run directory ``out``."""

    role: str
    name: str
    out: Path
    popen: subprocess.Popen
    cmd: list[str]
    log: Path | None  # its stdout and stderr (None: inherited or discarded)
    new_session: bool = False
    started: float = field(default_factory=time.monotonic)
    t_wall: float = field(default_factory=time.time)
    killed_at: float | None = None  # time.time() of a SIGKILL sent through signal()

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def alive(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: int) -> float:
        """Send ``sig`` (if still running); returns the time.time() it was sent."""
        t = time.time()
        if self.alive():
            self.popen.send_signal(sig)
        if sig == SIGKILL:
            self.killed_at = t
        return t

    def wait(self, timeout: float | None = None) -> int:
        """Exit status; raises subprocess.TimeoutExpired (the process keeps running)."""
        return self.popen.wait(timeout=timeout)

    def stop(self, sig: int = SIGTERM, timeout: float = TERM_WAIT) -> int:
        """``sig`` if running, wait up to ``timeout`` s, then SIGKILL. Returns the exit status."""
        if self.alive():
            self.popen.send_signal(sig)
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            return self.popen.wait()

    def kill(self) -> None:
        """SIGKILL (its whole process group when it runs in a session of its own)."""
        if self.alive():
            try:
                if self.new_session:
                    os.killpg(self.popen.pid, SIGKILL)
                else:
                    self.popen.kill()
            except (ProcessLookupError, PermissionError):
                pass
        self.popen.wait()

    def stderr(self, tail: int | None = None) -> str:
        if self.log is None:
            return ""
        try:
            text = self.log.read_text(errors="replace")
        except OSError:
            return ""
        return text[-tail:] if tail else text

    # run record
    def events(self) -> list[dict]:
        return read_events(self.out / "events.jsonl")

    def event(self, kind: str, **match: Any) -> dict | None:
        """The first event ``kind`` with the fields ``match``, or None."""
        for e in self.events():
            if e.get("event") == kind and all(e.get(k) == v for k, v in match.items()):
                return e
        return None

    def wait_event(self, kind: str, timeout: float, poll: float = 0.05, **match: Any) -> dict | None:
        """Wait for :meth:`event`; None when ``timeout`` s pass or the process exits without it."""
        end = time.monotonic() + timeout
        while True:
            e = self.event(kind, **match)
            if e is not None:
                return e
            if not self.alive():
                return self.event(kind, **match)
            if time.monotonic() >= end:
                return None
            time.sleep(poll)

    def summary(self) -> dict:
        """summary.json ({} when it is missing or unreadable: a killed process writes none)."""
        return read_json(self.out / "summary.json")

    def trace(self):
        """(columns, data) of trace.csv (complete rows)."""
        return read_trace(self.out / "trace.csv")


def read_json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


# -- the pair --------------------------------------------------------------------------------
class Pair:
    """The processes of one HIL run on one bus (usually an emulator and a controller).

    ``args`` go to both processes, ``controller_args`` / ``emulator_args`` to one role.
    ``output``: "file" (``<node dir>.stderr`` beside each node's run directory), "inherit"
    (this terminal) or "devnull". ``env``: overrides of this process's environment for the
    children (a value of None removes the variable). ``new_session``: each child in a session
    of its own (a terminal's Ctrl-C then reaches only this process; :meth:`signal_all`
    forwards signals).
    """

    def __init__(self, out: str | Path, bus: PairBus | None = None, *, mode: str = "lockstep",
                 case: int | None = 1, args: Sequence[str] = (), controller_args: Sequence[str] = (),
                 emulator_args: Sequence[str] = (), output: str = "file",
                 env: Mapping[str, str | None] | None = None, cwd: str | Path = REPO,
                 new_session: bool = False, python: str | None = None) -> None:
        if output not in ("file", "inherit", "devnull"):
            raise ValueError(f"output must be file, inherit or devnull, got {output!r}")
        self.out = Path(out)
        self.bus = bus or default_bus()
        self.mode = mode
        self.case = case
        self.args = list(args)
        self.role_args = {"controller": list(controller_args), "emulator": list(emulator_args)}
        self.output = output
        self.env = dict(env or {})
        self.cwd = Path(cwd)
        self.new_session = new_session
        self.python = python
        self.procs: dict[str, NodeProcess] = {}

    # -- start ----------------------------------------------------------------------------
    def command(self, role: str, out: Path, extra: Iterable[str] = ()) -> list[str]:
        """The command line of one process of this pair."""
        case = ["--case", str(self.case)] if self.case is not None else []
        return [self.python or sys.executable, "-m", MODULES[role], *self.bus.args, "--mode", self.mode,
                *case, "--out", str(out), *self.args, *self.role_args[role], *extra]

    def child_env(self) -> dict[str, str]:
        env = dict(os.environ)
        for k, v in self.env.items():
            if v is None:
                env.pop(k, None)
            else:
                env[k] = v
        return env

    def start(self, role: str, name: str | None = None, extra: Iterable[str] = (),
              out: str | Path | None = None) -> NodeProcess:
        """Start one process (``name`` defaults to the role; run directory ``out`` to out/name)."""
        if role not in MODULES:
            raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
        name = name or role
        if name in self.procs and self.procs[name].alive():
            raise RuntimeError(f"{name} is already running")
        node_out = Path(out) if out is not None else self.out / name
        node_out.parent.mkdir(parents=True, exist_ok=True)
        cmd = self.command(role, node_out, extra)
        log: Path | None = None
        sink: IO | int | None
        if self.output == "file":
            log = node_out.parent / f"{node_out.name}.stderr"
            sink = open(log, "w")
        else:
            sink = subprocess.DEVNULL if self.output == "devnull" else None
        try:
            popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=sink if log else None,
                                     stderr=subprocess.STDOUT if log else sink, cwd=self.cwd,
                                     env=self.child_env(), start_new_session=self.new_session)
        finally:
            if log is not None:
                sink.close()  # type: ignore[union-attr]
        proc = NodeProcess(role, name, node_out, popen, cmd, log, self.new_session)
        self.procs[name] = proc
        return proc

    def start_both(self, join_delay: float = JOIN_DELAY) -> tuple[NodeProcess, NodeProcess]:
        """The emulator, a pause for it to join the bus, the controller."""
        emu = self.start("emulator")
        time.sleep(join_delay)
        return emu, self.start("controller")

    # -- wait and stop --------------------------------------------------------------------
    def wait_controller(self, timeout: float, name: str = "controller") -> int:
        """Wait for the controller's exit; past ``timeout`` s it gets SIGTERM (then SIGKILL)."""
        ctl = self.procs[name]
        try:
            return ctl.wait(timeout)
        except subprocess.TimeoutExpired:
            return ctl.stop(SIGTERM)

    def finish(self, timeout: float, term_wait: float = TERM_WAIT) -> dict[str, int]:
        """Wait for the controller (if one was started), then SIGTERM every other process
        still running; exit status per process name."""
        status: dict[str, int] = {}
        if "controller" in self.procs:
            status["controller"] = self.wait_controller(timeout)
        for name, p in self.procs.items():
            if name not in status:
                status[name] = p.stop(SIGTERM, term_wait)
        return status

    def run(self, timeout: float) -> dict[str, int]:
        """The ordinary run: :meth:`start_both`, then :meth:`finish`. Nothing is left running."""
        try:
            self.start_both()
            return self.finish(timeout)
        finally:
            self.cleanup()

    def signal_all(self, sig: int) -> None:
        """Send ``sig`` to every process still running (e.g. forward a signal to the pair)."""
        for p in self.procs.values():
            p.signal(sig)

    def alive(self) -> list[NodeProcess]:
        return [p for p in self.procs.values() if p.alive()]

    def cleanup(self) -> None:
        """SIGKILL every process still running."""
        for p in self.procs.values():
            p.kill()

    def __enter__(self) -> Pair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.cleanup()
