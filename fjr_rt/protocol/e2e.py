"""End-to-end protection: CRC-8 (AUTOSAR E2E profile 11 style) and counter checking.

CRC
    CRC-8, SAE J1850 polynomial 0x1D, start value 0x00, no input/output
    reflection, no final XOR, as in AUTOSAR E2E profiles 1 and 11. In "both bytes" data-ID
    mode it runs over: data-ID low byte, data-ID high byte, then data bytes
    1..7 of the frame; byte 0 carries the CRC. The rolling counter (low nibble
    of byte 1) is therefore covered by the CRC. Published vectors: data ID
    0x123, eight zero bytes, counter 0 -> 0xCC, counter 1 -> 0x91.

Counter
    4-bit rolling counter 0..14; 15 is reserved and never valid. The sender
    increments it by one per frame of a message (mod 15). The receiver keeps,
    per message, the counter of the last *accepted* frame and classifies a new
    frame by ``delta = (counter - last) mod 15``:

    ============  ===============================  =====================
    delta         status                           data applied
    ============  ===============================  =====================
    (first)       OK (no history after reset)      yes
    0             REPEATED                         no
    1             OK                               yes
    2..max_delta  OK_SOME_LOST (delta-1 lost)      yes
    > max_delta   WRONG_SEQUENCE                   no
    ============  ===============================  =====================

    ``max_delta`` (``max_delta_counter``) defaults to 2, i.e. one lost frame in
    a row is tolerated silently (counted), more is a sequence error.

    Resynchronisation after WRONG_SEQUENCE (like AUTOSAR's re-sync on a
    consistent sequence): the rejected frame's counter is remembered as a
    *candidate*. The next frame is accepted if it continues, with
    1 <= delta <= max_delta, either from the last accepted frame (the
    rejected one was a stray, e.g. a late duplicate) or from the candidate
    (the sender really jumped, e.g. after a burst loss). So after a genuine
    jump exactly one frame is dropped; a single stray frame costs nothing.
    A restarted sender (counter back to 0) resyncs the same way; detecting
    the restart itself is the heartbeat session nonce's job.

Frames failing any integrity check (length, ID, CRC, counter 15, decoded
range, reserved bits) are ERROR and leave the counter state untouched, so the
next good frame reports the gap as OK_SOME_LOST.
"""

from __future__ import annotations

import enum

CRC8_POLY = 0x1D
CRC8_INIT = 0x00
COUNTER_MODULO = 15  # counter values 0..14
COUNTER_INVALID = 15
DEFAULT_MAX_DELTA_COUNTER = 2


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


#: 256-entry lookup table of the MSB-first CRC-8 with polynomial 0x1D.
CRC8_TABLE: tuple[int, ...] = _make_table(CRC8_POLY)


def crc8(data: bytes | bytearray | memoryview, crc: int = CRC8_INIT) -> int:
    """Table-driven CRC-8/0x1D over ``data`` continuing from ``crc`` (no final XOR)."""
    t = CRC8_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc


def crc8_bitwise(data: bytes | bytearray, crc: int = CRC8_INIT) -> int:
    """Reference bit-by-bit implementation (used by the tests to check the table)."""
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def data_id_crc_seed(data_id: int) -> int:
    """CRC state after the two data-ID bytes (low byte first): a per-message constant."""
    return crc8(bytes((data_id & 0xFF, (data_id >> 8) & 0xFF)))


def session_crc_seed(data_id: int, nonce_controller: int, nonce_emulator: int) -> int:
    """CRC seed of a message bound to one session: the CRC state after the data-ID bytes
    and both 32-bit session nonces (little-endian, controller's first).

    Never equal to the unbound seed :func:`data_id_crc_seed`: CRC-8/0x1D continued over the
    same 7 data bytes from two different states always differs (the polynomial is
    primitive, so the state map is a bijection), hence a frame protected for no session
    (or, with probability 255/256 per message, for another one) never passes."""
    base = data_id_crc_seed(data_id)
    seed = crc8(nonce_controller.to_bytes(4, "little") + nonce_emulator.to_bytes(4, "little"), base)
    if seed == base:  # 1 in 256: move off it deterministically (both ends do the same)
        seed = (base + 1) & 0xFF
    return seed


def crc8_e2e(data_id: int, payload7: bytes | bytearray | memoryview, seed: int | None = None) -> int:
    """E2E CRC of a frame: data-ID low, data-ID high, then ``payload7`` (= bytes 1..7);
    ``seed`` replaces the data-ID state (a session seed, :func:`session_crc_seed`)."""
    return crc8(payload7, data_id_crc_seed(data_id) if seed is None else seed)


class FrameStatus(enum.IntEnum):
    """Receiver classification of one frame (E2E profile 1/11 check status)."""

    OK = 0
    REPEATED = 1
    OK_SOME_LOST = 2
    WRONG_SEQUENCE = 3
    ERROR = 4
    #: A valid-looking frame of a known message this receiver does not subscribe
    #: to (e.g. its own transmissions echoed back). Not checked, not applied.
    IGNORED = 5

    @property
    def fresh(self) -> bool:
        """True for statuses whose data is applied (OK, OK_SOME_LOST)."""
        return self is FrameStatus.OK or self is FrameStatus.OK_SOME_LOST


class CounterChecker:
    """Rolling-counter state machine of one message (see module docstring)."""

    __slots__ = ("max_delta", "last", "candidate", "lost")

    def __init__(self, max_delta: int = DEFAULT_MAX_DELTA_COUNTER) -> None:
        if not 1 <= max_delta <= COUNTER_MODULO - 1:
            raise ValueError(f"max_delta must be in 1..{COUNTER_MODULO - 1}")
        self.max_delta = max_delta
        self.last: int | None = None
        self.candidate: int | None = None
        self.lost = 0  # frames known lost (sum of delta-1 over OK_SOME_LOST)

    def reset(self) -> None:
        self.last = None
        self.candidate = None

    def check(self, counter: int) -> FrameStatus:
        """Classify a frame with a valid CRC and ``counter`` in 0..14; update state."""
        last = self.last
        if last is None:
            self.last = counter
            self.candidate = None
            return FrameStatus.OK
        delta = (counter - last) % COUNTER_MODULO
        if delta == 1:
            self.last = counter
            self.candidate = None
            return FrameStatus.OK
        if delta == 0:
            return FrameStatus.REPEATED
        if delta <= self.max_delta:
            self.last = counter
            self.candidate = None
            self.lost += delta - 1
            return FrameStatus.OK_SOME_LOST
        cand = self.candidate
        if cand is not None:
            d = (counter - cand) % COUNTER_MODULO
            if 1 <= d <= self.max_delta:
                self.last = counter
                self.candidate = None
                if d == 1:
                    return FrameStatus.OK
                self.lost += d - 1
                return FrameStatus.OK_SOME_LOST
        self.candidate = counter
        return FrameStatus.WRONG_SEQUENCE
