"""Frame authentication in the manner of AUTOSAR SecOC (used with ``bus.auth_key_file``).

Framing (CAN FD, 16 data bytes): bytes 0..7 are the classic E2E-protected PDU of the DBC,
unchanged; bytes 8..10 carry the low 24 bits of the freshness value (little-endian) and
bytes 11..15 the authenticator, the first 40 bits of

    BLAKE2s-40(key, "fjr1" | nonce_controller | nonce_emulator | frame ID | PDU | FV)

(nonces 4 bytes, frame ID 2 bytes, FV 8 bytes, all little-endian), computed as keyed
BLAKE2s with a 40-bit output (RFC 7693's MAC mode) from the standard library's
:mod:`hashlib`: a pre-keyed state is copied per frame. benchmarks/bench_codec.py measures
it beside HMAC-SHA256 (:func:`hmac.digest`) and AES-CMAC (``cryptography``); keyed BLAKE2s
was the fastest there (README, Security). Nothing here is a hand-made MAC.

Freshness: a monotonic counter per sender and frame ID, starting at 0 for a new session
(the session nonces are in the MAC, so an earlier session's frames never verify). The
receiver keeps the last accepted full value and rebuilds a frame's value from its 24 low
bits as the smallest value above the last one with those low bits, so a replayed frame
(same low bits) is rebuilt one wrap (2^24) later and its MAC fails; a frame of an earlier
session fails on the nonces.

Heartbeats, which bind the session, are authenticated over their own payload (it holds
the sender's nonce and the peer nonce it names) with nonces 0 in the MAC input, and their
freshness is kept per sender nonce (a second node on the same ID has its own counter).

Every frame that fails is dropped before it is decoded, counted (``failures``) and, when
``window_failures`` of them arrive within ``window`` s, reported once per window by the
caller (see :meth:`Authenticator.burst`).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import struct
import time
from pathlib import Path

FV_BITS = 24
FV_MASK = (1 << FV_BITS) - 1
MAC_BYTES = 5
PDU_BYTES = 8
FRAME_BYTES = PDU_BYTES + FV_BITS // 8 + MAC_BYTES  # 16: a valid CAN FD length
MIN_KEY_BYTES = 16
_PREFIX = b"fjr1"
_HDR = struct.Struct("<4sIIH")
_FV = struct.Struct("<Q")


class AuthKeyError(ValueError):
    """The key file cannot be used (message names the file, never the key)."""


def load_key(path: str | Path) -> bytes:
    """Read a key file (raw bytes or hex text); refused when group/other may read it."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise AuthKeyError(f"{p}: cannot read ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise AuthKeyError(f"{p}: not a regular file")
    if st.st_mode & 0o077:
        raise AuthKeyError(f"{p}: permissions {stat.S_IMODE(st.st_mode):04o} are too open "
                        "(readable or writable by group or others); chmod 600 it")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise AuthKeyError(f"{p}: cannot read ({exc.strerror})") from None
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii")) if text else b""
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) < MIN_KEY_BYTES:
        raise AuthKeyError(f"{p}: key too short ({len(key)} bytes, need >= {MIN_KEY_BYTES})")
    return key


def write_key(path: str | Path, nbytes: int = 32) -> Path:
    """Create a new random key file (hex text), mode 0600, refusing to overwrite."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(os.urandom(nbytes).hex() + "\n")
    return p


class Authenticator:
    """Seal outgoing PDUs and verify incoming frames for one node (see module docstring).

    ``heartbeat_ids``: frame IDs authenticated without the session (and their nonce's bit
    position in the PDU, for the per-sender freshness)."""

    def __init__(self, key: bytes, heartbeat_ids: dict[int, int], window: float = 1.0,
                 window_failures: int = 10) -> None:
        if len(key) < MIN_KEY_BYTES:
            raise ValueError("key too short")
        self._mac0 = hashlib.blake2s(key=key, digest_size=MAC_BYTES)  # pre-keyed; the key is not kept
        self._hb = dict(heartbeat_ids)
        self._hdr: dict[int, bytes] = {}  # frame ID -> MAC input prefix (session-dependent)
        self.session = (0, 0)
        self._tx: dict[int, int] = {}
        self._rx: dict[int | tuple[int, int], int] = {}
        self.failures = 0
        self.window = window
        self.window_failures = window_failures
        self._win_start = -1e9
        self._win_count = 0
        self._win_reported = False

    def __repr__(self) -> str:  # never the key
        return f"Authenticator(session={self.session[0]:08x}/{self.session[1]:08x})"

    def bind(self, nonce_controller: int, nonce_emulator: int) -> None:
        """New session: session frames' freshness restarts at 0 on both ends."""
        self.session = (nonce_controller, nonce_emulator)
        self._hdr.clear()
        for fid in [k for k in self._tx if k not in self._hb]:
            del self._tx[fid]
        for k in [k for k in self._rx if not isinstance(k, tuple)]:
            del self._rx[k]

    def unbind(self) -> None:
        self.bind(0, 0)

    def mac(self, fid: int, pdu: bytes, fv: int) -> bytes:
        """The 40-bit authenticator of ``pdu`` with full freshness value ``fv``."""
        hdr = self._hdr.get(fid)
        if hdr is None:
            nc, ne = (0, 0) if fid in self._hb else self.session
            hdr = self._hdr[fid] = _HDR.pack(_PREFIX, nc, ne, fid & 0xFFFF)
        h = self._mac0.copy()
        h.update(hdr + pdu + _FV.pack(fv))
        return h.digest()

    def seal(self, fid: int, pdu: bytes) -> bytes:
        """The 16-byte FD payload of ``pdu``: PDU | FV low 24 bits | MAC."""
        fv = self.next_fv(fid)
        self.advance(fid)
        return self.seal_at(fid, pdu, fv)

    def next_fv(self, fid: int) -> int:
        """The freshness value the next frame ``fid`` sealed will carry (not advanced)."""
        return self._tx.get(fid, 0)

    def advance(self, fid: int) -> None:
        """Advance ``fid``'s freshness past a frame sealed with :meth:`seal_at`."""
        self._tx[fid] = self._tx.get(fid, 0) + 1

    def seal_at(self, fid: int, pdu: bytes, fv: int) -> bytes:
        """:meth:`seal` with freshness value ``fv``, none advanced (a frame prepared ahead of
        its send: :meth:`advance` when it is sent)."""
        return pdu + (fv & FV_MASK).to_bytes(3, "little") + self.mac(fid, pdu, fv)

    def verify(self, fid: int, data: bytes | bytearray) -> bytes | None:
        """The verified 8-byte PDU of a received frame, or None (counted as a failure)."""
        try:
            if len(data) != FRAME_BYTES:
                return self._fail()  # type: ignore[func-returns-value]  # None: a failure
            if type(data) is not bytes:
                data = bytes(data)
            pdu = data[:PDU_BYTES]
            lo = int.from_bytes(data[8:11], "little")
            shift = self._hb.get(fid)
            key = fid if shift is None else (fid, int.from_bytes(pdu, "little") >> shift & 0xFFFFFFFF)
            last = self._rx.get(key)
            if last is None:
                fv = lo
            else:
                fv = (last & ~FV_MASK) | lo
                if fv <= last:
                    fv += 1 << FV_BITS
            if not hmac.compare_digest(self.mac(fid, pdu, fv), data[11:]):
                return self._fail()  # type: ignore[func-returns-value]  # None: a failure
            if shift is not None and key not in self._rx and len(self._rx) >= 64:
                self._rx.pop(next(k for k in self._rx if isinstance(k, tuple)))
            self._rx[key] = fv
            return pdu
        except Exception:  # noqa: BLE001 - garbage in must never raise
            return self._fail()  # type: ignore[func-returns-value]  # None: a failure

    def _fail(self) -> None:
        self.failures += 1
        t = time.monotonic()
        if t - self._win_start > self.window:
            self._win_start, self._win_count, self._win_reported = t, 0, False
        self._win_count += 1
        return None

    def burst(self) -> int:
        """Failures in the current window when they reached ``window_failures`` and were
        not reported yet in this window (then reported: the caller raises one event), else 0."""
        if not self._win_reported and self._win_count >= self.window_failures:
            self._win_reported = True
            return self._win_count
        return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m fjr_rt.protocol.secoc PATH``: write a new random 32-byte key file (0600)."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m fjr_rt.protocol.secoc",
                                 description="Create a new key file for bus.auth_key_file (mode 0600).")
    ap.add_argument("path", help="key file to create (never overwritten)")
    args = ap.parse_args(argv)
    try:
        p = write_key(args.path)
    except OSError as exc:
        print(f"{ap.prog}: {args.path}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"new key in {p} (mode 0600); copy it to the other node over a private channel")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
