"""SecOC-style authentication (fjr_rt.protocol.secoc) and session binding in the protocol
layer: the key file rules, seal/verify, freshness rebuild, replays, bursts."""

from __future__ import annotations

import hashlib
import os
import struct

import pytest

from fjr_rt.protocol import (
    CMD, FB_ENC1, HEARTBEAT_CONTROLLER, SESSION_SET, FrameStatus, Protocol, Receiver,
)
from fjr_rt.protocol.e2e import data_id_crc_seed, session_crc_seed
from fjr_rt.protocol.secoc import (
    FRAME_BYTES, MAC_BYTES, AuthKeyError, Authenticator, load_key, write_key,
)

KEY = bytes(range(32))
NC, NE = 0x11223344, 0x55667788


def _pair(window_failures: int = 10):
    proto = Protocol()
    hb = {proto.frame_id(HEARTBEAT_CONTROLLER): 20}
    tx, rx = Authenticator(KEY, hb, window_failures=window_failures), Authenticator(KEY, hb)
    tx.bind(NC, NE)
    rx.bind(NC, NE)
    return proto, tx, rx


# -- key files -------------------------------------------------------------------------------
def test_key_file_modes(tmp_path):
    p = write_key(tmp_path / "k")
    assert os.stat(p).st_mode & 0o777 == 0o600
    assert len(load_key(p)) == 32
    for mode in (0o640, 0o604, 0o620):
        os.chmod(p, mode)
        with pytest.raises(AuthKeyError, match="too open"):
            load_key(p)
    os.chmod(p, 0o600)
    with pytest.raises(FileExistsError):
        write_key(p)  # never overwrites a key
    short = tmp_path / "short"
    short.write_text("00" * 8)
    os.chmod(short, 0o600)
    with pytest.raises(AuthKeyError, match="too short"):
        load_key(short)
    with pytest.raises(AuthKeyError, match="cannot read"):
        load_key(tmp_path / "missing")


def test_config_error_names_the_file_never_the_key(tmp_path):
    from fjr_rt.config import ConfigError, load_config
    from fjr_rt.runtime.options import runtime_options

    p = write_key(tmp_path / "k")
    secret = p.read_text().strip()
    os.chmod(p, 0o644)
    ov = tmp_path / "o.yaml"
    ov.write_text(f"bus: {{auth_key_file: {str(p)!r}}}\n")
    with pytest.raises(ConfigError) as e:
        runtime_options(load_config(str(ov)))
    assert "bus.auth_key_file" in str(e.value) and str(p) in str(e.value)
    assert secret not in str(e.value)
    assert secret not in repr(Authenticator(bytes.fromhex(secret), {}))


# -- seal / verify -----------------------------------------------------------------------------
def test_seal_verify_and_the_mac_is_keyed_blake2s():
    proto, tx, rx = _pair()
    fid = proto.frame_id(CMD)
    pdu = proto.encode(CMD, {"u1": 1.0, "u2": -1.0, "enable1": 1, "enable2": 1, "cmd_seq": 3})
    frame = tx.seal(fid, pdu)
    assert len(frame) == FRAME_BYTES == 16 and frame[:8] == pdu
    ref = hashlib.blake2s(struct.pack("<4sIIH", b"fjr1", NC, NE, fid) + pdu + struct.pack("<Q", 0),
                          key=KEY, digest_size=MAC_BYTES).digest()
    assert frame[11:] == ref and frame[8:11] == b"\0\0\0"
    assert rx.verify(fid, frame) == pdu


def test_every_flipped_bit_fails():
    proto, tx, rx = _pair()
    fid = proto.frame_id(FB_ENC1)
    pdu = proto.encode(FB_ENC1, {"theta1": 0.5, "theta_m1": 0.25})
    frame = bytearray(tx.seal(fid, pdu))
    for i in range(8 * len(frame)):
        bad = bytearray(frame)
        bad[i // 8] ^= 1 << (i % 8)
        assert rx.verify(fid, bytes(bad)) is None, i
    assert rx.verify(fid + 1, bytes(frame)) is None  # the ID is in the MAC
    assert rx.verify(fid, bytes(frame)) == pdu
    assert rx.failures == 8 * len(frame) + 1


def test_replays_fail_same_and_earlier_session_and_losses_pass():
    proto, tx, rx = _pair()
    fid = proto.frame_id(CMD)
    frames = [tx.seal(fid, proto.encode(CMD, {"u1": 0.0, "u2": 0.0, "enable1": 1, "enable2": 1,
                                              "cmd_seq": k})) for k in range(20)]
    assert rx.verify(fid, frames[0]) is not None
    assert rx.verify(fid, frames[0]) is None  # the same frame again
    assert rx.verify(fid, frames[5]) is not None  # 4 lost: fine
    for old in frames[:6]:
        assert rx.verify(fid, old) is None  # older frames of this session
    # an earlier session's frames: another nonce pair in the MAC
    rx2 = Authenticator(KEY, {})
    rx2.bind(NC, NE + 1)
    assert all(rx2.verify(fid, f) is None for f in frames)
    other = Authenticator(b"\x01" * 32, {})
    other.bind(NC, NE)
    assert other.verify(fid, frames[6]) is None  # another key
    assert rx.verify(fid, frames[6]) is not None


def test_freshness_rebuilt_across_the_24_bit_wrap():
    proto, tx, rx = _pair()
    fid = proto.frame_id(CMD)
    pdu = bytes(8)
    tx._tx[fid] = (1 << 24) - 2  # just below the wrap of the low bits
    rx._rx[fid] = (1 << 24) - 3
    for _ in range(5):
        assert rx.verify(fid, tx.seal(fid, pdu)) == pdu
    assert rx._rx[fid] == (1 << 24) + 2


def test_heartbeat_freshness_per_sender_nonce():
    proto = Protocol()
    fid = proto.frame_id(HEARTBEAT_CONTROLLER)
    hb = {fid: 20}
    a, b, rx = Authenticator(KEY, hb), Authenticator(KEY, hb), Authenticator(KEY, hb)
    a._tx[fid] = 1000  # an older process with a long-running counter
    va = {"state": 2, "mode": 2, "session_nonce": 1, "peer_valid": 0, "peer_nonce_lo": 0}
    vb = dict(va, session_nonce=2)
    for _ in range(3):  # two senders on one ID interleaved: both verify
        assert rx.verify(fid, a.seal(fid, proto.encode(HEARTBEAT_CONTROLLER, va))) is not None
        assert rx.verify(fid, b.seal(fid, proto.encode(HEARTBEAT_CONTROLLER, vb))) is not None


def test_burst_reported_once_per_window():
    proto, tx, rx = _pair()
    rx.window_failures = 10
    for _ in range(9):
        rx.verify(1, b"x" * 16)
        assert rx.burst() == 0
    rx.verify(1, b"x" * 16)
    assert rx.burst() == 10 and rx.burst() == 0
    assert rx.verify(1, b"short") is None and rx.verify(1, None) is None  # never raises


# -- the Receiver: verify first; session binding ------------------------------------------------
def test_receiver_verifies_before_decoding_and_binding_gates_session_frames():
    proto, tx, rx_auth = _pair()
    rx = Receiver(proto, names=[CMD, HEARTBEAT_CONTROLLER], session_names=SESSION_SET, auth=rx_auth)
    fid = proto.frame_id(CMD)
    values = {"u1": 2.0, "u2": 0.0, "enable1": 1, "enable2": 1, "cmd_seq": 1}
    pdu = proto.encode(CMD, values)  # unbound CRC
    assert rx.receive_raw(fid, tx.seal(fid, pdu))[2] is FrameStatus.ERROR
    assert rx.error_counts["unbound"] == 1
    rx.bind(NC, NE)
    assert rx.receive_raw(fid, tx.seal(fid, pdu))[2] is FrameStatus.ERROR
    assert rx.error_counts["foreign_session"] == 1  # authentic, but not CRC'd for the session
    proto.bind(NC, NE)
    good = tx.seal(fid, proto.encode(CMD, values))
    name, vals, st = rx.receive_raw(fid, good)
    assert name == CMD and st is FrameStatus.OK and vals[0] == 2.0
    assert rx.receive_raw(fid, pdu)[2] is FrameStatus.ERROR  # classic, unauthenticated
    assert rx.receive_raw(fid, good)[2] is FrameStatus.ERROR  # replay
    assert rx.error_counts["auth"] == 2


def test_session_seed_never_equals_the_unbound_seed():
    proto = Protocol()
    for name in SESSION_SET:
        did = proto.codecs[name].data_id
        base = data_id_crc_seed(did)
        for k in range(3000):
            assert session_crc_seed(did, k * 7919, k * 104729 + 1) != base


def test_bound_encoder_rejected_by_unbound_and_other_sessions():
    a, b = Protocol(), Protocol()
    a.bind(NC, NE)
    b.bind(NC, NE + 1)
    v = {"u1": 1.0, "u2": 1.0, "enable1": 1, "enable2": 1, "cmd_seq": 0}
    frame = a.encode(CMD, v)
    rx_unbound_codec = Receiver(b, names=[CMD])
    assert rx_unbound_codec.receive_raw(a.frame_id(CMD), frame)[2] is FrameStatus.ERROR
    rx_same = Receiver(a, names=[CMD], session_names=SESSION_SET)
    rx_same.bind(NC, NE)
    assert rx_same.receive_raw(a.frame_id(CMD), frame)[0] == CMD


def test_keygen_cli(tmp_path, capsys):
    from fjr_rt.protocol.secoc import main

    assert main([str(tmp_path / "k")]) == 0
    assert len(load_key(tmp_path / "k")) == 32 and "0600" in capsys.readouterr().out
    assert main([str(tmp_path / "k")]) == 2  # never overwrites
