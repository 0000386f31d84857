"""Fast frame packers compiled at start-up from the DBC.

cantools is the reference codec but costs several microseconds per frame (about
6-13 us to encode, 1.5-3 us to decode here, CRC not included). Here
each message of the database is turned, once, into two specialised Python
functions (source generated from the cantools signal definitions -- start bit,
length, signedness, scale, offset, minimum, maximum -- then ``compile``d):

* ``encode(v0, v1, ..., counter) -> bytes``: clamp every value to its
  physical range, scale, round half away from zero (exactly like
  :func:`plant_emulator.sensors.quantize`), mask and shift into one 64-bit
  little-endian word, add the counter, compute the CRC with an unrolled
  table lookup seeded with the message's data-ID bytes, ``struct.pack('<Q')``.
* ``decode(data) -> (error, counter, values)``: length check, one
  ``struct.unpack('<Q')``, unrolled CRC check, counter-15 check, reserved-bit
  check, sign extension by xor/subtract, range check on the raw integers,
  ``raw * scale (+ offset)``.

There is no hand-written per-frame code: every message goes through the same
generator. Only Intel (little-endian) integer signals in frames of at most 8
bytes are supported; the generator refuses anything else.

Value policy (encode): out-of-range values and +-inf are clamped to the
signal's [minimum, maximum] (a commanded 1e9 V goes out as +40 V); NaN is
sent as 0 (clamped into range), as ``sensors.quantize`` does, 0 V being the
safe command. Non-numbers raise TypeError (a programming error on the sender).
Value policy (decode): a raw value whose physical value lies outside
[minimum, maximum] makes the frame invalid (``E_RANGE``). Decoded values are
``int * float`` of integers below 2^53 and are therefore always finite.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any
from collections.abc import Callable

from .dbc_gen import COUNTER_SIGNAL, CRC_SIGNAL
from .e2e import CRC8_TABLE, data_id_crc_seed

# Decode error codes (0 = valid). Also used as keys of Receiver.error_counts.
E_NONE = 0
E_LENGTH = 1
E_CRC = 2
E_COUNTER = 3
E_RESERVED = 4
E_RANGE = 5
ERROR_NAMES = {
    E_NONE: "none",
    E_LENGTH: "length",
    E_CRC: "crc",
    E_COUNTER: "counter_reserved",
    E_RESERVED: "reserved_bits",
    E_RANGE: "range",
}

_PACK = struct.Struct("<Q").pack
_UNPACK = struct.Struct("<Q").unpack


@dataclass(frozen=True)
class SignalLayout:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    raw_min: int  # smallest raw whose physical value is >= minimum
    raw_max: int  # largest raw whose physical value is <= maximum
    unit: str
    choices: dict[int, str] | None

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def is_integer(self) -> bool:
        """Scale 1, offset 0: the physical value is the raw integer."""
        return self.scale == 1 and self.offset == 0

    def to_physical(self, raw: int) -> float | int:
        return raw if self.is_integer else raw * self.scale + self.offset


def _raw_bounds(signed: bool, length: int, scale: float, offset: float,
                minimum: float, maximum: float) -> tuple[int, int]:
    lo_bits = -(1 << (length - 1)) if signed else 0
    hi_bits = (1 << (length - 1)) - 1 if signed else (1 << length) - 1
    lo = math.ceil((minimum - offset) / scale)
    hi = math.floor((maximum - offset) / scale)
    # Correct possible off-by-one of the division against the actual decode formula.
    while lo * scale + offset < minimum:
        lo += 1
    while (lo - 1) * scale + offset >= minimum and lo - 1 >= lo_bits:
        lo -= 1
    while hi * scale + offset > maximum:
        hi -= 1
    while (hi + 1) * scale + offset <= maximum and hi + 1 <= hi_bits:
        hi += 1
    return max(lo, lo_bits), min(hi, hi_bits)


def _layout(sig: Any) -> SignalLayout:
    if sig.byte_order != "little_endian":
        raise ValueError(f"{sig.name}: only little-endian (Intel) signals are supported")
    if sig.is_float:
        raise ValueError(f"{sig.name}: IEEE float signals are not supported")
    scale = sig.scale
    offset = sig.offset
    lo_bits = -(1 << (sig.length - 1)) if sig.is_signed else 0
    hi_bits = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    minimum = lo_bits * scale + offset if sig.minimum is None else sig.minimum
    maximum = hi_bits * scale + offset if sig.maximum is None else sig.maximum
    raw_min, raw_max = _raw_bounds(sig.is_signed, sig.length, scale, offset, minimum, maximum)
    if raw_min > raw_max:
        raise ValueError(f"{sig.name}: empty range")
    return SignalLayout(sig.name, sig.start, sig.length, sig.is_signed, scale, offset,
                        minimum, maximum, raw_min, raw_max, sig.unit or "",
                        dict(sig.choices) if sig.choices else None)


class MessageCodec:
    """Compiled encoder/decoder of one DBC message (E2E framing included)."""

    def __init__(self, message: Any) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        if message.is_extended_frame or self.length > 8:
            raise ValueError(f"{self.name}: only classic 11-bit frames of <= 8 bytes")
        try:
            self.data_id: int = int(message.dbc.attributes["DataID"].value)
        except (AttributeError, KeyError) as exc:
            raise ValueError(f"{self.name}: DBC message attribute DataID missing") from exc
        self.crc_seed = data_id_crc_seed(self.data_id)
        layouts = [_layout(s) for s in message.signals]
        by_name = {s.name: s for s in layouts}
        crc, ctr = by_name.get(CRC_SIGNAL), by_name.get(COUNTER_SIGNAL)
        if not (crc and crc.start == 0 and crc.length == 8 and ctr and ctr.start == 8
                and ctr.length == 4 and self.length == 8):
            raise ValueError(f"{self.name}: E2E layout (crc 0|8, counter 8|4, DLC 8) expected")
        self.all_signals: tuple[SignalLayout, ...] = tuple(layouts)
        self.signals: tuple[SignalLayout, ...] = tuple(
            s for s in layouts if s.name not in (CRC_SIGNAL, COUNTER_SIGNAL))
        self.signal_names: tuple[str, ...] = tuple(s.name for s in self.signals)
        used = 0
        for s in layouts:
            m = s.mask << s.start
            if used & m:
                raise ValueError(f"{self.name}: signal {s.name} overlaps another")
            used |= m
        self.reserved_mask: int = ((1 << 64) - 1) & ~used
        self.encode: Callable[..., bytes]
        self.decode: Callable[[Any], tuple[int, int, tuple | None]]
        self.encode, self.decode, self.source = self._compile(self.crc_seed)

    def with_seed(self, seed: int) -> tuple[Callable[..., bytes], Callable[[Any], tuple]]:
        """(encode, decode) of this message with CRC seed ``seed`` (a session seed, see
        :func:`fjr_rt.protocol.e2e.session_crc_seed`); compiled once per call."""
        enc, dec, _ = self._compile(seed)
        return enc, dec

    # ------------------------------------------------------------------ codegen
    def _compile(self, seed: int) -> tuple[Callable, Callable, str]:
        ns: dict[str, Any] = {"_T": CRC8_TABLE, "_PACK": _PACK, "_UNPACK": _UNPACK,
                              "_floor": math.floor}
        args = [f"v{i}" for i in range(len(self.signals))]
        enc = [f"def encode({', '.join(args + ['counter'])}):"]
        words = []
        for i, s in enumerate(self.signals):
            v, r = f"v{i}", f"r{i}"
            nan_raw = min(max(0, s.raw_min), s.raw_max)
            # Clamp the physical value, then round half away from zero (sensors.quantize).
            enc.append(f"    if {v} != {v}: {r} = {nan_raw}")
            enc.append("    else:")
            enc.append(f"        if {v} > {s.maximum!r}: {v} = {s.maximum!r}")
            enc.append(f"        elif {v} < {s.minimum!r}: {v} = {s.minimum!r}")
            if s.is_integer:
                enc.append(f"        if type({v}) is int: {r} = {v}")
                enc.append(f"        elif {v} >= 0: {r} = _floor({v} + 0.5)")
                enc.append(f"        else: {r} = -_floor(0.5 - {v})")
            else:
                x = f"{v} / {s.scale!r}" if s.offset == 0 else f"({v} - {s.offset!r}) / {s.scale!r}"
                enc.append(f"        x = {x}")
                enc.append(f"        {r} = _floor(x + 0.5) if x >= 0.0 else -_floor(0.5 - x)")
            # Guard against a range whose ends are not multiples of the scale.
            if s.raw_max * s.scale + s.offset != s.maximum:
                enc.append(f"        if {r} > {s.raw_max}: {r} = {s.raw_max}")
            if s.raw_min * s.scale + s.offset != s.minimum:
                enc.append(f"        if {r} < {s.raw_min}: {r} = {s.raw_min}")
            term = f"({r} & {s.mask:#x})" if s.signed else r
            words.append(f"{term} << {s.start}" if s.start else term)
        words.append("(counter & 15) << 8")
        enc.append(f"    w = {' | '.join(words)}")
        enc.append(f"    c = _T[{seed} ^ (w >> 8 & 255)]")
        for k in range(2, 8):
            enc.append(f"    c = _T[c ^ (w >> {8 * k} & 255)]")
        enc.append("    return _PACK(w | c)")

        dec = ["def decode(data):",
               "    if len(data) != 8: return 1, -1, None",
               "    w = _UNPACK(data)[0]",
               f"    c = _T[{seed} ^ (w >> 8 & 255)]"]
        for k in range(2, 8):
            dec.append(f"    c = _T[c ^ (w >> {8 * k} & 255)]")
        dec += ["    if c != w & 255: return 2, -1, None",
                "    n = w >> 8 & 15",
                "    if n == 15: return 3, n, None"]
        if self.reserved_mask:
            dec.append(f"    if w & {self.reserved_mask:#x}: return 4, n, None")
        outs = []
        for i, s in enumerate(self.signals):
            r = f"r{i}"
            field = f"w >> {s.start} & {s.mask:#x}" if s.start else f"w & {s.mask:#x}"
            if s.signed:
                sb = 1 << (s.length - 1)
                dec.append(f"    {r} = (({field}) ^ {sb:#x}) - {sb:#x}")
            else:
                dec.append(f"    {r} = {field}")
            full_lo = -(1 << (s.length - 1)) if s.signed else 0
            full_hi = (1 << (s.length - 1)) - 1 if s.signed else s.mask
            checks = []
            if s.raw_min > full_lo:
                checks.append(f"{r} < {s.raw_min}")
            if s.raw_max < full_hi:
                checks.append(f"{r} > {s.raw_max}")
            if checks:
                dec.append(f"    if {' or '.join(checks)}: return 5, n, None")
            if s.is_integer:
                outs.append(r)
            elif s.offset == 0:
                outs.append(f"{r} * {s.scale!r}")
            else:
                outs.append(f"{r} * {s.scale!r} + {s.offset!r}")
        dec.append(f"    return 0, n, ({', '.join(outs)}{',' if len(outs) == 1 else ''})")

        source = "\n".join(enc) + "\n\n" + "\n".join(dec) + "\n"
        exec(compile(source, f"<fjr codec {self.name}>", "exec"), ns)  # noqa: S102
        return ns["encode"], ns["decode"], source

    # ------------------------------------------------------------ conveniences
    def encode_dict(self, values: dict[str, Any], counter: int) -> bytes:
        """Encode from a {signal: physical value} dict holding every payload signal."""
        extra = set(values) - set(self.signal_names)
        if extra:
            raise KeyError(f"{self.name}: unknown signal(s) {sorted(extra)}")
        try:
            args = [values[n] for n in self.signal_names]
        except KeyError as exc:
            raise KeyError(f"{self.name}: missing signal {exc.args[0]!r}") from None
        return self.encode(*args, counter)

    def to_dict(self, values: tuple) -> dict[str, Any]:
        return dict(zip(self.signal_names, values))

    def __repr__(self) -> str:
        return f"MessageCodec({self.name}, id={self.frame_id:#x}, data_id={self.data_id:#06x})"


def build_codecs(db: Any) -> dict[str, MessageCodec]:
    """One :class:`MessageCodec` per message of a cantools database, by name."""
    return {m.name: MessageCodec(m) for m in db.messages}
