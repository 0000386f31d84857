"""A rogue third node for the security tests: python-can, the packaged DBC and the codec,
and no key. It plays the attacks of issue 13 against a real process pair.

Every rogue value is distinctive and exact on the bus scaling, so a test can say that
not one rogue frame was applied (emulator trace) or believed (controller trace).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import can

from fjr_rt.protocol import (
    CMD, FB_ENC1, HEARTBEAT_CONTROLLER, HEARTBEAT_EMULATOR, Protocol,
)

ROGUE_U = (37.5, -37.5)  # V, exact on the 1/512 V scaling; the controller never sends it
ROGUE_THETA1 = -2.0  # rad, spoofed link-1 angle
ROGUE_NONCE_CTL = 0x0D0D0D0D
ROGUE_NONCE_EMU = 0x0E0E0E0E


class Rogue:
    """The attacker: its own python-can bus, an unbound Protocol, a recorder of what it hears."""

    def __init__(self, bus_kwargs: dict[str, Any]) -> None:
        self.bus = can.Bus(**bus_kwargs)
        self.proto = Protocol()
        self.sent: dict[str, int] = {}
        self.sent_ids: dict[int, int] = {}  # frames sent per frame ID (attacks and replays)
        self.heard: list[can.Message] = []  # every frame heard (for replays)
        self._last_counter: dict[int, int] = {}
        self._stop = threading.Event()
        self._listener = threading.Thread(target=self._listen, daemon=True)
        self._listener.start()

    # -- listening (counter sniffing, recording) -------------------------------------
    def _listen(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except Exception:  # noqa: BLE001 - bus closed
                return
            if msg is None or msg.is_error_frame:
                continue
            if len(self.heard) < 200_000:
                self.heard.append(msg)
            if len(msg.data) >= 2:
                self._last_counter[msg.arbitration_id] = msg.data[1] & 0x0F

    def sniffed_counter(self, name: str) -> int | None:
        c = self._last_counter.get(self.proto.frame_id(name))
        return None if c is None or c > 14 else c

    # -- sending ---------------------------------------------------------------------
    def _send(self, name: str, counter: int | None = None, **values: Any) -> None:
        codec = self.proto.codecs[name]
        args = [values.get(s, 0) for s in codec.signal_names]
        if counter is None:
            data = self.proto.encode(name, dict(zip(codec.signal_names, args)))
        else:
            data = codec.encode(*args, counter % 15)
        self._raw(codec.frame_id, data)
        self.sent[name] = self.sent.get(name, 0) + 1

    def _raw(self, fid: int, data: bytes) -> None:
        fd = len(data) > 8
        try:
            self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                      is_fd=fd, bitrate_switch=fd))
        except can.CanError:
            return
        self.sent_ids[fid] = self.sent_ids.get(fid, 0) + 1

    def sent_to(self, names) -> int:
        """Frames sent with the IDs of ``names``."""
        return sum(self.sent_ids.get(self.proto.frame_id(n), 0) for n in names)

    def _pace(self, duration: float, period: float, body, frames: int | None = None) -> int:
        """``body(n)`` every ``period`` s for ``duration`` s, or until ``frames`` were sent
        (a slow machine, e.g. the emulated guest, sends fewer per second: count, not time)."""
        n = 0
        end = time.monotonic() + duration
        nxt = time.monotonic()
        while time.monotonic() < end and (frames is None or n < frames):
            body(n)
            n += 1
            nxt += period
            d = nxt - time.monotonic()
            if d > 0:
                time.sleep(d)
        return n

    def cmd(self, u=ROGUE_U, enable: int = 1, sniff: bool = False, seq: int = 0) -> None:
        c = None
        if sniff:
            last = self.sniffed_counter(CMD)
            c = 0 if last is None else last + 1
        self._send(CMD, counter=c, u1=u[0] if enable else 0.0, u2=u[1] if enable else 0.0,
                   enable1=enable, enable2=enable, cmd_seq=seq)

    def cmd_flood(self, duration: float, sniff: bool = False, period: float = 0.001,
                  frames: int | None = None) -> int:
        """Rogue CMD ±37.5 V at 1 kHz, its own counter or the sniffed one + 1."""
        return self._pace(duration, period, lambda n: self.cmd(sniff=sniff, seq=n & 0x3FFF), frames)

    def reenable_sequence(self, duration: float, frames: int | None = None) -> int:
        """enable = 0 (x3), then enable = 1 at ±37.5 V (both counter styles)."""
        for sniff in (False, True):
            for _ in range(3):
                self.cmd(enable=0, sniff=sniff)
                time.sleep(0.001)
        return self._pace(duration, 0.001, lambda n: self.cmd(sniff=bool(n & 1), seq=n & 0x3FFF), frames)

    def spoof_feedback(self, duration: float, frames: int | None = None) -> int:
        """FB_ENC1 with theta1 = -2 rad and the sniffed counter + 1, at 1 kHz."""
        def body(_n: int) -> None:
            last = self.sniffed_counter(FB_ENC1)
            self._send(FB_ENC1, counter=0 if last is None else last + 1,
                       theta1=ROGUE_THETA1, theta_m1=ROGUE_THETA1)
        return self._pace(duration, 0.001, body, frames)

    def spoof_heartbeats(self, repeats: int = 3) -> None:
        """Heartbeats with new nonces for both nodes (state operational, sniffed counter + 1),
        claiming the drive and confirming a binding that does not exist."""
        for _ in range(repeats):
            for name, nonce in ((HEARTBEAT_EMULATOR, ROGUE_NONCE_EMU),
                                (HEARTBEAT_CONTROLLER, ROGUE_NONCE_CTL)):
                last = self.sniffed_counter(name)
                self._send(name, counter=0 if last is None else last + 1, state=2, mode=2,
                           session_nonce=nonce, peer_valid=1, peer_nonce_lo=0)
            time.sleep(0.02)

    def recorded(self) -> list[can.Message]:
        """What the rogue heard so far (authentic frames of the pair, and its own)."""
        return list(self.heard)

    def replay(self, frames: list[can.Message], ids: set[int], duration: float,
               count: int | None = None) -> int:
        """Send recorded authentic frames again (same IDs and bytes), paced at 1 kHz
        (at most ``count`` of them)."""
        chosen = [m for m in frames if m.arbitration_id in ids]
        if not chosen:
            return 0
        return self._pace(duration, 0.001, lambda n: self._raw(
            chosen[n % len(chosen)].arbitration_id, bytes(chosen[n % len(chosen)].data)), count)

    def close(self) -> None:
        self._stop.set()
        self._listener.join(timeout=2)
        self.bus.shutdown()
