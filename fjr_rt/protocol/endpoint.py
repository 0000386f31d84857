"""Sender (:class:`Protocol`) and receiver (:class:`Receiver`) ends of the protocol."""

from __future__ import annotations

import importlib.resources
from collections import Counter
from pathlib import Path
from typing import Any
from collections.abc import Callable, Iterable

import can
import cantools

from .codec import ERROR_NAMES, MessageCodec, build_codecs
from .dbc_gen import SESSION_SET
from .e2e import (COUNTER_MODULO, DEFAULT_MAX_DELTA_COUNTER, CounterChecker, FrameStatus,
                  session_crc_seed)

#: Extra error codes of the receive path (beside codec.E_*).
E_UNKNOWN_ID = 10
E_FRAME_TYPE = 11  # remote, error or extended-ID frame
E_MALFORMED = 12  # data or message object of the wrong type (never from a real bus)
#: ``Receiver.counts_by_id`` key of the one bucket for every ID not in the database.
FOREIGN = -1
E_UNBOUND = 13  # a session message while no session is bound (nothing may move the drive)
E_FOREIGN = 14  # valid for no session or another one (a second controller, a DBC-only rogue)
E_AUTH = 15  # authentication failed (SecOC MAC or freshness): dropped before decoding
RX_ERROR_NAMES = {**ERROR_NAMES, E_UNKNOWN_ID: "unknown_id", E_FRAME_TYPE: "frame_type",
                  E_MALFORMED: "malformed", E_UNBOUND: "unbound", E_FOREIGN: "foreign_session",
                  E_AUTH: "auth"}


def _unbound(_data: Any) -> tuple[int, int, None]:
    return E_UNBOUND, -1, None


def default_dbc_path() -> Path:
    """Filesystem path of the packaged DBC (``fjr_rt/data/fjr.dbc``)."""
    return Path(str(importlib.resources.files("fjr_rt") / "data" / "fjr.dbc"))


def load_database(path: str | Path | None = None) -> cantools.database.can.Database:
    """Load the protocol's cantools database; default: the packaged ``fjr.dbc``."""
    if path is None:
        text = (importlib.resources.files("fjr_rt") / "data" / "fjr.dbc").read_text("utf-8")
        db = cantools.database.load_string(text, database_format="dbc")
    else:
        db = cantools.database.load_file(str(path), database_format="dbc")
    assert isinstance(db, cantools.database.can.Database)
    return db


class Protocol:
    """Encoders of every message, built from the database, with per-message tx counters.

    ``encode(name, values)`` is the generic, dict-based path. For the hot loop
    use ``encoder(name)``: a closure ``f(*payload_values) -> bytes`` taking the
    payload signals positionally in DBC order (``signal_names(name)``),
    e.g. ``cmd = proto.encoder(CMD); data = cmd(u1, u2, en1, en2, seq)``.
    """

    def __init__(self, db: cantools.database.can.Database | None = None) -> None:
        self.db = load_database() if db is None else db
        self.codecs: dict[str, MessageCodec] = build_codecs(self.db)
        self.by_id: dict[int, MessageCodec] = {c.frame_id: c for c in self.codecs.values()}
        self._tx_counter: dict[str, int] = dict.fromkeys(self.codecs, 0)
        # current encoder of each message (session-seeded ones swapped in by bind())
        self._enc: dict[str, Callable[..., bytes]] = {n: c.encode for n, c in self.codecs.items()}
        self.session: tuple[int, int] | None = None

    def bind(self, nonce_controller: int, nonce_emulator: int,
             names: Iterable[str] = SESSION_SET) -> None:
        """Protect ``names`` for the session (controller nonce, emulator nonce) from now on."""
        for n in names:
            c = self.codecs[n]
            self._enc[n] = c.with_seed(session_crc_seed(c.data_id, nonce_controller, nonce_emulator))[0]
        self.session = (nonce_controller, nonce_emulator)

    def unbind(self) -> None:
        """Back to the unbound (data-ID seeded) encoders."""
        self._enc.update({n: c.encode for n, c in self.codecs.items()})
        self.session = None

    def signal_names(self, name: str) -> tuple[str, ...]:
        return self.codecs[name].signal_names

    def frame_id(self, name: str) -> int:
        return self.codecs[name].frame_id

    def next_counter(self, name: str) -> int:
        """Return the counter for the next frame of ``name`` and advance it (0..14)."""
        c = self._tx_counter[name]
        self.advance(name)
        return c

    def counter(self, name: str) -> int:
        """The counter the next frame of ``name`` will carry (not advanced)."""
        return self._tx_counter[name]

    def advance(self, name: str) -> None:
        """Advance ``name``'s counter past a frame encoded with :meth:`encode_at`."""
        c = self._tx_counter[name]
        self._tx_counter[name] = c + 1 if c < COUNTER_MODULO - 1 else 0

    def encode_at(self, name: str, counter: int, *values: Any) -> bytes:
        """:meth:`encoder`'s frame with the given ``counter``, no counter advanced (a frame
        prepared ahead of its send: :meth:`advance` when it is sent)."""
        return self._enc[name](*values, counter)

    def encode(self, name: str, values: dict[str, Any]) -> bytes:
        """Encode one frame of ``name``; CRC and rolling counter are filled in."""
        codec = self.codecs[name]
        codec.encode_dict(values, 0)  # checks the signal names
        return self.encode_at(name, self.next_counter(name), *(values[n] for n in codec.signal_names))

    def encoder(self, name: str) -> Callable[..., bytes]:
        """Fast positional encoder of ``name`` sharing this Protocol's tx counter."""
        encs = self._enc
        counters = self._tx_counter

        def encode(*values: Any) -> bytes:
            c = counters[name]
            counters[name] = c + 1 if c < COUNTER_MODULO - 1 else 0
            return encs[name](*values, c)

        encode.__name__ = f"encode_{name}"
        encode.__doc__ = f"{name}({', '.join(self.codecs[name].signal_names)}) -> bytes"
        return encode

    def make_message(self, name: str, values: dict[str, Any], **kwargs: Any) -> can.Message:
        """A ``can.Message`` of ``name`` (classic, 11-bit ID, DLC 8)."""
        codec = self.codecs[name]
        return can.Message(arbitration_id=codec.frame_id, data=self.encode(name, values),
                           is_extended_id=False, dlc=codec.length, **kwargs)

    def message_factory(self, name: str) -> Callable[..., can.Message]:
        """Fast positional ``f(*payload_values) -> can.Message``."""
        enc = self.encoder(name)
        fid = self.codecs[name].frame_id

        def make(*values: Any) -> can.Message:
            return can.Message(arbitration_id=fid, data=enc(*values), is_extended_id=False)

        return make


class Receiver:
    """E2E check, classification and decoding of received frames.

    ``receive(msg)`` returns ``(name, values, status)``; ``name`` and
    ``values`` (a {signal: physical value} dict of the payload signals) are
    not None only for fresh valid data (OK, OK_SOME_LOST). ``receive_raw``
    is the same with a tuple of values in DBC order (faster). No exception
    escapes either method: anything malformed is classified ERROR and counted.

    ``names`` restricts the messages this receiver applies (e.g. the
    controller subscribes to the emulator's frames); frames of other known
    messages are IGNORED (counted, not checked). Default: all messages.

    ``session_names`` are the messages protected for a bound session: until
    :meth:`bind` they are rejected (ERROR, reason ``unbound``); once bound, only frames
    protected for that session pass, and one valid for no session (unbound CRC) is
    reason ``foreign_session``. Default: none (every message checked unbound).

    Counters: ``counts`` (FrameStatus -> n), ``counts_by_id`` (frame ID ->
    Counter of FrameStatus, for the database's IDs; every other ID, and garbage, in one
    bucket under :data:`FOREIGN` so that memory is bounded whatever arrives), ``error_counts``
    (error reason name -> n), ``lost`` (frame ID -> frames known lost from
    counter gaps), ``total_lost``.
    """

    def __init__(self, db: cantools.database.can.Database | Protocol | None = None,
                 names: Iterable[str] | None = None,
                 max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER,
                 session_names: Iterable[str] | None = None, auth: Any = None) -> None:
        if isinstance(db, Protocol):
            codecs = db.codecs
        else:
            codecs = build_codecs(load_database() if db is None else db)
        self.codecs = codecs
        wanted = set(codecs) if names is None else set(names)
        unknown = wanted - set(codecs)
        if unknown:
            raise KeyError(f"unknown message(s) {sorted(unknown)}")
        self.max_delta_counter = max_delta_counter
        # frame_id -> (name, decode, checker, signal_names) for subscribed messages
        self._sub: dict[int, tuple[str, Callable, CounterChecker, tuple[str, ...]]] = {
            c.frame_id: (n, c.decode, CounterChecker(max_delta_counter), c.signal_names)
            for n, c in codecs.items() if n in wanted}
        self._ignored: frozenset[int] = frozenset(
            c.frame_id for n, c in codecs.items() if n not in wanted)
        # session-protected subscribed messages: frame_id -> unbound decode (for E_FOREIGN)
        self._session: dict[int, Callable] = {
            codecs[n].frame_id: codecs[n].decode for n in (session_names or ()) if n in wanted}
        self.session: tuple[int, int] | None = None
        #: a fjr_rt.protocol.secoc.Authenticator: every subscribed frame is verified first
        self.auth = auth
        for fid in self._session:
            self._swap(fid, _unbound)
        self.counts: Counter[FrameStatus] = Counter({s: 0 for s in FrameStatus})
        self.counts_by_id: dict[int, Counter[FrameStatus]] = {}
        self._known: frozenset[int] = frozenset(c.frame_id for c in codecs.values())
        self.error_counts: Counter[str] = Counter()
        self.last_error: str | None = None

    # ------------------------------------------------------------------ state
    def reset(self, name: str | None = None) -> None:
        """Forget the counter history of ``name`` (or of every message), e.g. after
        the peer restarted; the next valid frame is then accepted as OK."""
        for n, _dec, checker, _names in self._sub.values():
            if name is None or n == name:
                checker.reset()

    def _swap(self, fid: int, decode: Callable) -> None:
        name, _dec, checker, names = self._sub[fid]
        self._sub[fid] = (name, decode, checker, names)

    def bind(self, nonce_controller: int, nonce_emulator: int) -> None:
        """Accept the session messages protected for this session only (counters reset)."""
        for fid in self._session:
            c = self.codecs[self._sub[fid][0]]
            self._swap(fid, c.with_seed(session_crc_seed(c.data_id, nonce_controller, nonce_emulator))[1])
            self._sub[fid][2].reset()
        self.session = (nonce_controller, nonce_emulator)

    def unbind(self) -> None:
        """Reject the session messages again (no session bound)."""
        for fid in self._session:
            self._swap(fid, _unbound)
            self._sub[fid][2].reset()
        self.session = None

    @property
    def lost(self) -> dict[int, int]:
        return {fid: e[2].lost for fid, e in self._sub.items()}

    @property
    def total_lost(self) -> int:
        return sum(e[2].lost for e in self._sub.values())

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def rejected(self) -> int:
        """Frames not applied (everything but OK, OK_SOME_LOST and IGNORED)."""
        c = self.counts
        return (c[FrameStatus.REPEATED] + c[FrameStatus.WRONG_SEQUENCE]
                + c[FrameStatus.ERROR])

    def stats(self) -> dict[str, Any]:
        """Plain-dict snapshot of all counters (for logs and reports)."""
        return {
            "counts": {s.name: n for s, n in self.counts.items()},
            "errors": dict(self.error_counts),
            "lost": self.total_lost,
            "by_id": {("foreign" if fid == FOREIGN else f"{fid:#05x}"): {s.name: n for s, n in c.items()}
                      for fid, c in sorted(self.counts_by_id.items())},
        }

    # ---------------------------------------------------------------- receive
    def _count(self, fid: Any, status: FrameStatus) -> None:
        self.counts[status] += 1
        try:
            key = fid if fid in self._known else FOREIGN
        except TypeError:  # unhashable garbage ID
            key = FOREIGN
        per = self.counts_by_id.get(key)
        if per is None:
            per = self.counts_by_id[key] = Counter()
        per[status] += 1

    def _error(self, fid: Any, code: int) -> tuple[None, None, FrameStatus]:
        reason = RX_ERROR_NAMES.get(code, str(code))
        self.error_counts[reason] += 1
        self.last_error = reason
        self._count(fid, FrameStatus.ERROR)
        return None, None, FrameStatus.ERROR

    def receive_raw(self, arbitration_id: int, data: Any
                    ) -> tuple[str | None, tuple | None, FrameStatus]:
        """Classify and decode one classic 11-bit data frame given by ID and data."""
        try:
            entry = self._sub.get(arbitration_id)
            if entry is None:
                if arbitration_id in self._ignored:
                    self._count(arbitration_id, FrameStatus.IGNORED)
                    return None, None, FrameStatus.IGNORED
                return self._error(arbitration_id, E_UNKNOWN_ID)
            name, decode, checker, _ = entry
            if self.auth is not None:
                data = self.auth.verify(arbitration_id, data)
                if data is None:
                    return self._error(arbitration_id, E_AUTH)
            err, counter, values = decode(data)
            if err:
                if err == 2 and arbitration_id in self._session and self.session is not None \
                        and not self._session[arbitration_id](data)[0]:
                    err = E_FOREIGN  # CRC valid unbound: a frame of no session / a stranger
                return self._error(arbitration_id, err)
            status = checker.check(counter)
            self._count(arbitration_id, status)
            if status is FrameStatus.OK or status is FrameStatus.OK_SOME_LOST:
                return name, values, status
            return None, None, status
        except Exception:  # noqa: BLE001 - garbage in must never raise
            return self._error(arbitration_id, E_MALFORMED)

    def receive_tuple(self, msg: can.Message) -> tuple[str | None, tuple | None, FrameStatus]:
        """:meth:`receive` returning the payload values as a tuple in DBC order."""
        try:
            if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame \
                    or (msg.is_fd and self.auth is None):
                return self._error(msg.arbitration_id, E_FRAME_TYPE)
            fid = msg.arbitration_id
            data = msg.data
        except Exception:  # noqa: BLE001
            return self._error(None, E_MALFORMED)
        return self.receive_raw(fid, data)

    def receive(self, msg: can.Message) -> tuple[str | None, dict | None, FrameStatus]:
        """Classify one received ``can.Message``; decoded dict only if fresh and valid."""
        name, values, status = self.receive_tuple(msg)
        if values is None:
            return None, None, status
        return name, dict(zip(self._sub[msg.arbitration_id][3], values)), status
