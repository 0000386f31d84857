"""Compiled codec == cantools; value clamping and rejection; quantization bit-identity."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from fjr_rt.protocol import CMD, FB_DRIVE, FB_ENC1, FB_ENC2, Protocol, Receiver
from plant_emulator import sensors

PROTO = Protocol()
DB = PROTO.db
NAMES = sorted(PROTO.codecs)


def _raw_strategy(s):
    return st.integers(s.raw_min, s.raw_max)


@st.composite
def message_and_raws(draw):
    name = draw(st.sampled_from(NAMES))
    codec = PROTO.codecs[name]
    raws = [draw(_raw_strategy(s)) for s in codec.signals]
    counter = draw(st.integers(0, 14))
    return name, raws, counter


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(message_and_raws())
def test_encode_equals_cantools(case):
    name, raws, counter = case
    codec = PROTO.codecs[name]
    values = [s.to_physical(r) for s, r in zip(codec.signals, raws)]
    ours = codec.encode(*values, counter)
    msg = DB.get_message_by_name(name)
    ref = msg.encode({"crc": ours[0], "counter": counter, **dict(zip(codec.signal_names, values))},
                     scaling=True, strict=True)
    assert ours == ref


@settings(max_examples=400, deadline=None)
@given(message_and_raws())
def test_decode_equals_cantools(case):
    name, raws, counter = case
    codec = PROTO.codecs[name]
    msg = DB.get_message_by_name(name)
    # build the frame with cantools alone (raw values), then fix the CRC
    raw_dict = {"crc": 0, "counter": counter, **dict(zip(codec.signal_names, raws))}
    frame = bytearray(msg.encode(raw_dict, scaling=False, strict=False))
    from fjr_rt.protocol import crc8_e2e
    frame[0] = crc8_e2e(codec.data_id, frame[1:])
    err, n, ours = codec.decode(bytes(frame))
    assert err == 0 and n == counter
    ref = msg.decode(bytes(frame), decode_choices=False, scaling=True)
    assert ref["crc"] == frame[0] and ref["counter"] == counter
    for sig, v in zip(codec.signal_names, ours):
        assert v == ref[sig], sig
        assert struct.pack("<d", float(v)) == struct.pack("<d", float(ref[sig]))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(NAMES), st.data())
def test_random_physical_values_round_trip_like_cantools(name, data):
    """Arbitrary in-range floats (not exactly on a half count: cantools rounds half to even,
    we round half away from zero like sensors.quantize)."""
    codec = PROTO.codecs[name]
    vals = []
    for s in codec.signals:
        if s.is_integer:
            vals.append(data.draw(st.integers(s.raw_min, s.raw_max)))
        else:
            v = data.draw(st.floats(s.minimum, s.maximum, allow_nan=False))
            frac = (v / s.scale) % 1.0
            assume(frac != 0.5)
            vals.append(v)
    ours = codec.encode(*vals, 3)
    msg = DB.get_message_by_name(name)
    ref = msg.encode({"crc": ours[0], "counter": 3, **dict(zip(codec.signal_names, vals))})
    assert ours == ref
    assert msg.decode(ours, decode_choices=False) == {
        "crc": ours[0], "counter": 3, **dict(zip(codec.signal_names, codec.decode(ours)[2]))}


def test_encode_clamps_to_physical_range():
    cmd = PROTO.codecs[CMD]
    _, _, (u1, u2, *_rest) = cmd.decode(cmd.encode(1e9, -1e9, 1, 1, 0, 0))
    assert (u1, u2) == (40.0, -40.0)
    _, _, (u1, u2, *_rest) = cmd.decode(cmd.encode(math.inf, -math.inf, 1, 1, 0, 0))
    assert (u1, u2) == (40.0, -40.0)
    _, _, (u1, u2, en1, en2, seq) = cmd.decode(cmd.encode(math.nan, 40.000001, 7, -3, 1 << 20, 0))
    assert (u1, u2, en1, en2, seq) == (0.0, 40.0, 1, 0, 16383)  # NaN -> 0 V, ints clamp
    enc = PROTO.codecs[FB_ENC1]
    _, _, (th, thm) = enc.decode(enc.encode(100.0, -5000.0, 0))
    assert th == sensors.THETA.maximum and thm == sensors.THETA_M.minimum
    drv = PROTO.codecs[FB_DRIVE]
    _, _, vals = drv.decode(drv.encode(1e6, -1e6, True, False, 1, 0, 0, 1, np.int64(9), 0))
    assert vals == (sensors.CURRENT.maximum, sensors.CURRENT.minimum, 1, 0, 1, 0, 0, 1, 9)


def test_dict_encode_checks_signal_names():
    with pytest.raises(KeyError):
        PROTO.codecs[CMD].encode_dict({"u1": 0.0}, 0)
    with pytest.raises(KeyError):
        PROTO.codecs[FB_ENC1].encode_dict({"theta1": 0.0, "theta_m1": 0.0, "tehta": 1}, 0)


def test_decode_rejects_out_of_range_raw():
    """A correctly protected frame whose raw value maps outside [min, max] is rejected."""
    from fjr_rt.protocol import crc8_e2e
    rx = Receiver(PROTO)
    msg = DB.get_message_by_name(CMD)
    for raw in (20481, -20481, 32767, -32768):
        frame = bytearray(msg.encode({"crc": 0, "counter": 0, "u1": raw, "u2": 0, "enable1": 0,
                                      "enable2": 0, "cmd_seq": 0}, scaling=False, strict=False))
        frame[0] = crc8_e2e(PROTO.codecs[CMD].data_id, frame[1:])
        assert PROTO.codecs[CMD].decode(bytes(frame))[0] == 5
        assert rx.receive_raw(0x201, bytes(frame))[1] is None
    hb = DB.get_message_by_name("HEARTBEAT_EMULATOR")
    frame = bytearray(hb.encode({"crc": 0, "counter": 0, "state": 9, "mode": 3,
                                 "session_nonce": 1, "peer_valid": 0, "peer_nonce_lo": 0}, scaling=False, strict=False))
    frame[0] = crc8_e2e(PROTO.codecs["HEARTBEAT_EMULATOR"].data_id, frame[1:])
    assert PROTO.codecs["HEARTBEAT_EMULATOR"].decode(bytes(frame))[0] == 5  # state 9 unknown
    assert rx.receive_raw(0x702, bytes(frame))[2].name == "ERROR"
    assert rx.error_counts["range"] == 5


# ------------------------------------------------------- offline == lock-step numbers
def _bits(x: float) -> bytes:
    return struct.pack("<d", x)  # bit pattern: also tells 0.0 from -0.0


@pytest.mark.parametrize("name, res_list", [
    (CMD, (sensors.VOLTAGE, sensors.VOLTAGE)),
    (FB_ENC1, (sensors.THETA, sensors.THETA_M)),
    (FB_ENC2, (sensors.THETA, sensors.THETA_M)),
    (FB_DRIVE, (sensors.CURRENT, sensors.CURRENT)),
])
def test_offline_quantize_is_bit_identical_to_decode_of_encode(name, res_list):
    codec = PROTO.codecs[name]
    rng = np.random.default_rng(4)
    n_analog = len(res_list)
    extras = [0] * (len(codec.signals) - n_analog)
    for res in res_list:
        assert res.name.startswith(("theta", "current", "voltage"))
    samples = []
    for res in res_list:
        span = res.maximum - res.minimum
        x = np.concatenate([
            rng.uniform(res.minimum - 0.1 * span, res.maximum + 0.1 * span, 4000),
            rng.normal(0.0, res.scale * 50, 2000),  # around zero, many small counts
            (np.arange(-200, 200) + 0.5) * res.scale,  # exact half counts (ties)
            np.array([0.0, -0.0, res.minimum, res.maximum, 1e300, -1e300, np.inf, -np.inf,
                      np.nan, res.scale * 0.49999999, -res.scale * 0.5]),
        ])
        samples.append(x)
    n = min(len(s) for s in samples)
    for k in range(n):
        xs = [float(s[k]) for s in samples]
        _, _, decoded = codec.decode(codec.encode(*xs, *extras, k % 15))
        for x, res, y in zip(xs, res_list, decoded):
            q = sensors.quantize(x, res.scale, res.minimum, res.maximum)
            assert _bits(q) == struct.pack("<d", y), (name, x, q, y)


def test_quantization_table_rows_match_dbc():
    table = sensors.quantization_table()
    rows = {sensors.Q_THETA: "theta1", sensors.Q_THETA_M: "theta_m1",
            sensors.Q_CURRENT: "ia1", sensors.Q_VOLTAGE: "u1"}
    for row, sig_name in rows.items():
        sig = next(s for m in DB.messages for s in m.signals if s.name == sig_name)
        assert tuple(table[row]) == (sig.scale, sig.minimum, sig.maximum)


def test_codec_speed_smoke():
    """Not a benchmark (see benchmarks/bench_codec.py): just catch a 10x regression."""
    import time
    enc = PROTO.codecs[FB_ENC1].encode
    dec = PROTO.codecs[FB_ENC1].decode
    frame = enc(0.5, 100.0, 0)
    t0 = time.perf_counter()
    for _ in range(20000):
        enc(0.5, 100.0, 0)
        dec(frame)
    per_frame = (time.perf_counter() - t0) / 20000 / 2
    assert per_frame < 50e-6


def test_raw_bounds_against_brute_force():
    """The raw range of a signal is every raw value whose physical value (raw scale + offset)
    lies in [minimum, maximum], clipped to the bit range: checked by enumeration, with limits
    on the grid, one ulp off it and beyond the bits (where float division rounds wrongly)."""
    from fjr_rt.protocol.codec import _raw_bounds

    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(4000):
        signed, length = bool(rng.integers(2)), int(rng.integers(2, 9))
        scale = float(rng.choice([0.1, 0.25, 1 / 3, 0.5, 1.0, 2.0, 0.3, 0.007]))
        offset = float(rng.choice([0.0, -1.5, 0.7, 3.0]))
        lo_bits, hi_bits = (-(1 << (length - 1)), (1 << (length - 1)) - 1) if signed else (0, (1 << length) - 1)

        def pick():
            v = int(rng.integers(lo_bits - 3, hi_bits + 4)) * scale + offset
            return [v, np.nextafter(v, np.inf), np.nextafter(v, -np.inf)][int(rng.integers(3))]

        minimum, maximum = sorted((pick(), pick()))
        grid = [r for r in range(lo_bits, hi_bits + 1) if minimum <= r * scale + offset <= maximum]
        if grid:
            assert _raw_bounds(signed, length, scale, offset, minimum, maximum) == (grid[0], grid[-1]), \
                (signed, length, scale, offset, minimum, maximum)
            checked += 1
    assert checked > 2000


def _synthetic_signal(signed, length, scale, offset, minimum, maximum, unit=None):
    from cantools.database.can import Signal
    from cantools.database.conversion import BaseConversion
    return Signal("s", 0, length, "little_endian", signed, conversion=BaseConversion.factory(scale, offset),
                  minimum=minimum, maximum=maximum, unit=unit)


def test_layout_raw_bounds_and_physical_values_equal_cantools():
    """_layout of synthetic cantools signals (signed and unsigned, 1..10 bits, scales and offsets
    that are not powers of ten, limits absent, on the grid, off it, equal, beyond the bits) against
    an independent computation: the bit range from the length, absent limits defaulting to the
    physical value of the bit range's ends, raw_min/raw_max by enumeration, to_physical equal to
    cantools' own raw_to_scaled (value, type and bit pattern), the unit carried over."""
    from fjr_rt.protocol.codec import _layout

    rng = np.random.default_rng(11)
    checked = empty = single = 0
    for k in range(3000):
        signed, length = bool(rng.integers(2)), int(rng.integers(1, 11))
        scale, offset = [(1, 0), (1, 1), (1, -3), (0.5, 0), (0.3, -1.5), (2, 0.7), (0.25, 3), (1, 0.5),
                         (1 / 3, 0), (0.007, -0.2), (1.0, 0.0)][int(rng.integers(11))]  # 1.0: int raws too
        lo_bits = -(2 ** (length - 1)) if signed else 0
        hi_bits = 2 ** (length - 1) - 1 if signed else 2 ** length - 1

        def pick():
            kind = int(rng.integers(4))
            if kind == 0:
                return None
            v = int(rng.integers(lo_bits - 3, hi_bits + 4)) * scale + offset
            return [v, v + 0.37 * scale, v - 0.21 * scale][kind - 1]

        minimum, maximum = pick(), pick()
        if minimum is not None and maximum is not None:
            if k % 5 == 0:
                maximum = minimum  # a single value (or none)
            minimum, maximum = min(minimum, maximum), max(minimum, maximum)
        unit = ["V", "rad", None, ""][k % 4]
        sig = _synthetic_signal(signed, length, scale, offset, minimum, maximum, unit)
        lo_phys = lo_bits * scale + offset if minimum is None else minimum
        hi_phys = hi_bits * scale + offset if maximum is None else maximum
        grid = [r for r in range(lo_bits, hi_bits + 1) if lo_phys <= r * scale + offset <= hi_phys]
        if not grid:
            with pytest.raises(ValueError, match="empty range"):
                _layout(sig)
            empty += 1
            continue
        lay = _layout(sig)
        assert (lay.minimum, lay.maximum) == (lo_phys, hi_phys)
        assert (lay.raw_min, lay.raw_max) == (grid[0], grid[-1]), (signed, length, scale, offset, minimum, maximum)
        assert lay.unit == (unit or "")
        assert lay.mask == 2 ** length - 1
        for r in {grid[0], grid[-1], grid[len(grid) // 2], lo_bits, hi_bits}:
            ours, ref = lay.to_physical(r), sig.conversion.raw_to_scaled(r)
            assert type(ours) is type(ref) and ours == ref, (scale, offset, r, ours, ref)
            assert struct.pack("<d", ours) == struct.pack("<d", ref)
        single += len(grid) == 1
        checked += 1
    assert checked > 1500 and empty > 20 and single > 50, (checked, empty, single)


def test_raw_bounds_of_a_large_offset_take_few_steps():
    """A 32-bit signal whose offset is 10^10 counts, limits up to 1.5 10^9 counts from it: the
    first guess comes from the division, the loops only correct its rounding (a wrong guess
    walks about 10^9 counts, minutes in Python: the mutation run sees it as a hang)."""
    from fractions import Fraction

    from fjr_rt.protocol.codec import _raw_bounds

    scale, offset = 2.0 ** -10, 1e7  # r * scale + offset is exact for the raws involved
    for signed in (False, True):
        for dmin, dmax in ((3.3, 7.9), (-5.5, 2.25), (0.0, 0.0), (1e6 + 0.3, 1.5e6 + 0.1)):
            minimum, maximum = offset + dmin, offset + dmax
            lo = math.ceil((Fraction(minimum) - Fraction(offset)) / Fraction(scale))
            hi = math.floor((Fraction(maximum) - Fraction(offset)) / Fraction(scale))
            lo_bits = -(2 ** 31) if signed else 0
            assert _raw_bounds(signed, 32, scale, offset, minimum, maximum) == (max(lo, lo_bits), hi)


_WIDE_DBC = '''VERSION ""

NS_ :

BS_:

BU_: A

BO_ 256 WIDE_U: 8 A
 SG_ crc : 0|8@1+ (1,0) [0|255] "" A
 SG_ counter : 8|4@1+ (1,0) [0|15] "" A
 SG_ big : 12|52@1+ (1,0) [0|4503599627370495] "" A

BO_ 257 WIDE_S: 8 A
 SG_ crc : 0|8@1+ (1,0) [0|255] "" A
 SG_ counter : 8|4@1+ (1,0) [0|15] "" A
 SG_ big : 12|52@1- (1,0) [-2251799813685248|2251799813685247] "" A

BA_DEF_ BO_  "DataID" INT 0 65535;
BA_DEF_DEF_  "DataID" 0;
BA_ "DataID" BO_ 256 4660;
BA_ "DataID" BO_ 257 4661;
'''


def test_widest_integer_signals_are_exact_like_cantools():
    """The E2E layout (crc 0|8, counter 8|4, DLC 8) leaves 52 data bits: a 52-bit integer signal,
    unsigned and signed, carries its extremes (and ints beyond them, clamped) exactly, frame bits
    equal to cantools' encoding and decoded back as the same int. A wider signal cannot be
    declared (cantools refuses it: it would not fit or would overlap the CRC/counter), which is
    why ``is_integer``'s ``scale == 1`` test only matters past 2^53 (tools/mutate.py EQUIVALENT)."""
    import cantools

    from fjr_rt.protocol.codec import MessageCodec

    db = cantools.database.load_string(_WIDE_DBC, "dbc")
    for name, lo, hi in (("WIDE_U", 0, 2 ** 52 - 1), ("WIDE_S", -(2 ** 51), 2 ** 51 - 1)):
        msg = db.get_message_by_name(name)
        codec = MessageCodec(msg)
        (sig,) = codec.signals
        assert (sig.raw_min, sig.raw_max) == (lo, hi)
        for v, want in ((hi, hi), (hi - 1, hi - 1), (lo, lo), (lo + 1, lo + 1), (hi // 3, hi // 3),
                        (hi + 1, hi), (2 ** 64 + 5, hi), (lo - 1, lo), (-(2 ** 70), lo), (float(hi), hi)):
            frame = codec.encode(v, 7)
            ref = msg.encode({"crc": frame[0], "counter": 7, "big": want}, strict=False)
            assert frame == ref, (name, v)
            err, n, (got,) = codec.decode(frame)
            assert (err, n) == (0, 7) and type(got) is int and got == want, (name, v, got)
            assert msg.decode(frame)["big"] == want
        bad = _WIDE_DBC.replace("12|52@1+ (1,0) [0|4503599627370495]", "12|53@1+ (1,0) [0|9007199254740991]")
        with pytest.raises(cantools.database.errors.UnsupportedDatabaseFormatError, match="does not fit"):
            cantools.database.load_string(bad, "dbc")
