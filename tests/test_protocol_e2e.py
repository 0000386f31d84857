"""E2E protection: CRC vectors, corruption detection, counter classification."""

from __future__ import annotations

import itertools

import can
import pytest

from fjr_rt.protocol import (
    CMD, FB_ENC1, FB_ENC2, CounterChecker, FrameStatus, Protocol, Receiver, crc8, crc8_e2e,
)
from fjr_rt.protocol.e2e import CRC8_TABLE, crc8_bitwise

S = FrameStatus


@pytest.fixture(scope="module")
def proto():
    return Protocol()


def test_published_vectors():
    # data ID 0x123, eight zero bytes, CRC in byte 0, counter in the low nibble of byte 1
    assert crc8_e2e(0x123, bytes(7)) == 0xCC
    assert crc8_e2e(0x123, bytes([0x01]) + bytes(6)) == 0x91
    assert crc8_bitwise(bytes([0x23, 0x01]) + bytes(7)) == 0xCC
    assert crc8_bitwise(bytes([0x23, 0x01, 0x01]) + bytes(6)) == 0x91


def test_table_matches_bitwise_reference():
    assert len(CRC8_TABLE) == 256
    for b in range(256):
        assert CRC8_TABLE[b] == crc8_bitwise(bytes([b]))
    data = bytes(range(1, 40))
    assert crc8(data) == crc8_bitwise(data)
    assert crc8(data, 0x5A) == crc8_bitwise(data, 0x5A)


def test_encoded_frames_carry_the_e2e_crc(proto):
    for name, codec in proto.codecs.items():
        frame = codec.encode(*([0] * len(codec.signals)), 9)
        assert frame[1] & 0x0F == 9
        assert frame[0] == crc8_e2e(codec.data_id, frame[1:]), name


def _valid_frames(proto):
    yield proto.codecs[CMD].encode(12.5, -3.25, 1, 0, 1234, 5)
    yield proto.codecs[FB_ENC1].encode(0.7, -1000.0, 14)
    yield proto.codecs[FB_ENC2].encode(-7.9, 2000.0, 0)


def _flip(frame: bytes, positions) -> bytes:
    w = int.from_bytes(frame, "little")
    for p in positions:
        w ^= 1 << p
    return w.to_bytes(8, "little")


def test_every_1_and_2_bit_flip_is_rejected(proto):
    for frame in _valid_frames(proto):
        (name, codec), = [(n, c) for n, c in proto.codecs.items() if c.decode(frame)[0] == 0]
        flips = [(p,) for p in range(64)] + list(itertools.combinations(range(64), 2))
        assert len(flips) == 64 + 2016
        for pos in flips:
            err, _, _ = codec.decode(_flip(frame, pos))
            assert err != 0, (name, pos)


def _bursts(nbits: int, maxlen: int):
    """Every error pattern whose first and last flipped bit are <= maxlen apart."""
    for length in range(1, maxlen + 1):
        for start in range(nbits - length + 1):
            if length == 1:
                yield (start,)
                continue
            for inner in range(1 << max(length - 2, 0)):
                yield (start, *(start + 1 + j for j in range(length - 2) if inner >> j & 1),
                       start + length - 1)


def _crc_order(i: int) -> int:
    """i-th bit of the CRC codeword (bytes 1..7 then byte 0, MSB first) -> frame bit."""
    byte = i // 8 + 1 if i < 56 else 0
    return 8 * byte + 7 - i % 8


def _wire_order(i: int) -> int:
    """i-th bit on the CAN wire (byte 0 first, MSB first) -> frame bit."""
    return 8 * (i // 8) + 7 - i % 8


def test_every_burst_up_to_8_bits_is_rejected(proto):
    """All bursts <= 8 bits over the whole 64-bit frame, in the CRC's own bit order."""
    n = 0
    for frame in _valid_frames(proto):
        codecs = [c for c in proto.codecs.values() if c.decode(frame)[0] == 0]
        (codec,) = codecs
        for burst in _bursts(64, 8):
            n += 1
            assert codec.decode(_flip(frame, [_crc_order(b) for b in burst]))[0] != 0, burst
    assert n == 3 * 7423


def test_bursts_in_wire_order(proto):
    """In CAN wire order every burst <= 7 bits is caught by the E2E CRC alone; of the 8-bit
    bursts only some that straddle byte 0 (CRC) -> byte 1 escape it (CRC-in-byte-0 layout of
    profile 11; CAN's own CRC-15 catches every burst <= 15 bits on a real bus)."""
    codec = proto.codecs[CMD]
    frame = codec.encode(1.0, 2.0, 1, 1, 3, 4)
    escaped = []
    for burst in _bursts(64, 8):
        bad = _flip(frame, [_wire_order(b) for b in burst])
        if bad[0] == crc8_e2e(codec.data_id, bad[1:]):  # CRC alone (data-independent)
            escaped.append(burst)
    assert escaped, "expected the documented residual"
    for burst in escaped:
        assert burst[-1] - burst[0] + 1 == 8
        assert burst[0] < 8 <= burst[-1], burst  # straddles byte 0 -> byte 1
    assert len(escaped) == 5


def test_counter_nibble_flip_is_rejected(proto):
    frame = proto.codecs[CMD].encode(1.0, 2.0, 1, 1, 3, 4)
    for bit in range(8, 12):
        assert proto.codecs[CMD].decode(_flip(frame, [bit]))[0] == 2  # E_CRC


def test_counter_15_is_rejected_even_with_valid_crc(proto):
    codec = proto.codecs[CMD]
    frame = codec.encode(1.0, 2.0, 1, 1, 3, 15)
    assert frame[0] == crc8_e2e(codec.data_id, frame[1:])
    rx = Receiver(proto)
    assert rx.receive_raw(codec.frame_id, frame)[2] is S.ERROR
    assert rx.error_counts["counter_reserved"] == 1


# ----------------------------------------------------------- counter state machine
def test_counter_sequence_classification():
    c = CounterChecker(max_delta=2)
    assert c.check(3) is S.OK  # first frame after reset
    assert c.check(4) is S.OK
    assert c.check(4) is S.REPEATED
    assert c.check(6) is S.OK_SOME_LOST and c.lost == 1
    assert c.check(7) is S.OK
    assert c.check(14) is S.WRONG_SEQUENCE  # jump of 7
    assert c.check(8) is S.OK  # continues from the last accepted: the jump was a stray
    assert c.check(0) is S.WRONG_SEQUENCE  # delta 7 again
    assert c.check(1) is S.OK  # continues from the rejected one: resync
    assert c.check(2) is S.OK
    assert c.check(14) is S.WRONG_SEQUENCE  # 2 -> 14 is 3 behind (delta 12): a late frame
    assert c.check(4) is S.OK_SOME_LOST and c.lost == 2  # continues from 2, 3 lost


def test_counter_wraps_mod_15():
    c = CounterChecker(max_delta=2)
    seq = [12, 13, 14, 0, 1]
    assert [c.check(x) for x in seq] == [S.OK] * 5
    assert c.check(3) is S.OK_SOME_LOST  # 1 -> 3: one lost
    c.reset()
    assert c.check(13) is S.OK and c.check(0) is S.OK_SOME_LOST  # 13 -> (14 lost) -> 0
    assert c.check(3) is S.WRONG_SEQUENCE  # 0 -> 3: two lost is beyond max_delta 2


def test_max_delta_is_configurable():
    c = CounterChecker(max_delta=5)
    assert c.check(0) is S.OK and c.check(5) is S.OK_SOME_LOST and c.lost == 4
    assert c.check(11) is S.WRONG_SEQUENCE
    with pytest.raises(ValueError):
        CounterChecker(max_delta=15)


# ----------------------------------------------------------- receiver behaviour
def _msg(fid, data):
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


def test_receiver_applies_only_fresh_frames(proto):
    codec = proto.codecs[FB_ENC1]
    rx = Receiver(proto, names=[FB_ENC1])
    f = [codec.encode(0.001 * k, 0.0, k % 15) for k in range(20)]
    name, vals, st = rx.receive(_msg(codec.frame_id, f[0]))
    assert (name, st) == (FB_ENC1, S.OK) and vals == {"theta1": 0.0, "theta_m1": 0.0}
    assert rx.receive(_msg(codec.frame_id, f[0])) == (None, None, S.REPEATED)  # not applied
    assert rx.receive(_msg(codec.frame_id, f[1]))[2] is S.OK
    name, vals, st = rx.receive(_msg(codec.frame_id, f[3]))  # f[2] lost
    assert st is S.OK_SOME_LOST and vals["theta1"] == codec.decode(f[3])[2][0]
    assert rx.total_lost == 1
    assert rx.receive(_msg(codec.frame_id, f[10])) == (None, None, S.WRONG_SEQUENCE)
    assert rx.receive(_msg(codec.frame_id, f[11]))[2] is S.OK  # resync after the jump
    c = rx.counts
    assert (c[S.OK], c[S.REPEATED], c[S.OK_SOME_LOST], c[S.WRONG_SEQUENCE]) == (3, 1, 1, 1)
    assert rx.counts_by_id[codec.frame_id][S.OK] == 3
    rx.reset(FB_ENC1)
    assert rx.receive(_msg(codec.frame_id, f[0]))[2] is S.OK  # history forgotten
    rx.reset()


def test_counters_are_per_message(proto):
    tx = Protocol(proto.db)
    rx = Receiver(proto)
    e1, e2 = tx.encoder(FB_ENC1), tx.encoder(FB_ENC2)
    for _ in range(30):
        assert rx.receive_raw(0x181, e1(0.0, 0.0))[2] is S.OK
        assert rx.receive_raw(0x182, e2(0.0, 0.0))[2] is S.OK
    assert rx.counts[S.OK] == 60 and rx.rejected == 0


def test_bad_frames_are_errors_and_leave_state_alone(proto):
    codec = proto.codecs[CMD]
    rx = Receiver(proto)
    good = [codec.encode(1.0, 1.0, 1, 1, k, k) for k in range(4)]
    assert rx.receive(_msg(0x201, good[0]))[2] is S.OK
    bad_crc = bytes([good[1][0] ^ 1]) + good[1][1:]
    cases = [
        _msg(0x201, bad_crc),
        _msg(0x201, good[1][:7]),  # short
        _msg(0x123, good[1]),  # unknown ID
        _msg(0x181, good[1]),  # CMD payload on FB_ENC1's ID: data ID differs -> CRC
        can.Message(arbitration_id=0x201, data=good[1], is_extended_id=True),
        can.Message(arbitration_id=0x201, is_remote_frame=True, dlc=8, is_extended_id=False),
        can.Message(is_error_frame=True),
    ]
    for m in cases:
        assert rx.receive(m) == (None, None, S.ERROR)
    assert rx.counts[S.ERROR] == len(cases)
    assert rx.error_counts["crc"] == 2 and rx.error_counts["length"] == 1
    assert rx.error_counts["unknown_id"] == 1 and rx.error_counts["frame_type"] == 3
    assert rx.receive(_msg(0x201, good[1]))[2] is S.OK  # state untouched by errors


def test_reserved_bits_and_range(proto):
    codec = proto.codecs[CMD]
    rx = Receiver(proto)
    w = int.from_bytes(codec.encode(1.0, 1.0, 1, 1, 0, 0), "little")

    def resign(word):
        data = bytearray(word.to_bytes(8, "little"))
        data[0] = crc8_e2e(codec.data_id, data[1:])
        return bytes(data)

    assert rx.receive_raw(0x201, resign(w | 1 << 63))[2] is S.ERROR  # reserved bit set
    assert rx.error_counts["reserved_bits"] == 1
    raw_41v = round(41.0 / 2**-9)
    w2 = (w & ~(0xFFFF << 12)) | (raw_41v << 12)
    assert rx.receive_raw(0x201, resign(w2))[2] is S.ERROR  # 41 V > 40 V
    assert rx.error_counts["range"] == 1


def test_unsubscribed_known_frames_are_ignored(proto):
    rx = Receiver(proto, names=[FB_ENC1])
    assert rx.receive_raw(0x201, proto.codecs[CMD].encode(0, 0, 0, 0, 0, 0))[2] is S.IGNORED
    assert rx.counts[S.IGNORED] == 1 and rx.rejected == 0
    with pytest.raises(KeyError):
        Receiver(proto, names=["NOPE"])


def test_protocol_counter_rolls_over_0_to_14(proto):
    tx = Protocol(proto.db)
    counters = [tx.encode(CMD, {"u1": 0, "u2": 0, "enable1": 0, "enable2": 0, "cmd_seq": 0})[1]
                & 15 for _ in range(32)]
    assert counters == [k % 15 for k in range(32)]
    fast = tx.encoder(CMD)
    assert fast(0, 0, 0, 0, 0)[1] & 15 == 32 % 15  # shares the counter
    m = tx.message_factory(FB_ENC1)(0.5, 1.0)
    assert m.arbitration_id == 0x181 and not m.is_extended_id and m.dlc == 8


# -- session seeds, the fresh statuses, the counter checker's limits (mutation survivors) -------
from fjr_rt.protocol.e2e import COUNTER_MODULO, data_id_crc_seed, session_crc_seed  # noqa: E402


def _session_seed_by_hand(data_id: int, nc: int, ne: int) -> int:
    """The CRC state after data-ID low, data-ID high, the controller's and the emulator's 32-bit
    nonces (little-endian), bit by bit; the next value when it equals the unbound seed."""
    base = crc8_bitwise(bytes((data_id & 0xFF, data_id >> 8)))
    seed = crc8_bitwise(nc.to_bytes(4, "little") + ne.to_bytes(4, "little"), base)
    return (base + 1) & 0xFF if seed == base else seed


@pytest.mark.parametrize("data_id", [0x201, 0x181, 0x183])
def test_session_seed_is_the_crc_state_after_both_nonces(data_id):
    for nc, ne in [(0, 0), (1, 2), (0xDEADBEEF, 0x01234567), (0xFFFFFFFF, 0x80000000)]:
        assert session_crc_seed(data_id, nc, ne) == _session_seed_by_hand(data_id, nc, ne)


def test_session_seed_never_equals_the_unbound_seed():
    data_id = 0x201
    base = data_id_crc_seed(data_id)
    collisions = [ne for ne in range(4000)
                  if crc8_bitwise((7).to_bytes(4, "little") + ne.to_bytes(4, "little"), base) == base]
    assert collisions, "no nonce pair whose plain CRC state equals the unbound seed in the range"
    for ne in collisions + list(range(50)):
        seed = session_crc_seed(data_id, 7, ne)
        assert seed != base and seed == _session_seed_by_hand(data_id, 7, ne)


def test_only_ok_and_ok_some_lost_are_fresh():
    assert {s for s in FrameStatus if s.fresh} == {S.OK, S.OK_SOME_LOST}


def test_counter_checker_max_delta_range():
    for bad in (0, COUNTER_MODULO, -1):
        with pytest.raises(ValueError, match=r"1\.\.14"):
            CounterChecker(bad)
    for good in (1, COUNTER_MODULO - 1):
        assert CounterChecker(good).max_delta == good


@pytest.mark.parametrize("max_delta", [2, 3, 5])
def test_counter_checker_resynchronizes_on_a_candidate(max_delta):
    """After a jump beyond max_delta the new counter is a candidate: its successor is OK,
    one within max_delta of it is OK_SOME_LOST with the gap counted as lost, a repeat of it
    or one too far is WRONG_SEQUENCE again."""
    for d, expect, lost in [(1, S.OK, 0), (max_delta, S.OK_SOME_LOST, max_delta - 1),
                            (2, S.OK_SOME_LOST, 1), (0, S.WRONG_SEQUENCE, 0),
                            (max_delta + 1, S.WRONG_SEQUENCE, 0)]:
        c = CounterChecker(max_delta)
        assert c.check(0) is S.OK
        jump = max_delta + 3  # beyond max_delta from 0
        assert c.check(jump) is S.WRONG_SEQUENCE and c.lost == 0
        assert c.check((jump + d) % COUNTER_MODULO) is expect, (max_delta, d)
        assert c.lost == lost, (max_delta, d)
