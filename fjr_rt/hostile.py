"""Hostile traffic for tests and the reliability suite: a third node on the bus.

    python -m fjr_rt.hostile malformed --channel 239.255.1.2 --port 43000
    python -m fjr_rt.hostile flood --channel 239.255.1.2 --port 43000 --ids ext --rate 0 --duration 30
    python -m fjr_rt.hostile flood --interface socketcan --channel vcan0 --ids std-foreign --rate 10000
    python -m fjr_rt.hostile rogue --channel 239.255.1.2 --port 43000 --frame CMD --count 100

``malformed`` sends the datagrams python-can cannot decode (udp_multicast only: the bytes
of a datagram are not a CAN frame); ``flood`` sends frames of random IDs (``ext``: 29-bit;
``std-foreign``: 11-bit IDs that are none of the protocol's; ``own-crc``: the protocol's
IDs with a bad CRC) at ``--rate`` frames/s (0 = as fast as it can) and prints what it sent
as JSON; ``rogue`` sends CRC-valid frames of one protocol message (a foreign sender).
Every loop is bounded in count and time and only addresses the bus given.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

MALFORMED: dict[str, bytes] = {}


def _malformed() -> dict[str, bytes]:
    """Datagrams python-can's udp_multicast raises on (name -> bytes)."""
    import msgpack

    # ID 0x181 (FB_ENC1): past the ID filter, so that python-can's decode has to reject them
    base = {"timestamp": 0.0, "arbitration_id": 0x181, "is_extended_id": False, "is_remote_frame": False,
            "is_error_frame": False, "channel": None, "dlc": 8, "data": b"\0" * 8, "is_fd": False,
            "bitrate_switch": False, "error_state_indicator": False}
    return {
        "not_msgpack": b"\xc1\xc1garbage, not msgpack",
        "truncated": msgpack.packb(base, use_bin_type=True)[:30],
        "not_a_dict": msgpack.packb([1, 2, 3], use_bin_type=True),
        "id_0x800_11bit": msgpack.packb({**base, "arbitration_id": 0x800}, use_bin_type=True),
        "dlc8_3_bytes": msgpack.packb({**base, "data": b"\1\2\3"}, use_bin_type=True),
        "unknown_key": msgpack.packb({**base, "bogus": 1}, use_bin_type=True),
        "empty": b"",
    }


def datagram(fid: int, data: bytes, extended: bool) -> bytes:
    """A python-can udp_multicast datagram of one classic frame."""
    import can
    from can.interfaces.udp_multicast.utils import pack_message

    return pack_message(can.Message(arbitration_id=fid, data=data, is_extended_id=extended,
                                    timestamp=time.time()))


class UdpSender:
    """Raw UDP to a udp_multicast group (what python-can's bus would send, or anything)."""

    def __init__(self, group: str, port: int) -> None:
        self.addr = (group, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)  # never off this host
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)

    def send(self, data: bytes) -> bool:
        try:
            self.sock.sendto(data, self.addr)
            return True
        except OSError:  # ENOBUFS under a flood: count and go on
            return False

    def close(self) -> None:
        self.sock.close()


def protocol_ids() -> set[int]:
    from .protocol import Protocol

    return set(Protocol().by_id)


def flood_payloads(kind: str, n: int, seed: int, interface: str) -> list:
    """``n`` pre-built frames (datagrams for udp, can.Message otherwise) of ``kind``."""
    import can

    rng = np.random.default_rng(seed)
    own = sorted(protocol_ids())
    if kind == "ext":
        ids = rng.integers(0, 1 << 29, n)
        ext = True
    elif kind == "std-foreign":
        pool = np.array([i for i in range(0x800) if i not in set(own)])
        ids = pool[rng.integers(0, len(pool), n)]
        ext = False
    elif kind == "own-crc":  # the protocol's IDs, data that fails the CRC (or the counter)
        ids = np.array(own)[rng.integers(0, len(own), n)]
        ext = False
    else:
        raise SystemExit(f"fjr_rt.hostile: --ids: unknown kind {kind!r}")
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    if interface == "udp_multicast":
        return [datagram(int(i), bytes(d), ext) for i, d in zip(ids, data)]
    return [can.Message(arbitration_id=int(i), data=bytes(d), is_extended_id=ext) for i, d in zip(ids, data)]


_STOP: list[int] = []  # set by SIGTERM/SIGINT: the flood ends early and still reports


def paced(rate: float, duration: float, total: int | None = None) -> Iterator[int]:
    """Yield how many frames to send now, keeping ``rate`` frames/s (0 = unpaced)."""
    t0 = time.monotonic()
    sent = 0
    while not _STOP:
        t = time.monotonic() - t0
        if t >= duration or (total is not None and sent >= total):
            return
        if rate <= 0:
            k = 64
        else:
            k = int(rate * t) - sent
            if k <= 0:
                time.sleep(min(0.0005, 1.0 / rate))
                continue
            k = min(k, 256)
        sent += k
        yield k


def flood(interface: str, channel: str, port: int | None, kind: str, rate: float, duration: float,
          seed: int = 0) -> dict:
    payloads = flood_payloads(kind, 4096, seed, interface)
    n_ok = n_fail = 0
    i = 0
    t0 = time.monotonic()
    send: Callable[[Any], bool]
    close: Callable[[], None]
    if interface == "udp_multicast":
        tx = UdpSender(channel, port or 43113)
        send = tx.send
        close = tx.close
    else:
        import can

        bus = can.Bus(interface=interface, channel=channel)

        def send_can(m: Any) -> bool:
            try:
                bus.send(m)
                return True
            except Exception:  # noqa: BLE001 - a full queue under a flood: count and go on
                return False

        send = send_can
        close = bus.shutdown
    try:
        for k in paced(rate, duration):
            for _ in range(k):
                if send(payloads[i & 4095]):
                    n_ok += 1
                else:
                    n_fail += 1
                i += 1
    finally:
        close()
    dt = time.monotonic() - t0
    return {"kind": kind, "rate_asked": rate, "duration_s": round(dt, 3), "sent": n_ok, "failed": n_fail,
            "rate_achieved": round(n_ok / dt, 1) if dt > 0 else None}


def malformed(group: str, port: int, repeat: int = 1, gap: float = 0.01) -> dict:
    tx = UdpSender(group, port)
    sent: dict[str, int] = {}
    try:
        for _ in range(repeat):
            for name, data in _malformed().items():
                if tx.send(data):
                    sent[name] = sent.get(name, 0) + 1
                time.sleep(gap)
    finally:
        tx.close()
    return {"sent": sent, "total": sum(sent.values())}


def rogue(interface: str, channel: str, port: int | None, frame: str, count: int, gap: float) -> dict:
    """CRC-valid frames of ``frame`` (e.g. CMD with 0 V, enabled) from a third node."""
    import can

    from .protocol import Protocol

    proto = Protocol()
    names = proto.signal_names(frame)
    kw: dict[str, Any] = {"interface": interface, "channel": channel}
    if interface == "udp_multicast":
        kw.update(port=port, fd=False, hop_limit=0)  # never off this host (as UdpSender)
    bus = can.Bus(**kw)
    n = 0
    try:
        for i in range(count):
            if _STOP:
                break
            vals = {s: 0 for s in names}
            if "cmd_seq" in vals:
                vals["cmd_seq"] = i % 1000
            bus.send(proto.make_message(frame, vals))
            n += 1
            time.sleep(gap)
    finally:
        bus.shutdown()
    return {"frame": frame, "id": f"{proto.frame_id(frame):#05x}", "sent": n}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fjr_rt.hostile", description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=("malformed", "flood", "rogue"))
    ap.add_argument("--interface", default="udp_multicast")
    ap.add_argument("--channel", required=True)
    ap.add_argument("--port", type=int)
    ap.add_argument("--ids", default="ext", help="flood: ext | std-foreign | own-crc")
    ap.add_argument("--rate", type=float, default=0.0, help="flood: frames/s (0 = as fast as possible)")
    ap.add_argument("--duration", type=float, default=5.0, help="flood: s (at most 600)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=1, help="malformed: rounds of every kind")
    ap.add_argument("--frame", default="CMD", help="rogue: protocol message name")
    ap.add_argument("--count", type=int, default=100, help="rogue: frames")
    ap.add_argument("--gap", type=float, default=0.001, help="rogue / malformed: s between frames")
    a = ap.parse_args(argv)
    import signal

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda signum, _f: _STOP.append(signum))
    if a.interface == "udp_multicast" and a.port is None:
        ap.error("--port is required with udp_multicast")
    if a.what == "flood":
        res = flood(a.interface, a.channel, a.port, a.ids, a.rate, min(a.duration, 600.0), a.seed)
    elif a.what == "malformed":
        if a.interface != "udp_multicast":
            ap.error("malformed datagrams need --interface udp_multicast")
        res = malformed(a.channel, a.port, min(a.repeat, 10_000), a.gap)
    else:
        from .protocol import Protocol

        if a.frame not in Protocol().codecs:
            ap.error(f"--frame: unknown message {a.frame!r}")
        res = rogue(a.interface, a.channel, a.port, a.frame, min(a.count, 1_000_000), a.gap)
    print(json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
