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
    sys.stdout.flush()


if __name__ == "__main__":
    main()
