"""The shipped DBC: generated from plant_emulator.sensors, loadable, usable by cantools' CLI."""

from __future__ import annotations

import importlib.resources
import subprocess
import sys
from pathlib import Path

import can
import pytest

from fjr_rt.protocol import (
    CMD, FB_DRIVE, FB_ENC1, FB_ENC2, HEARTBEAT_EMULATOR, SYNC, Protocol, default_dbc_path,
    generate_dbc, load_database,
)
from fjr_rt.protocol.table import markdown_table
from plant_emulator import sensors

REPO = Path(__file__).resolve().parents[1]


def test_shipped_dbc_equals_generator_output():
    shipped = (importlib.resources.files("fjr_rt") / "data" / "fjr.dbc").read_text("utf-8")
    assert shipped == generate_dbc(), (
        "fjr_rt/data/fjr.dbc is stale: run python -m fjr_rt.protocol.dbc_gen > fjr_rt/data/fjr.dbc")
    assert default_dbc_path().read_text("utf-8") == shipped


def test_generator_cli_prints_the_dbc(capsys):
    # in-process (a subprocess would pay numba's import for nothing)
    from fjr_rt.protocol.dbc_gen import main
    main()
    assert capsys.readouterr().out == generate_dbc()


@pytest.mark.parametrize("signal, res", [
    ("u1", sensors.VOLTAGE), ("u2", sensors.VOLTAGE),
    ("theta1", sensors.THETA), ("theta2", sensors.THETA),
    ("theta_m1", sensors.THETA_M), ("theta_m2", sensors.THETA_M),
    ("ia1", sensors.CURRENT), ("ia2", sensors.CURRENT),
])
def test_scaling_comes_from_sensors(signal, res):
    db = load_database()
    sig = next(s for m in db.messages for s in m.signals if s.name == signal)
    assert sig.scale == res.scale  # exact: power of two written as exact decimal
    assert sig.offset == 0
    assert sig.minimum == res.minimum and sig.maximum == res.maximum
    assert sig.length == res.bits and sig.is_signed
    assert sig.unit == res.unit


def test_operating_envelope_is_covered():
    assert sensors.THETA_M.minimum <= -1000 and sensors.THETA_M.maximum >= 1000
    assert sensors.CURRENT.minimum <= -40 and sensors.CURRENT.maximum >= 40
    assert sensors.VOLTAGE.minimum == -40 and sensors.VOLTAGE.maximum == 40


def test_database_layout():
    db = load_database()
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids == {"SYNC": 0x080, "EMCY_CONTROLLER": 0x081, "EMCY_EMULATOR": 0x082,
                   "FB_ENC1": 0x181, "FB_ENC2": 0x182, "FB_DRIVE": 0x183, "CMD": 0x201,
                   "HEARTBEAT_CONTROLLER": 0x701, "HEARTBEAT_EMULATOR": 0x702}
    data_ids = [m.dbc.attributes["DataID"].value for m in db.messages]
    assert len(set(data_ids)) == len(data_ids)
    for m in db.messages:
        assert m.length == 8 and not m.is_extended_frame
        sigs = {s.name: s for s in m.signals}
        assert (sigs["crc"].start, sigs["crc"].length) == (0, 8)
        assert (sigs["counter"].start, sigs["counter"].length) == (8, 4)
        assert all(s.byte_order == "little_endian" for s in m.signals)
    assert {n.name: n.dbc.attributes["NodeID"].value for n in db.nodes} == {
        "CONTROLLER": 1, "EMULATOR": 2}
    assert db.get_message_by_name("EMCY_EMULATOR").get_signal_by_name("reason").choices[1] \
        == "feedback_timeout"
    assert db.get_message_by_name("HEARTBEAT_EMULATOR").senders == ["EMULATOR"]


def test_load_database_from_path(tmp_path):
    p = tmp_path / "x.dbc"
    p.write_text(generate_dbc())
    assert [m.name for m in load_database(p).messages] == [m.name for m in load_database().messages]


def test_markdown_table_lists_every_signal(capsys):
    text = markdown_table()
    db = load_database()
    for m in db.messages:
        assert f"| 0x{m.frame_id:03X} | {m.name} |" in text
        for s in m.signals:
            assert f"| {s.name} | {s.start} | {s.length} |" in text
    assert "2^-16" in text and "[-40, 40]" in text
    from fjr_rt.protocol.table import main
    main([])
    assert capsys.readouterr().out.strip() == text.strip()


def test_candump_capture_decodes_with_cantools_cli(tmp_path):
    proto = Protocol()
    log = tmp_path / "capture.log"
    frames = [
        (SYNC, {"cycle": 7}),
        (CMD, {"u1": 1.5, "u2": -40.0, "enable1": 1, "enable2": 0, "cmd_seq": 7}),
        (FB_ENC1, {"theta1": 0.25, "theta_m1": -1000.0}),
        (FB_ENC2, {"theta2": -0.5, "theta_m2": 12.0}),
        (FB_DRIVE, {"ia1": 3.0, "ia2": -2.5, "enabled1": 1, "saturating1": 0, "fault1": 0,
                    "enabled2": 1, "saturating2": 1, "fault2": 0, "cmd_seq_echo": 7}),
        (HEARTBEAT_EMULATOR, {"state": 2, "mode": 1, "session_nonce": 0xDEADBEEF, "peer_valid": 1, "peer_nonce_lo": 0x123}),
    ]
    with can.Logger(str(log)) as writer:
        assert isinstance(writer, can.CanutilsLogWriter)
        for i, (name, values) in enumerate(frames):
            writer(proto.make_message(name, values, timestamp=100.0 + i * 1e-3, channel="vcan0"))
    text = log.read_text()
    assert text.count("#") == len(frames)
    res = subprocess.run([sys.executable, "-m", "cantools", "decode", str(default_dbc_path())],
                         input=text, capture_output=True, text=True, check=True, timeout=60)
    out = res.stdout
    for name, values in frames:
        assert f"{name}(" in out
        for sig in values:
            assert f"{sig}:" in out
    assert "u2: -40.0 V" in out
    assert "theta_m1: -1000.0 rad" in out
    assert "state: operational" in out  # value table
    assert "crc:" in out and "counter: 0" in out


def test_shipped_fd_dbc_equals_generator_and_decodes_authenticated_frames():
    """The CAN FD variant (authenticated framing): classic PDU + SecOC trailer, cantools reads it."""
    import cantools

    from fjr_rt.protocol.secoc import Authenticator

    shipped = (importlib.resources.files("fjr_rt") / "data" / "fjr_fd.dbc").read_text("utf-8")
    assert shipped == generate_dbc(fd=True), (
        "fjr_rt/data/fjr_fd.dbc is stale: run python -m fjr_rt.protocol.dbc_gen --fd > fjr_rt/data/fjr_fd.dbc")
    fd_db = cantools.database.load_string(shipped, database_format="dbc")
    proto = Protocol()
    auth = Authenticator(bytes(32), {})
    auth.bind(1, 2)
    for k in range(3):
        values = {"u1": 1.5, "u2": -2.0, "enable1": 1, "enable2": 1, "cmd_seq": k}
        pdu = proto.encode(CMD, values)
        frame = auth.seal(proto.frame_id(CMD), pdu)
        m = fd_db.get_message_by_name(CMD)
        assert m.is_fd and m.length == 16
        d = m.decode(frame)
        assert {s: d[s] for s in values} == values and d["secoc_fv"] == k
        assert d["secoc_mac"] == int.from_bytes(frame[11:], "little")
