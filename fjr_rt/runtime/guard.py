"""The receive guard: what a hostile bus can throw at a process stops here, before the node.

:class:`GuardedBus` wraps the python-can bus the process opened (innermost, below any fault
injection) and gives the node only frames it has a use for:

* **foreign IDs** (not one of the protocol's 11-bit IDs) are filtered as early as the
  interface allows: on SocketCAN by kernel filters (``can_filters``: a flood of foreign IDs
  never wakes the process); on ``udp_multicast`` by reading the ID at its fixed offset in
  python-can's msgpack datagram, before any decode. They are counted in one ``foreign``
  bucket with a bounded sample of IDs (memory is bounded whatever arrives).
* **frames that cannot be decoded at the interface** (a datagram that is not msgpack, or
  that python-can rejects: ID out of range, DLC beyond the data, not a mapping ...) are
  counted as ``rejected`` by reason, reported through ``on_reject``, and skipped; python-can
  raises per bad datagram inside ``recv()`` (``UdpMulticastBus._recv_internal``), which the
  node used to take for a dead bus.
* **echoes** (udp_multicast loops every frame back to its sender): a received frame with
  one of this process's own IDs is an echo only if it matches a frame this process sent
  and has not yet seen come back (a bounded recent-sent multiset of (ID, data)); anything
  else with an own ID is another sender's frame, passed up to the node (foreign sender).

Errors of the socket itself (closed, ENETDOWN, ...) are raised as before; the node decides
when they are persistent ("bus down").
"""

from __future__ import annotations

import struct
from collections import Counter, deque
from typing import Any
from collections.abc import Callable, Iterable

import can

from .busio import BusWrapper, data_frame

#: How many distinct foreign IDs are kept (with their counts) as a sample.
FOREIGN_SAMPLE = 16
#: Frames sent and not yet seen as echoes, remembered for echo matching (udp_multicast).
RECENT_SENT = 4096

REJECT_REASONS = ("not_msgpack", "not_a_frame", "invalid_frame", "fd_frame", "datagram_error")

# python-can's udp_multicast datagram (utils.pack_message): a msgpack map of 11 entries whose
# first entries are "timestamp": float64 and "arbitration_id": int, then "is_extended_id"
_TS_PREFIX = b"\x8b\xa9timestamp\xcb"
_ID_KEY = b"\xaearbitration_id"
_EXT_KEY = b"\xaeis_extended_id"
_ID_AT = len(_TS_PREFIX) + 8 + len(_ID_KEY)  # 35
_U16 = struct.Struct(">H").unpack_from
_U32 = struct.Struct(">I").unpack_from
_F64 = struct.Struct(">d").pack
# a template's placeholders (udp_datagram_template): a timestamp and a data pattern that
# occur nowhere else in a datagram
_TS_MARK = 1234567.890625
_DATA_MARK = bytes(range(0xA1, 0xA1 + 64))


def udp_datagram_template(fid: int, length: int, fd: bool, channel: str) -> tuple[bytes, ...]:
    """(head, mid, tail): python-can's udp_multicast datagram of a standard-ID data frame
    ``fid`` with ``length`` bytes is ``head + float64(timestamp) + mid + data + tail``.

    Cut out of what python-can's own ``pack_message`` (msgpack) makes of a message with
    marked timestamp and data, and checked against it on a second message, so that a changed
    python-can fails here (ValueError; the guard then sends through python-can) instead of
    sending other datagrams than its own."""
    from can.interfaces.udp_multicast.utils import pack_message

    mark = _DATA_MARK[:length]
    blob = pack_message(data_frame(fid, mark, _TS_MARK, fd, channel))
    ts = b"\xcb" + _F64(_TS_MARK)
    if length < 1 or len(mark) != length or blob.count(ts) != 1 or blob.count(mark) != 1:
        raise ValueError(f"no udp_multicast template for frame {fid:#x} ({length} bytes)")
    i, j = blob.index(ts) + 1, blob.index(mark)
    if j < i + 8:
        raise ValueError(f"no udp_multicast template for frame {fid:#x}: data before timestamp")
    head, mid, tail = blob[:i], blob[i + 8:j], blob[j + length:]
    probe_ts, probe = 1797.5, bytes((k * 37 + 11) & 0xFF for k in range(length))
    if head + _F64(probe_ts) + mid + probe + tail != pack_message(data_frame(fid, probe, probe_ts, fd, channel)):
        raise ValueError(f"no udp_multicast template for frame {fid:#x}: python-can's datagram differs")
    return head, mid, tail


def peek_udp_id(data: bytes) -> tuple[int, bool] | None:
    """(arbitration ID, extended) read from a python-can udp_multicast datagram without
    decoding it; None when the datagram does not have python-can's layout."""
    if data[:12] != _TS_PREFIX or data[20:_ID_AT] != _ID_KEY or len(data) < _ID_AT + 17:
        return None
    b = data[_ID_AT]
    if b < 0x80:
        fid, i = b, _ID_AT + 1
    elif b == 0xCC:
        fid, i = data[_ID_AT + 1], _ID_AT + 2
    elif b == 0xCD:
        fid, i = _U16(data, _ID_AT + 1)[0], _ID_AT + 3
    elif b == 0xCE:
        fid, i = _U32(data, _ID_AT + 1)[0], _ID_AT + 5
    else:
        return None
    if data[i:i + 15] != _EXT_KEY:
        return None
    flag = data[i + 15]
    if flag not in (0xC2, 0xC3) or fid > (0x1FFFFFFF if flag == 0xC3 else 0x7FF):
        return None  # not a valid ID: decoded, and rejected by python-can's checks
    return fid, flag == 0xC3


class GuardedBus(BusWrapper):
    """A python-can bus wrapping ``bus``: early ID filtering, interface-level rejects, echoes.

    ``accept_ids``: the protocol's 11-bit IDs (frames the node reads, and its own IDs, so
    that another sender of them is seen). ``own_ids``: the IDs this process sends.
    ``on_reject(reason, detail)`` is called for every frame rejected at the interface.
    """

    def __init__(self, bus: can.BusABC, accept_ids: Iterable[int], own_ids: Iterable[int] = (),
                 on_reject: Callable[[str, str], None] | None = None, **kwargs: Any) -> None:
        self.bus = bus
        self.accept = frozenset(accept_ids)
        self.own = frozenset(own_ids)
        self.on_reject = on_reject
        self.channel_info = getattr(bus, "channel_info", str(bus))
        self._can_protocol = getattr(bus, "_can_protocol", can.CanProtocol.CAN_20)
        self.udp = type(bus).__name__ == "UdpMulticastBus"
        self.echoes_own_frames = bool(getattr(bus, "echoes_own_frames", self.udp))
        self._mc = getattr(bus, "_multicast", None) if self.udp else None
        self._fd = self._can_protocol is can.CanProtocol.CAN_FD
        self.rejected: Counter[str] = Counter()
        self.foreign = 0
        self.foreign_ids: dict[int, int] = {}  # bounded sample: first FOREIGN_SAMPLE IDs seen
        self.own_echoes = 0
        self.reads = 0  # frames or datagrams taken from the interface, whatever became of them
        self._sent: dict[tuple[int, bytes], int] = {}
        self._sent_order: deque[tuple[int, bytes]] = deque()
        self._templates: dict[tuple[int, int, bool, str], tuple[bytes, ...]] = {}  # () = none
        super().__init__(channel=self.channel_info, **kwargs)
        self.kernel_filter = False
        if not self.udp and self.accept:
            filters: list[Any] = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(self.accept)]
            try:
                self.bus.set_filters(filters)
            except Exception:  # noqa: BLE001 - an interface without filters: filtered here
                pass
            self.kernel_filter = bool(getattr(self.bus, "_is_filtered", False))

    @property
    def _is_shutdown(self) -> bool:  # shut down when the wrapped bus is (no warning at exit)
        return self.__dict__.get("_shut", False) or bool(getattr(self.__dict__.get("bus"), "_is_shutdown", False))

    @_is_shutdown.setter
    def _is_shutdown(self, value: bool) -> None:
        self.__dict__["_shut"] = value

    # -- statistics ------------------------------------------------------------------
    def stats(self) -> dict:
        return {"rejected": sum(self.rejected.values()), "rejected_by_reason": dict(self.rejected),
                "foreign": self.foreign,
                "foreign_ids_sample": {f"{k:#x}": v for k, v in self.foreign_ids.items()},
                "own_echoes": self.own_echoes, "kernel_filter": self.kernel_filter,
                "early_filter": "kernel can_filters" if self.kernel_filter else
                ("udp datagram ID before decode" if self._mc is not None else "after decode")}

    def _foreign(self, fid: Any) -> None:
        self.foreign += 1
        if isinstance(fid, int):
            if fid in self.foreign_ids:
                self.foreign_ids[fid] += 1
            elif len(self.foreign_ids) < FOREIGN_SAMPLE:
                self.foreign_ids[fid] = 1

    def _reject(self, reason: str, detail: str) -> None:
        self.rejected[reason] += 1
        if self.on_reject is not None:
            self.on_reject(reason, detail)

    # -- send: remember what went on the wire (echo matching) ---------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)
        if self.echoes_own_frames:
            self._remember_sent((msg.arbitration_id, bytes(msg.data)))

    def _remember_sent(self, key: tuple[int, bytes]) -> None:
        """A frame now on the wire, whose echo is to come (bounded: RECENT_SENT)."""
        self._sent[key] = self._sent.get(key, 0) + 1
        self._sent_order.append(key)
        if len(self._sent_order) > RECENT_SENT:
            self._forget(self._sent_order.popleft())

    def send_data(self, fid: int, data: bytes, timestamp: float, fd: bool, channel: str) -> None:
        """Send one standard-ID data frame as :meth:`send` would send its ``can.Message``
        (bitrate switch with FD), without building the message: on udp_multicast the
        datagram is python-can's, from a template (:func:`udp_datagram_template`), so the
        cycle pays neither the message nor msgpack; without a template, python-can's send."""
        mc = self._mc
        t: tuple[bytes, ...] = ()
        if mc is not None:
            key = (fid, len(data), fd, channel)
            found = self._templates.get(key)
            if found is None:
                try:
                    found = udp_datagram_template(fid, len(data), fd, channel)
                except ValueError:  # a python-can that packs otherwise: its own send, always
                    found = ()
                self._templates[key] = found
            t = found
        if mc is None or not t:
            self.send(data_frame(fid, data, timestamp, fd, channel))
            return
        if fd and not self._fd:  # python-can's own check (UdpMulticastBus.send)
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        mc.send(b"".join((t[0], _F64(timestamp), t[1], data, t[2])))
        if self.echoes_own_frames:
            self._remember_sent((fid, data))

    def _forget(self, key: tuple[int, bytes]) -> None:
        n = self._sent.get(key, 0)
        if n <= 1:
            self._sent.pop(key, None)
        else:
            self._sent[key] = n - 1

    def _is_echo(self, msg: can.Message) -> bool:
        key = (msg.arbitration_id, bytes(msg.data))
        if key not in self._sent:
            return False
        self._forget(key)
        try:  # the oldest outstanding copy is the one that came back
            self._sent_order.remove(key)
        except ValueError:
            pass
        return True

    # -- receive ---------------------------------------------------------------------
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._mc is not None:
            msg = self._recv_udp(timeout)
        else:
            msg = self._recv_generic(timeout)
        if msg is None:
            return None, True
        fid = msg.arbitration_id
        if msg.is_extended_id or fid not in self.accept:
            self._foreign(fid)
            return None, True
        if self.echoes_own_frames and fid in self.own and not msg.is_error_frame and self._is_echo(msg):
            self.own_echoes += 1
            return None, True
        return msg, True

    def _recv_generic(self, timeout: float | None) -> can.Message | None:
        try:
            msg = self.bus.recv(timeout)
        except can.CanOperationError as exc:
            if isinstance(exc.__cause__, OSError) or exc.error_code is not None:
                raise
            if "unpack" not in str(exc) and exc.__cause__ is None:
                raise
            self.reads += 1
            self._reject("not_a_frame", _why(exc))
            return None
        if msg is not None:
            self.reads += 1
        return msg

    def _recv_udp(self, timeout: float | None) -> can.Message | None:
        try:
            res = self._mc.recv(timeout)  # type: ignore[union-attr]  # set whenever this path runs
        except can.CanOperationError as exc:
            if isinstance(exc.__cause__, OSError):
                raise  # the socket itself failed
            self.reads += 1
            self._reject("datagram_error", _why(exc))
            return None
        if not res:
            return None
        self.reads += 1
        data, sender, ts = res
        peek = peek_udp_id(data)
        if peek is not None and (peek[1] or peek[0] not in self.accept):
            self._foreign(peek[0])  # foreign: never decoded
            return None
        import msgpack

        try:
            d = msgpack.unpackb(data, raw=False)
        except Exception as exc:  # noqa: BLE001 - any garbage
            self._reject("not_msgpack", f"{_why(exc)}; {len(data)} B from {sender}: {data[:32].hex()}")
            return None
        if not isinstance(d, dict):
            self._reject("not_a_frame", f"msgpack {type(d).__name__}, {len(data)} B from {sender}")
            return None
        d["timestamp"] = ts
        try:
            msg = can.Message(check=True, **d)
        except Exception as exc:  # noqa: BLE001 - python-can's checks (ID, DLC, types, keys)
            self._reject("invalid_frame", f"{_why(exc)}; from {sender}: "
                         + ", ".join(f"{k}={v!r}"[:40] for k, v in list(d.items())[:11] if k != "timestamp"))
            return None
        if msg.is_fd and not self._fd:
            self._reject("fd_frame", f"CAN FD frame {msg.arbitration_id:#x} on a classic bus, from {sender}")
            return None
        return msg


def _why(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    cause = exc.__cause__
    if cause is not None:
        text += f" ({type(cause).__name__}: {str(cause).splitlines()[0] if str(cause) else ''})"
    return text[:200]


def find_guard(bus: can.BusABC) -> GuardedBus | None:
    """The GuardedBus in a chain of wrapping buses (``.bus`` attributes), if any."""
    seen = 0
    b: Any = bus
    while b is not None and seen < 8:
        if isinstance(b, GuardedBus):
            return b
        b = getattr(b, "bus", None)
        seen += 1
    return None
