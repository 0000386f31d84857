"""Helpers for the HIL tests: the bus fixture, process start-up, run-record readers, a peer.

The tests run fjr-emulator and fjr-controller for real, as subprocesses, on
``udp_multicast`` with a unique group and port per test, or on SocketCAN ``vcan0``
when it is usable (or when ``FJR_TEST_BUS=socketcan``). Every timeout is multiplied by
``FJR_TIMEOUT_SCALE`` (default 1; e.g. 12 inside a slow emulated guest).
Nothing here asserts on timing figures.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable

import can
import numpy as np
import pytest

from fjr_rt.pair import NodeProcess, Pair, PairBus, private_bus, socketcan_bus
from fjr_rt.protocol import NO_SEQ  # noqa: F401  (from the DBC definition; NO_SEQ for the tests)
from fjr_rt.runtime.recorder import read_events  # noqa: F401  (re-exported for the tests)

REPO = Path(__file__).resolve().parent.parent
SCALE = float(os.environ.get("FJR_TIMEOUT_SCALE", "1") or 1)
TS = 0.001  # control period of every case (controller.ts)



def scaled(seconds: float) -> float:
    return seconds * SCALE


# -- the bus (fjr_rt.pair's) --------------------------------------------------------------
HilBus = PairBus


def fd_kwargs(bus: HilBus) -> dict[str, Any]:
    """can.Bus kwargs of ``bus`` with CAN FD (a node that hears and sends authenticated frames)."""
    return {**bus.kwargs, "fd": True}


def use_socketcan() -> bool:
    want = os.environ.get("FJR_TEST_BUS", "").lower()
    if want in ("socketcan", "vcan", "vcan0"):
        return True
    if want in ("udp", "udp_multicast"):
        return False
    from fjr_rt.runtime.busio import vcan_available

    return vcan_available("vcan0")


def new_bus() -> PairBus:
    """SocketCAN vcan0, or udp_multicast on a group and port no other test uses."""
    if use_socketcan():
        return socketcan_bus(os.environ.get("FJR_TEST_CHANNEL", "vcan0"))
    return private_bus()


@pytest.fixture()
def hil_bus() -> HilBus:
    return new_bus()


# -- configuration overlays ---------------------------------------------------------------
def bus_overlay(path: Path, **bus: Any) -> Path:
    """A YAML overlay with a ``bus:`` section (RuntimeOptions)."""
    path.write_text("bus: " + json.dumps(bus) + "\n")  # JSON is YAML
    return path


def auth_overlay(path: Path) -> tuple[Path, bytes]:
    """A 0600 key file beside ``path`` and an overlay naming it (bus.auth_key_file)."""
    from fjr_rt.protocol.secoc import load_key, write_key

    key = write_key(path.with_suffix(".key"))
    return bus_overlay(path, auth_key_file=str(key)), load_key(key)


# -- processes (started by fjr_rt.pair's harness) -----------------------------------------
@dataclass
class Proc:
    """A process started by the harness, with the tests' waits: a timeout is an AssertionError
    carrying the process's output (and kills it)."""

    node: NodeProcess

    def __getattr__(self, name: str) -> Any:  # role, out, popen, cmd, log, alive, signal, ...
        return getattr(self.node, name)

    def wait(self, timeout: float = 60.0) -> int:
        try:
            return self.node.wait(scaled(timeout))
        except subprocess.TimeoutExpired:
            self.node.kill()
            raise AssertionError(f"{self.role} did not exit within {scaled(timeout):.0f} s\n"
                                 + self.stderr()) from None

    def stderr(self) -> str:
        return self.node.stderr(tail=4000)

    def wait_event(self, kind: str, timeout: float = 60.0, **match: Any) -> dict:
        e = self.node.wait_event(kind, scaled(timeout), **match)
        if e is not None:
            return e
        if not self.alive():
            raise AssertionError(f"{self.role} exited ({self.popen.returncode}) before event "
                                 f"{kind} {match}\n{self.stderr()}")
        raise AssertionError(f"{self.role}: no event {kind} {match} within {scaled(timeout):.0f} s\n"
                             + self.stderr())

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())

    def frames(self) -> list[can.Message]:
        return read_frames(self.out / "frames.log")

    def cleanup(self) -> None:
        self.node.kill()


def start(role: str, bus: PairBus, out: Path, mode: str = "lockstep", case: int = 1,
          configs: list[Path] | tuple = (), duration: float | None = None,
          extra: list[str] | tuple = ()) -> Proc:
    """One process on ``bus`` with its record in ``out`` and its output in ``out``.stderr."""
    args = [a for c in configs for a in ("--config", str(c))]
    if duration is not None:
        args += ["--duration", str(duration)]
    pair = Pair(out.parent, bus, mode=mode, case=case, args=[*args, "--no-rt"],
                env={"PYTHONWARNINGS": None})
    return Proc(pair.start(role, out.name, extra, out=out))


class Procs:
    """Processes started by one test; all killed at the end whatever happens."""

    def __init__(self) -> None:
        self.items: list[Proc] = []

    def start(self, *a: Any, **kw: Any) -> Proc:
        p = start(*a, **kw)
        self.items.append(p)
        return p

    def cleanup(self) -> None:
        for p in self.items:
            p.cleanup()


@pytest.fixture()
def procs():
    ps = Procs()
    yield ps
    ps.cleanup()


# -- records ------------------------------------------------------------------------------
def read_frames(path: Path) -> list[can.Message]:
    """Complete lines of a candump -L log through python-can's CanutilsLogReader."""
    text = path.read_text()
    complete = text[: text.rfind("\n") + 1]
    tmp = path.with_name(path.name + ".complete")
    tmp.write_text(complete)
    try:
        return list(can.CanutilsLogReader(str(tmp)))
    finally:
        tmp.unlink()


_PROTO = None


def protocol():
    global _PROTO
    if _PROTO is None:
        from fjr_rt.protocol import Protocol

        _PROTO = Protocol()
    return _PROTO


def decode(msgs: list[can.Message], name: str) -> list[tuple[float, dict]]:
    """(timestamp, signals) of every frame of message ``name`` (cantools decode)."""
    proto = protocol()
    fid = proto.frame_id(name)
    msg_db = proto.db.get_message_by_frame_id(fid)
    return [(m.timestamp, msg_db.decode(bytes(m.data), decode_choices=False))
            for m in msgs if m.arbitration_id == fid]


def wait_for(pred: Callable[[], Any], timeout: float, what: str, poll: float = 0.02) -> Any:
    end = time.monotonic() + scaled(timeout)
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(poll)
    raise AssertionError(f"timed out after {scaled(timeout):.0f} s waiting for {what}")


# -- a peer played by the test -------------------------------------------------------------
class Peer:
    """The test as one node on the bus: encodes with fjr_rt.protocol, receives checked frames."""

    def __init__(self, bus: HilBus, rx_names: list[str], nonce: int = 0x1234ABCD) -> None:
        from fjr_rt.protocol import SESSION_SET, Protocol, Receiver

        self.hil_bus = bus
        self.bus = bus.open()
        self.proto = Protocol()
        self.rx = Receiver(self.proto, names=rx_names, max_delta_counter=14, session_names=SESSION_SET)
        self.nonce = nonce
        self.peer_nonce: int | None = None  # the session peer named in our heartbeats
        self.seen: list[tuple[str, dict]] = []
        self._rx_ids = {self.proto.frame_id(n) for n in rx_names}

    def restart(self, nonce: int) -> None:
        """As a restarted process: new nonce, counters from 0."""
        from fjr_rt.protocol import Protocol

        self.proto = Protocol(self.proto.db)
        self.rx.unbind()
        self.nonce = nonce
        self.peer_nonce = None

    def send(self, name: str, **values: Any) -> None:
        codec = self.proto.codecs[name]
        full = {s: values.get(s, 0) for s in codec.signal_names}
        self.bus.send(self.proto.make_message(name, full))

    def heartbeat(self, name: str, state: int, mode: int) -> None:
        p = self.peer_nonce
        self.send(name, state=state, mode=mode, session_nonce=self.nonce,
                  peer_valid=int(p is not None), peer_nonce_lo=(p or 0) & 0xFFF)

    def bind(self, nonce_controller: int, nonce_emulator: int) -> None:
        """Protect and accept the session frames of (controller nonce, emulator nonce)."""
        self.proto.bind(nonce_controller, nonce_emulator)
        self.rx.bind(nonce_controller, nonce_emulator)

    def bind_as_controller(self, mode: int, timeout: float = 30.0) -> int:
        """Play the controller's side of the binding with a real emulator; its nonce."""
        from fjr_rt.protocol import HEARTBEAT_CONTROLLER, HEARTBEAT_EMULATOR

        hb = self.wait_for(HEARTBEAT_EMULATOR, timeout)
        self.peer_nonce = hb["session_nonce"]
        end = time.monotonic() + scaled(timeout)
        while time.monotonic() < end:
            self.heartbeat(HEARTBEAT_CONTROLLER, 1, mode)
            n, v = self.recv(0.05)
            if (n == HEARTBEAT_EMULATOR and v["peer_valid"] and v["session_nonce"] == self.peer_nonce
                    and v["peer_nonce_lo"] == self.nonce & 0xFFF):
                self.bind(self.nonce, self.peer_nonce)
                return self.peer_nonce
        raise AssertionError("the emulator did not bind to the test's controller")

    def bind_as_emulator(self, state: int, mode: int, timeout: float = 30.0) -> int:
        """Play the emulator's side of the binding with a real controller; its nonce."""
        from fjr_rt.protocol import HEARTBEAT_CONTROLLER, HEARTBEAT_EMULATOR

        end = time.monotonic() + scaled(timeout)
        nxt = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= nxt:
                self.heartbeat(HEARTBEAT_EMULATOR, state, mode)
                nxt = time.monotonic() + 0.05
            n, v = self.recv(0.01)
            if (n == HEARTBEAT_CONTROLLER and v["peer_valid"]
                    and v["peer_nonce_lo"] == self.nonce & 0xFFF):
                self.peer_nonce = v["session_nonce"]
                self.bind(self.peer_nonce, self.nonce)
                self.heartbeat(HEARTBEAT_EMULATOR, state, mode)
                return self.peer_nonce
        raise AssertionError("no controller claimed the test's emulator")

    def recv(self, timeout: float) -> tuple[str | None, dict | None]:
        msg = self.bus.recv(timeout)
        if msg is None or msg.arbitration_id not in self._rx_ids:
            return None, None
        name, values, _ = self.rx.receive(msg)
        if name is not None:
            self.seen.append((name, values))
        return name, values

    def received(self, name: str) -> list[dict]:
        """Every valid frame of ``name`` received so far."""
        return [v for n, v in self.seen if n == name]

    def drain(self, duration: float = 0.0) -> list[tuple[str, dict]]:
        got = []
        end = time.monotonic() + duration
        while True:
            name, values = self.recv(max(0.0, end - time.monotonic()) if duration else 0.0)
            if name is not None:
                got.append((name, values))
            elif time.monotonic() >= end:
                return got

    def wait_for(self, name: str, timeout: float, pred: Callable[[dict], bool] = lambda v: True) -> dict:
        end = time.monotonic() + scaled(timeout)
        while time.monotonic() < end:
            n, v = self.recv(0.05)
            if n == name and pred(v):
                return v
        raise AssertionError(f"no {name} frame matching within {scaled(timeout):.0f} s")

    def close(self) -> None:
        self.bus.shutdown()


def offline(case: int, duration: float):
    """fjr-sim's trace for ``case`` with simulation.duration overridden."""
    import dataclasses

    from fjr_rt.config import load_config
    from fjr_rt.sim import simulate

    cfg = load_config(case=case)
    cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, duration=duration))
    return simulate(cfg)


FLUSH = 0.1  # s, the recorders' flush interval (fjr_rt.runtime.recorder.FLUSH_INTERVAL)
SLACK = 0.5  # s, scheduling slack on a loaded machine (times FJR_TIMEOUT_SCALE)


def check_record_after_kill(proc: Proc, t_kill: float) -> dict:
    """After SIGKILL: every file parses up to its last complete line, and the trace and the
    frame log reach to within the flush interval (+ slack) of the kill. Returns the gaps."""
    assert not (proc.out / "summary.json").exists(), "a killed process writes no summary"
    events = proc.events()
    assert events and events[0]["event"] == "config"
    frames = proc.frames()  # python-can CanutilsLogReader, complete lines
    assert frames
    cols, tr = proc.trace()
    assert len(tr) > 0
    wall = tr[:, cols.index("wall")]
    assert (np.diff(wall) >= 0).all()
    gaps = {"trace": t_kill - float(wall[-1]), "frames": t_kill - frames[-1].timestamp}
    print(f"\n{proc.role} killed: last trace row {gaps['trace'] * 1e3:.0f} ms and last logged frame "
          f"{gaps['frames'] * 1e3:.0f} ms before the kill (flush every {FLUSH * 1e3:.0f} ms)")
    for what, gap in gaps.items():
        assert gap < FLUSH + scaled(SLACK), f"{what}: {gap:.3f} s of record lost before the kill"
    return gaps
