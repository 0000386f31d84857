"""Garbage in: never an exception, every frame classified, every invalid frame counted."""

from __future__ import annotations

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fjr_rt.protocol import FrameStatus, Protocol, Receiver, crc8_e2e

S = FrameStatus
PROTO = Protocol()
DB = PROTO.db
BY_ID = PROTO.by_id
KNOWN = np.array(sorted(BY_ID), dtype=np.int64)


def reference_valid(fid: int, data: bytes, extended: bool, remote: bool) -> bool:
    """Independent validity check (cantools for the values, e2e.crc8_e2e for the CRC)."""
    if extended or remote or fid not in BY_ID or len(data) != 8:
        return False
    codec = BY_ID[fid]
    if data[0] != crc8_e2e(codec.data_id, data[1:]) or data[1] & 15 == 15:
        return False
    if int.from_bytes(data, "little") & codec.reserved_mask:
        return False
    msg = DB.get_message_by_frame_id(fid)
    values = msg.decode(data, decode_choices=False)
    return all(s.minimum <= values[s.name] <= s.maximum for s in msg.signals)


def _batch(n: int, seed: int):
    rng = np.random.default_rng(seed)
    kind = rng.choice(4, size=n, p=[0.4, 0.3, 0.2, 0.1])
    raw = rng.integers(0, 256, size=(n, 8), dtype=np.uint8)
    lengths = rng.integers(0, 9, size=n)
    ids = rng.integers(0, 0x800, size=n)
    known = KNOWN[rng.integers(0, len(KNOWN), size=n)]
    flips = rng.integers(0, 64, size=(n, 8))
    nflips = rng.integers(1, 9, size=n)
    ext = rng.random(n) < 0.03
    rtr = rng.random(n) < 0.02
    for k in range(n):
        extended, remote = bool(ext[k]), bool(rtr[k])
        if kind[k] == 0:  # anything
            fid, data = int(ids[k]), bytes(raw[k, : lengths[k]])
        elif kind[k] == 1:  # known ID, 8 random bytes
            fid, data = int(known[k]), bytes(raw[k])
            extended = remote = False
        elif kind[k] == 2:  # known ID, random payload with a correct CRC
            fid = int(known[k])
            body = bytes(raw[k, 1:])
            data = bytes([crc8_e2e(BY_ID[fid].data_id, body)]) + body
            extended = remote = False
        else:  # a valid frame with 1..8 random bit flips
            fid = int(known[k])
            codec = BY_ID[fid]
            vals = [s.to_physical(int(rng.integers(s.raw_min, s.raw_max + 1)))
                    for s in codec.signals]
            w = int.from_bytes(codec.encode(*vals, int(rng.integers(0, 15))), "little")
            for b in flips[k, : nflips[k]]:
                w ^= 1 << int(b)
            data = w.to_bytes(8, "little")
            extended = remote = False
        yield fid, data, extended, remote


def test_1e5_random_frames():
    n = 100_000
    rx = Receiver(PROTO)
    invalid = 0
    for fid, data, extended, remote in _batch(n, seed=2024):
        msg = can.Message(arbitration_id=fid, data=data, is_extended_id=extended,
                          is_remote_frame=remote, dlc=len(data))
        name, values, status = rx.receive(msg)  # must not raise
        valid = reference_valid(fid, data, extended, remote)
        invalid += not valid
        if status is S.ERROR:
            assert not valid, (hex(fid), data.hex())
            assert name is None and values is None
        else:
            assert valid, (hex(fid), data.hex(), status)
            if status.fresh:
                assert name == BY_ID[fid].name and set(values) == set(BY_ID[fid].signal_names)
            else:
                assert values is None
    assert rx.total == n
    assert rx.counts[S.ERROR] == invalid
    assert sum(rx.error_counts.values()) == invalid
    assert sum(sum(c.values()) for c in rx.counts_by_id.values()) == n
    # the batch really exercised every class
    for status in (S.OK, S.ERROR, S.WRONG_SEQUENCE, S.OK_SOME_LOST, S.REPEATED):
        assert rx.counts[status] > 0, status
    for reason in ("length", "crc", "unknown_id", "counter_reserved", "reserved_bits", "range",
                   "frame_type"):
        assert rx.error_counts[reason] > 0, reason


frames = st.tuples(
    st.integers(-(1 << 40), 1 << 40) | st.sampled_from(sorted(BY_ID)),
    st.binary(max_size=16) | st.binary(min_size=8, max_size=8),
    st.booleans(), st.booleans(), st.booleans(),
)


@settings(max_examples=500, deadline=None)
@given(st.lists(frames, max_size=20))
def test_receive_never_raises(batch):
    rx = Receiver(PROTO)
    for fid, data, extended, remote, error in batch:
        try:
            msg = can.Message(arbitration_id=fid, data=data, is_extended_id=extended,
                              is_remote_frame=remote, is_error_frame=error,
                              check=False)
        except Exception:  # noqa: BLE001 - python-can itself refused the garbage
            continue
        before = rx.total
        name, values, status = rx.receive(msg)
        assert rx.total == before + 1
        assert (values is None) == (not status.fresh)
        if status.fresh:
            assert reference_valid(fid, bytes(data), extended, remote)


def test_non_message_garbage_is_counted():
    rx = Receiver(PROTO)
    for junk in (None, object(), 42, "frame"):
        assert rx.receive(junk)[2] is S.ERROR
    for fid, data in ((None, None), ([1], b"x"), (0x181, None), (0x181, [0] * 8),
                      (0x181, "abcdefgh"), (0x201, 3.5)):
        assert rx.receive_raw(fid, data)[2] is S.ERROR
    assert rx.counts[S.ERROR] == 10 and rx.total == 10
