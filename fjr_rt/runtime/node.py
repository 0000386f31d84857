"""What both HIL processes share: encoding and sending with a record, receiving through the
interface guard (:mod:`.guard`) and the E2E receiver, heartbeats with a session nonce,
peer-restart and foreign-sender detection, signals."""

from __future__ import annotations

import errno
import secrets
import select
import signal
import sys
import time
from collections import Counter
from typing import Any
from collections.abc import Callable

import can

from ..protocol import SESSION_SET, FrameStatus, Protocol, Receiver
from ..protocol.dbc_gen import NODE_STATES, RUN_MODES
from .busio import data_frame
from .guard import GuardedBus, find_guard
from .recorder import RunRecorder
from .timing import CycleStats, format_timing

STATE_CODES = {name: code for code, name in NODE_STATES.items()}
MODE_CODES = {name: code for code, name in RUN_MODES.items()}

EXIT_OK = 0
EXIT_FAULT = 3
#: longest single wait for a frame, s: a stop request is acted on within this (whatever the
#: control period), well inside the 100 ms a process has to answer SIGTERM
POLL_MAX = 0.02

#: Signals that stop a process cleanly (zero command, flush, summary, exit 0).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: Rejected-at-interface frames logged in full per reason (then at 10^k counts only).
REJECTS_LOGGED = 20
#: Foreign-sender frames raised as an event each (all are logged in frames.log, counted).
FOREIGN_EVENTS = 20
#: Fault reasons with no EMCY code of their own.
EMCY_ALIASES = {"foreign_sender": "invalid_data"}


#: A frame encoded and sealed ahead of its send (:meth:`BusNode.prepare_values`): message
#: name, frame ID, payload, its E2E counter and SecOC freshness value (-1 without
#: authentication), and the session it was protected for.
PreparedFrame = tuple[str, int, bytes, int, int, tuple[int, int] | None]


class _NoGuard:
    """What poll() reads of the guard before there is one (a node under construction)."""

    reads = 0


class BusNode:
    """A process on the bus: one Protocol (tx counters), one Receiver, one recorder."""

    role = "node"
    # receive-path state that poll() reads (class defaults: a node under construction or a
    # test's bare instance polls safely too)
    _rx_error_since: float | None = None
    rx_errors = 0
    _own_ids: frozenset[int] = frozenset()
    _wait_fd = -1  # the socket pump() waits on, or -1: wait in poll()
    guard: GuardedBus = _NoGuard()  # type: ignore[assignment]  # set in __init__
    send_time = 0.0  # s inside bus.send since cycle_begin() (CycleStats.sending)
    ahead_time = 0.0  # s of this cycle's work done ahead of its deadline (CycleStats.ahead)

    def __init__(self, bus: can.BusABC, recorder: RunRecorder, rx_names: list[str],
                 heartbeat_name: str, emcy_name: str, mode: str, heartbeat_period: float,
                 max_delta_counter: int, bus_down_after: float = 0.003,
                 on_foreign_sender: str = "log", tx_retry: float = 0.0005) -> None:
        self.rec = recorder
        self.proto = Protocol()
        self.rx = Receiver(self.proto, names=rx_names, max_delta_counter=max_delta_counter,
                           session_names=SESSION_SET)
        self.nonce = secrets.randbits(32)
        # session binding: (controller nonce, emulator nonce) once bound; the peer nonce the
        # heartbeat names (claimed by the controller, bound to by the emulator)
        self.session: tuple[int, int] | None = None
        self.hb_peer: int | None = None
        self.foreign: dict[int, int] = {}  # other nodes' nonces seen -> heartbeats (bounded)
        self.mode = mode
        self.state = "boot"
        self.fault_reason: str | None = None
        self.fault_why: str | None = None  # the reason's explanation, for the console
        self.sent: Counter[str] = Counter()
        self.send_errors = 0
        self.stats = CycleStats()
        self._hb_name = heartbeat_name
        self._emcy_name = emcy_name
        self._hb_period = heartbeat_period
        self._hb_next = 0.0
        self._hb_seq = 0
        self.stop_requested: str | None = None
        self._fids = {n: self.proto.frame_id(n) for n in self.proto.codecs}
        self._encoders: dict[str, Callable[..., bytes]] = {n: self.proto.encoder(n) for n in self.proto.codecs}
        self._order = {n: self.proto.signal_names(n) for n in self.proto.codecs}
        self.index = {n: {s: i for i, s in enumerate(self._order[n])} for n in self.proto.codecs}
        own = {n for n in self.proto.codecs if n not in rx_names}
        self._own_ids = frozenset(self._fids[n] for n in own)
        # the interface guard: kernel / pre-decode ID filter, interface rejects, echoes
        guard = find_guard(bus)
        if guard is None:
            guard = bus = GuardedBus(bus, self._fids.values(), self._own_ids)
        else:  # opened by the process (kernel filters on all of the protocol's IDs)
            guard.own = self._own_ids
        guard.on_reject = self._on_reject
        self.bus = bus
        self.guard = guard
        # pump() waits on the interface's socket itself when nothing sits between the node and
        # the guard (a FaultInjectingBus holds frames back, so it is asked through recv())
        self._wait_fd = _fileno(bus) if bus is guard else -1
        # the cycles' frames go to the guard as bytes when nothing sits above it (no message
        # object, on udp_multicast a datagram template), else as a can.Message through the chain
        self._send_data = guard.send_data if bus is guard else self._send_message
        self.bus_down_after = bus_down_after  # s of uninterrupted receive errors = bus down
        self._rx_error_since: float | None = None
        self.rx_errors = 0
        self.on_foreign_sender = on_foreign_sender
        self.foreign_sender_frames = 0
        self.foreign_sender_ids: Counter[int] = Counter()  # own IDs only: bounded
        self.tx_retry = tx_retry  # s a full transmit queue (ENOBUFS) is retried within
        self.tx_retries = 0
        self.tx_queue_full = 0  # frames that still found the queue full (dropped, counted)
        self._drop_own = False  # echoes are matched and dropped by the guard, not here
        self._own_hb_id = self._fids[heartbeat_name]
        self._own_hb_decode = self.proto.codecs[heartbeat_name].decode
        self._own_hb_nonce = self.index[heartbeat_name]["session_nonce"]
        self.auth: Any = None  # a secoc.Authenticator once enable_auth() was called
        self.fd = False  # CAN FD frames (with authentication)
        self.auth_failures_reported = 0
        self.arrival = 0.0  # monotonic arrival time of the last frame poll() returned
        self.rx_empty = True  # the last poll() found no frame at all (queue drained)

    def enable_auth(self, key: bytes) -> None:
        """Authenticate every frame sent and received with ``key`` (CAN FD framing)."""
        from ..protocol.secoc import Authenticator

        hb = {}
        for name in self.proto.codecs:
            if name.startswith("HEARTBEAT_"):
                sig = [s for s in self.proto.codecs[name].signals if s.name == "session_nonce"][0]
                hb[self._fids[name]] = sig.start
        self.auth = Authenticator(key, hb)
        self.rx.auth = self.auth
        self.fd = True

    # -- sending -------------------------------------------------------------------
    def send(self, name: str, **values: Any) -> bool:
        """Encode and send one frame (signals by name, 0 for those not given); a bus error
        is counted and reported, never raised."""
        return self.send_values(name, *(values.get(s, 0) for s in self._order[name]))

    def send_values(self, name: str, *values: Any) -> bool:
        """:meth:`send` with every signal's value in the DBC's order (:meth:`signal_order`):
        the cycles' frames, without building and reading a keyword dictionary."""
        data = self._encoders[name](*values)
        fid = self._fids[name]
        if self.auth is not None:
            data = self.auth.seal(fid, data)
        return self._transmit(name, fid, data)

    def prepare_values(self, name: str, *values: Any) -> PreparedFrame:
        """The frame :meth:`send_values` would send now, encoded and sealed ahead of its
        send: no counter (E2E, SecOC freshness) is advanced until :meth:`send_prepared`."""
        fid = self._fids[name]
        counter = self.proto.counter(name)
        data = self.proto.encode_at(name, counter, *values)
        fv = -1
        if self.auth is not None:
            fv = self.auth.next_fv(fid)
            data = self.auth.seal_at(fid, data, fv)
        return name, fid, data, counter, fv, self.session

    def send_prepared(self, frames: tuple[PreparedFrame, ...]) -> bool | None:
        """Send frames of :meth:`prepare_values`, advancing their counters as
        :meth:`send_values` does; None, and nothing sent, when any of them is stale (a
        counter moved or the session changed since it was prepared: prepare them again).
        Else as :meth:`send_values`: False when a send failed (counted, reported)."""
        proto, auth = self.proto, self.auth
        for name, fid, _data, counter, fv, session in frames:
            if (proto.counter(name) != counter or session != self.session
                    or (auth is not None and auth.next_fv(fid) != fv)):
                return None
        ok = True
        for name, fid, data, _counter, _fv, _session in frames:
            proto.advance(name)
            if auth is not None:
                auth.advance(fid)
            ok = self._transmit(name, fid, data) and ok
        return ok

    def _transmit(self, name: str, fid: int, data: bytes) -> bool:
        """Send one encoded (and sealed) frame, record it; a bus error is counted and
        reported, never raised."""
        ts = time.time()
        t_send = time.perf_counter()
        error: BaseException | None = None
        try:
            self._send_data(fid, data, ts, self.fd, self.rec.channel)
        except (can.CanError, OSError, ValueError) as exc:
            error = exc
        self.send_time += time.perf_counter() - t_send
        if error is not None and not (_queue_full(error)
                                      and self._send_retry(data_frame(fid, data, ts, self.fd, self.rec.channel))):
            self.send_errors += 1
            if _queue_full(error):
                self.tx_queue_full += 1
            if self.send_errors == 1 or (_queue_full(error) and self.tx_queue_full == 1):
                self.rec.event("bus_error", direction="tx", frame=name, error=str(error),
                               queue_full=_queue_full(error))
            return False
        self.sent[name] += 1
        self.rec.frame_data(ts, fid, data, self.fd)
        return True

    def _send_message(self, fid: int, data: bytes, ts: float, fd: bool, channel: str) -> None:
        """:meth:`GuardedBus.send_data` through the bus chain's ``send`` (a fault-injecting bus
        sits above the guard)."""
        self.bus.send(data_frame(fid, data, ts, fd, channel))

    def cycle_begin(self) -> float:
        """Start timing one cycle's work: returns its start (monotonic s)."""
        self.send_time = 0.0
        self.ahead_time = 0.0
        return time.monotonic()

    def cycle_end(self, late: float, t0: float) -> float:
        """Record the cycle begun at ``t0`` (its lateness, compute and, of that, the time
        inside bus.send; the time its work took ahead of the deadline, if any was prepared);
        returns its compute time, s."""
        compute = time.monotonic() - t0
        self.stats.add(late, compute, self.send_time, self.ahead_time)
        return compute

    def signal_order(self, name: str, expected: tuple[str, ...]) -> None:
        """Check that frame ``name``'s signals are ``expected``, in that order, for a caller of
        :meth:`send_values` (the DBC is the source of truth: a changed DBC fails at start-up,
        not silently on the bus)."""
        if tuple(self._order[name]) != expected:
            raise RuntimeError(f"DBC frame {name}: signals {tuple(self._order[name])}, "
                               f"the node sends {expected}")

    def _send_retry(self, msg: can.Message) -> bool:
        """A full transmit queue (SocketCAN ENOBUFS): retry for up to ``tx_retry`` s."""
        end = time.monotonic() + self.tx_retry
        while True:
            self.tx_retries += 1
            time.sleep(0.00005)
            try:
                self.bus.send(msg)
                return True
            except (can.CanError, OSError, ValueError) as exc:
                if not _queue_full(exc) or time.monotonic() >= end:
                    return False

    def heartbeat(self, t: float, force: bool = False) -> None:
        if force or t >= self._hb_next:
            peer = self.hb_peer
            self.send(self._hb_name, state=STATE_CODES[self.state], mode=MODE_CODES[self.mode],
                      session_nonce=self.nonce, peer_valid=int(peer is not None),
                      peer_nonce_lo=(peer or 0) & 0xFFF)
            self._hb_seq += 1
            self._hb_next = t + self._hb_period

    def emergency(self, reason: str, detail: int = 0) -> None:
        from ..protocol import EMCY_REASONS

        codes = {v: k for k, v in EMCY_REASONS.items()}
        reason = EMCY_ALIASES.get(reason, reason)
        self.send(self._emcy_name, reason=codes.get(reason, codes.get("internal_error", 0)),
                  detail=detail & 0xFFFFFFFF, session_nonce_lo=self.nonce & 0xFFF)

    # -- session binding -------------------------------------------------------------
    def bind_session(self, nonce_controller: int, nonce_emulator: int) -> None:
        """From now on only frames protected for this session count (both directions)."""
        self.proto.bind(nonce_controller, nonce_emulator)
        self.rx.bind(nonce_controller, nonce_emulator)
        if self.auth is not None:
            self.auth.bind(nonce_controller, nonce_emulator)
        self.session = (nonce_controller, nonce_emulator)
        self.rec.event("session_bound", controller=f"{nonce_controller:08x}",
                       emulator=f"{nonce_emulator:08x}")

    def release_session(self, why: str) -> None:
        if self.session is not None:
            self.rec.event("session_released", controller=f"{self.session[0]:08x}",
                           emulator=f"{self.session[1]:08x}", why=why)
        self.proto.unbind()
        self.rx.unbind()
        if self.auth is not None:
            self.auth.unbind()
        self.session = None

    def note_foreign(self, kind: str, nonce: int, **info: Any) -> bool:
        """Another node's session nonce (a second instance, a restarted or spoofing peer):
        logged the first time each nonce is seen; at most 64 nonces are remembered."""
        n = self.foreign.get(nonce)
        if n is None:
            if len(self.foreign) >= 64:
                self.foreign.pop(next(iter(self.foreign)))
            self.foreign[nonce] = 1
            self.rec.event(kind, nonce=f"{nonce:08x}", **info)
            return True
        self.foreign[nonce] = n + 1
        return False

    def _check_own_heartbeat_id(self, msg: can.Message) -> None:
        """A heartbeat with this node's own ID and another nonce: a second instance of this
        role (or a spoofer) is on the bus; log it (the frame is not applied either way)."""
        data = msg.data
        if self.auth is not None:  # believed only when authentic
            data = self.auth.verify(msg.arbitration_id, data)
            if data is None:
                self._auth_failed(msg)
                return
        try:
            err, _c, values = self._own_hb_decode(data)
        except Exception:  # noqa: BLE001
            return
        if not err and values is not None and values[self._own_hb_nonce] != self.nonce:
            self.note_foreign("foreign_" + self.role, values[self._own_hb_nonce],
                              why=f"another {self.role} instance on the bus")

    def set_state(self, state: str, **info: Any) -> None:
        if state != self.state:
            self.rec.event("state", old=self.state, new=state, **info)
            self.state = state

    # -- receiving -----------------------------------------------------------------
    def poll(self, timeout: float) -> tuple[str | None, tuple | None, float]:
        """Receive at most one frame within ``timeout`` s; returns (name, values, arrival time).

        Only fresh valid frames give a name; everything else is counted by the receiver.
        The time returned is when the frame was handled; ``self.arrival`` is when it
        arrived (kernel receive timestamp), earlier when the process was not scheduled.
        A dead bus (interface down) is a bus error: recorded, then :class:`BusDown` is raised.
        """
        reads = self.guard.reads
        try:
            msg = self.bus.recv(timeout=timeout)
        except (can.CanError, OSError, ValueError) as exc:
            return self._rx_error(exc, timeout)
        t = time.monotonic()
        if self._rx_error_since is not None:
            self.rec.event("bus_recovered", after_s=round(t - self._rx_error_since, 6), errors=self.rx_errors)
            self._rx_error_since = None
        # empty only when nothing was read: an echo, a foreign or a rejected frame the guard
        # dropped is not the end of the queue (pump drains on at the deadline)
        self.rx_empty = msg is None and self.guard.reads == reads
        if msg is None:
            return None, None, t
        if msg.arbitration_id == self._own_hb_id:
            self._check_own_heartbeat_id(msg)  # a second instance of this role (by its nonce)
        if msg.timestamp is None or msg.timestamp == 0:
            msg.timestamp = time.time()
            self.arrival = t
        else:  # the kernel's receive time (SocketCAN, udp_multicast), on the monotonic clock
            age = time.time() - msg.timestamp
            self.arrival = t - age if 0.0 < age < 1.0 else t
        self.rec.frame(msg)
        if msg.arbitration_id in self._own_ids:
            self.on_foreign_sender_frame(msg)  # echoes never get here (the guard matched them)
            return None, None, t
        name, values, status = self.rx.receive_tuple(msg)
        if status is FrameStatus.ERROR and self.rx.last_error == "auth":
            self._auth_failed(msg)
        if name is None and (status is FrameStatus.WRONG_SEQUENCE or status is FrameStatus.REPEATED):
            self.on_out_of_sequence(msg)
        return name, values, t

    def _rx_error(self, exc: BaseException, timeout: float) -> tuple[None, None, float]:
        """A receive error of the bus itself: bus down only when it persists for
        ``bus_down_after`` s (every receive failing in between)."""
        t = time.monotonic()
        self.rx_errors += 1
        if self._rx_error_since is None:
            self._rx_error_since = t
            self.rec.event("bus_error", direction="rx", error=str(exc))
        elif t - self._rx_error_since >= self.bus_down_after:
            self.rec.event("bus_down", error=str(exc), after_s=round(t - self._rx_error_since, 6),
                           errors=self.rx_errors)
            raise BusDown(str(exc)) from None
        self.rx_empty = True
        time.sleep(min(max(timeout, 0.0), 0.001, self.bus_down_after))
        return None, None, time.monotonic()

    def _on_reject(self, reason: str, detail: str) -> None:
        n = self.guard.rejected[reason]
        if n <= REJECTS_LOGGED or _power_of_ten(n):
            self.rec.event("rx_rejected", reason=reason, count=n, detail=detail)

    def on_foreign_sender_frame(self, msg: can.Message) -> None:
        """A frame with one of this node's own IDs that this node did not send: logged in
        full (frames.log, by poll), counted, an event; a FAULT with ``on_foreign_sender: fault``."""
        self.foreign_sender_frames += 1
        self.foreign_sender_ids[msg.arbitration_id] += 1
        if self.foreign_sender_frames <= FOREIGN_EVENTS or _power_of_ten(self.foreign_sender_frames):
            self.rec.event("foreign_sender", id=f"{msg.arbitration_id:#05x}", data=bytes(msg.data).hex(),
                           count=self.foreign_sender_frames, policy=self.on_foreign_sender)
        if self.on_foreign_sender == "fault":
            self.foreign_sender_fault(msg)

    def foreign_sender_fault(self, msg: can.Message) -> None:
        """Fail safe on a foreign sender (each node: its own safe state)."""
        raise NotImplementedError

    def _auth_failed(self, msg: can.Message) -> None:
        """An unauthentic frame (dropped already): the first one and every burst of
        ``window_failures`` within the window are events (never the key, never a watchdog)."""
        a = self.auth
        if a.failures == 1:
            self.rec.event("auth_failure", frame_id=f"{msg.arbitration_id:#05x}", dlc=len(msg.data))
        n = a.burst()
        if n:
            self.auth_failures_reported += 1
            self.rec.event("auth_failures", count=n, window_s=a.window, total=a.failures,
                           frame_id=f"{msg.arbitration_id:#05x}")

    def on_out_of_sequence(self, msg: can.Message) -> None:
        """A CRC-valid frame the counter check rejected (hook: a restarted peer's first
        heartbeat is out of sequence, yet its new session nonce must not be ignored)."""

    def discard_backlog(self) -> int:
        """Drop what queued on the bus before the node was ready to run (it was opened, then
        the kernels were compiled): logged, not applied. Left in place, the stale backlog
        would be taken as current data, and the frames lost when the receive queue
        overflowed would look like counter errors (REPEATED when a multiple of 15 of a
        message were lost, WRONG_SEQUENCE otherwise) on the first live frames."""
        n = 0
        while n < 1_000_000:
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError):
                break
            if msg is None:
                break
            n += 1
            if not msg.timestamp:
                msg.timestamp = time.time()
            self.rec.frame(msg)
        if n:
            self.rec.event("rx_backlog_discarded", frames=n)
        return n

    def handle(self, name: str | None, values: tuple | None, t: float) -> None:
        """Apply one fresh valid frame (the node's own logic)."""
        raise NotImplementedError

    def pump(self, until: float) -> None:
        """Handle frames until monotonic time ``until``; at the deadline, drain what is queued."""
        while True:
            if self.stop_requested:  # SIGINT/SIGTERM: answered within POLL_MAX, whatever the period
                return
            remaining = until - time.monotonic()
            if remaining > 0 and self._wait_fd >= 0:
                # sleep in the kernel until a datagram or the deadline, without python-can's
                # layers on the wake-up path (they cost the cycle ~7 us of lateness)
                try:
                    ready = select.select((self._wait_fd,), (), (), min(remaining, POLL_MAX))[0]
                except (OSError, ValueError):  # poll() sees the bus error and reports it
                    ready = [self._wait_fd]
                if not ready:
                    if time.monotonic() >= until:
                        return  # the queue was empty at the deadline: drained
                    continue
                name, values, t = self.poll(0.0)
            else:
                name, values, t = self.poll(min(remaining, POLL_MAX) if remaining > 0 else 0.0)
            if name is not None:
                self.handle(name, values, t)
            elif self.rx_empty and (remaining <= 0 or t >= until):
                # drained (not just an echo or a reject): a wait that ran out at the deadline
                # found the queue empty, so no second, zero-timeout poll is needed
                return

    # -- signals -------------------------------------------------------------------
    def install_signal_handlers(self) -> None:
        def request_stop(signum, _frame):
            if self.stop_requested is None:  # the first stop signal is the one reported
                self.stop_requested = signal.Signals(signum).name

        def report(_signum, _frame):
            print(self.timing_report(), file=sys.stderr, flush=True)

        for sig in STOP_SIGNALS:
            signal.signal(sig, request_stop)
        signal.signal(signal.SIGUSR1, report)

    def timing_report(self) -> str:
        s = self.stats.summary()
        rx = self.rx.stats()["counts"]
        frames = f"  {'':<10} frames sent {sum(self.sent.values())}, received {format_counts(rx)}"
        return format_timing(self.role, s) + "\n" + frames

    def base_summary(self) -> dict:
        return {
            "role": self.role,
            "mode": self.mode,
            "state": self.state,
            "fault_reason": self.fault_reason,
            "stop_signal": self.stop_requested,
            "session_nonce": f"{self.nonce:08x}",
            "session": None if self.session is None else [f"{n:08x}" for n in self.session],
            "foreign_nonces": {f"{k:08x}": v for k, v in self.foreign.items()},
            "frames_sent": dict(self.sent),
            "frames_sent_total": sum(self.sent.values()),
            "send_errors": self.send_errors,
            "tx_queue": {"retries": self.tx_retries, "full_dropped": self.tx_queue_full,
                         "retry_budget_s": self.tx_retry},
            "auth": None if self.auth is None else {"failures": self.auth.failures,
                                                    "bursts": self.auth_failures_reported},
            "frames_received": self.rx.stats(),
            # what never reached the receiver: filtered or rejected at the interface
            "interface": {**self.guard.stats(), "rx_errors": self.rx_errors},
            "foreign_sender": {"frames": self.foreign_sender_frames, "policy": self.on_foreign_sender,
                               "by_id": {f"{k:#05x}": v for k, v in self.foreign_sender_ids.items()}},
            "frames_logged": self.rec.frames_written,
            "timing": self.stats.summary(),
            # what a fjr_rt.faults.FaultInjectingBus injected (None without --fault)
            "faults": _fault_stats(self.bus),
        }


def format_counts(counts: dict) -> str:
    """``valid 2000, bad_crc 3`` (non-zero counters only), or ``nothing``."""
    shown = ", ".join(f"{k} {v}" for k, v in counts.items() if v)
    return shown or "nothing"


def _fault_stats(bus: can.BusABC) -> dict | None:
    stats = getattr(bus, "fault_stats", None)
    return stats() if callable(stats) else stats


def _fileno(bus: can.BusABC) -> int:
    """The bus's file descriptor to wait on, or -1 (interfaces without one: virtual)."""
    try:
        fd = bus.fileno()
    except (NotImplementedError, OSError, AttributeError, ValueError):
        return -1
    return fd if isinstance(fd, int) and fd >= 0 else -1


def _queue_full(exc: BaseException) -> bool:
    """A full transmit queue: SocketCAN ENOBUFS (python-can CanOperationError with the errno),
    or python-can's own "Transmit buffer full" (socket not writable)."""
    code = getattr(exc, "error_code", None) or getattr(exc, "errno", None)
    return code == errno.ENOBUFS or "buffer full" in str(exc).lower()


def _power_of_ten(n: int) -> bool:
    while n >= 10 and n % 10 == 0:
        n //= 10
    return n == 1


def echoes_own_frames(bus: can.BusABC) -> bool:
    """True for interfaces that deliver a process's own frames back to it (udp_multicast)."""
    return bool(getattr(bus, "echoes_own_frames", type(bus).__name__ == "UdpMulticastBus"))


class BusDown(Exception):
    """The bus failed on receive (e.g. the interface went down)."""


class PeerTracker:
    """The bound peer: its session nonce, last heartbeat state/mode, and when a frame of its
    session was last seen (monotonic s)."""

    def __init__(self) -> None:
        self.nonce: int | None = None
        self.state: int | None = None
        self.mode: int | None = None
        self.last_seen = 0.0

    def update(self, nonce: int, state: int, mode: int, t: float) -> bool:
        """Record a heartbeat; returns True when the nonce differs from the one recorded."""
        restarted = self.nonce is not None and nonce != self.nonce
        self.nonce, self.state, self.mode, self.last_seen = nonce, state, mode, t
        return restarted
