"""Codec benchmark (not a test): microseconds per frame, cantools vs the compiled codec.

    .venv/bin/python benchmarks/bench_codec.py [--frames N]

For each real-time frame and for the full receive path, in one run:

* cantools: ``Message.encode(dict)`` (values + crc + counter; the CRC itself not
  included, which flatters cantools) and ``Message.decode(bytes)``;
* ours: ``MessageCodec.encode(*values, counter)`` (clamp, scale, pack, CRC) and
  ``MessageCodec.decode(bytes)`` (length, CRC, counter, reserved bits, range, scale);
* ours end to end: ``Protocol.encoder(name)`` (+ tx counter) and
  ``Receiver.receive_tuple`` / ``receive`` on a ``can.Message`` (+ counter
  classification, counts; fresh frames, so every one is OK and returned).

* SecOC (``bus.auth_key_file``): ``Authenticator.seal`` (MAC generation, FV, 16-byte
  frame) and ``Authenticator.verify`` (FV rebuild, MAC generation, constant-time compare)
  per frame, their sum against the 5 us target; beside them the bare primitives:
  pre-keyed BLAKE2s ``.copy()`` (ours), keyed BLAKE2s one-shot, ``hmac.digest`` SHA-256,
  a pre-keyed ``hmac.new(...).copy()`` and, when the ``cryptography`` package is
  installed, AES-CMAC.

Timing: best of 5 repeats of N calls each (``timeit``), garbage collector on.
"""

from __future__ import annotations

import argparse
import itertools
import platform
import sys
import timeit

import can

from fjr_rt.protocol import CMD, FB_DRIVE, FB_ENC1, FB_ENC2, FrameStatus, Protocol, Receiver

SAMPLES = {
    CMD: (12.3, -4.5, 1, 1, 1234),
    FB_ENC1: (0.7853981633974483, 78.53981633974483),
    FB_ENC2: (-0.5235987755982988, -52.35987755982988),
    FB_DRIVE: (3.25, -1.75, 1, 0, 0, 1, 1, 0, 1234),
}


def best_us(fn, number: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000, help="calls per repeat (default 20000)")
    args = ap.parse_args(argv)
    n = args.frames

    proto = Protocol()
    db = proto.db
    print(f"python {platform.python_version()} on {platform.machine()}, "
          f"cantools {__import__('cantools').__version__}; best of 5 x {n} calls; us per frame")
    print()
    print("| frame | cantools encode | ours encode | ratio | cantools decode | ours decode "
          "| ratio | ours encoder() | ours receive_tuple | ours receive (dict) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for name, values in SAMPLES.items():
        codec = proto.codecs[name]
        msg = db.get_message_by_name(name)
        frame = codec.encode(*values, 0)
        as_dict = {"crc": frame[0], "counter": 0, **dict(zip(codec.signal_names, values))}
        assert msg.encode(as_dict) == frame
        ct_enc = best_us(lambda: msg.encode(as_dict), n // 4)
        ct_dec = best_us(lambda: msg.decode(frame), n // 4)
        enc = codec.encode
        dec = codec.decode
        our_enc = best_us(lambda: enc(*values, 0), n)
        our_dec = best_us(lambda: dec(frame), n)
        fast = proto.encoder(name)
        our_fast = best_us(lambda: fast(*values), n)
        # fresh frames: consecutive counters 0..14, cycled (every frame classified OK)
        ring = itertools.cycle([can.Message(arbitration_id=codec.frame_id, is_extended_id=False,
                                            data=codec.encode(*values, c)) for c in range(15)])
        rx = Receiver(proto)
        our_rx = best_us(lambda: rx.receive_tuple(next(ring)), n)
        assert rx.counts[FrameStatus.OK] == rx.total
        our_rxd = best_us(lambda: rx.receive(next(ring)), n)
        assert rx.counts[FrameStatus.OK] == rx.total
        worst = max(worst, our_enc, our_dec)
        print(f"| {name} | {ct_enc:.2f} | {our_enc:.2f} | {ct_enc / our_enc:.1f}x | {ct_dec:.2f} "
              f"| {our_dec:.2f} | {ct_dec / our_dec:.1f}x | {our_fast:.2f} | {our_rx:.2f} "
              f"| {our_rxd:.2f} |")
    print()
    verdict = "meets" if worst <= 5.0 else "MISSES"
    print(f"worst compiled encode/decode: {worst:.2f} us per frame ({verdict} the 5 us target)")
    print()
    secoc(proto, n)
    sys.stdout.flush()


def secoc(proto: Protocol, n: int) -> None:
    """MAC generation + verification per frame (SecOC framing), and the primitives."""
    import hashlib
    import hmac

    from fjr_rt.protocol.secoc import Authenticator

    key = bytes(range(32))
    print("| frame | seal (MAC gen) | verify (MAC gen + compare) | seal + verify | codec encode + decode |")
    print("|---|---|---|---|---|")
    worst = 0.0
    for name, values in SAMPLES.items():
        codec = proto.codecs[name]
        fid = codec.frame_id
        pdu = codec.encode(*values, 0)
        tx, rx = Authenticator(key, {}), Authenticator(key, {})
        tx.bind(0x11223344, 0x55667788)
        rx.bind(0x11223344, 0x55667788)
        seal_us = best_us(lambda: tx.seal(fid, pdu), n)
        frames = [tx.seal(fid, pdu) for _ in range(5 * n + 10)]
        it = iter(frames)
        ver_us = best_us(lambda: rx.verify(fid, next(it)), n)
        assert rx.failures == 0, "fresh authentic frames must all verify"
        enc_dec = best_us(lambda: codec.decode(codec.encode(*values, 0)), n)
        worst = max(worst, seal_us + ver_us)
        print(f"| {name} | {seal_us:.2f} | {ver_us:.2f} | {seal_us + ver_us:.2f} | {enc_dec:.2f} |")
    verdict = "meets" if worst <= 5.0 else "MISSES"
    print(f"\nworst MAC generation + verification: {worst:.2f} us per frame ({verdict} the 5 us target)")
    msg = bytes(30)
    pre = hmac.new(key, digestmod=hashlib.sha256)
    b2 = hashlib.blake2s(key=key, digest_size=5)
    prims = {
        "hashlib.blake2s(key=key, digest_size=5) pre-keyed, .copy().update().digest() (ours)":
            lambda: (lambda h: (h.update(msg), h.digest()))(b2.copy()),
        "hashlib.blake2s(msg, key=key, digest_size=5) one-shot":
            lambda: hashlib.blake2s(msg, key=key, digest_size=5).digest(),
        "hmac.digest(key, msg, 'sha256')": lambda: hmac.digest(key, msg, "sha256"),
        "hmac.new(key, sha256) pre-keyed, .copy().update().digest()":
            lambda: (lambda h: (h.update(msg), h.digest()))(pre.copy()),
    }
    try:
        from cryptography.hazmat.primitives import cmac
        from cryptography.hazmat.primitives.ciphers import algorithms

        aes = algorithms.AES(key[:16])

        def aes_cmac() -> bytes:
            c = cmac.CMAC(aes)
            c.update(msg)
            return c.finalize()

        prims["cryptography AES-128-CMAC"] = aes_cmac
    except ImportError:
        print("(cryptography not installed: AES-CMAC not measured)")
    print("\n| MAC primitive over a 30-byte SecOC input | us per MAC |")
    print("|---|---|")
    for label, fn in prims.items():
        print(f"| {label} | {best_us(fn, n):.2f} |")


if __name__ == "__main__":
    main()
