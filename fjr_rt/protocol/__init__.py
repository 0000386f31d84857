"""The fjr CAN protocol: one DBC, E2E protection, fast codec.

Typical use (both processes)::

    from fjr_rt.protocol import CMD, FB_ENC1, Protocol, Receiver, load_database

    db = load_database()                  # packaged fjr_rt/data/fjr.dbc
    proto = Protocol(db)                  # encoders + per-message tx counters
    bus.send(proto.make_message(CMD, {"u1": 1.5, "u2": -2.0, "enable1": 1,
                                      "enable2": 1, "cmd_seq": 7}))
    send_cmd = proto.message_factory(CMD) # hot loop: positional, DBC order
    bus.send(send_cmd(1.5, -2.0, 1, 1, 7))

    rx = Receiver(proto, names=[FB_ENC1, FB_ENC2, FB_DRIVE, HEARTBEAT_EMULATOR,
                                EMCY_EMULATOR])
    name, values, status = rx.receive(msg)  # values only when fresh and valid
    rx.counts[FrameStatus.ERROR]

See ``docs/protocol.md`` for the frame table and the rules.
"""

from .codec import MessageCodec, build_codecs
from .dbc_gen import (
    CMD,
    EMCY_CONTROLLER,
    EMCY_EMULATOR,
    EMCY_REASONS,
    FB_DRIVE,
    FB_ENC1,
    FB_ENC2,
    HEARTBEAT_CONTROLLER,
    HEARTBEAT_EMULATOR,
    LOCKSTEP_SET,
    NO_SEQ,
    NODE_IDS,
    NODE_STATES,
    PEER_NONCE_LO_BITS,
    REALTIME_SET,
    RUN_MODES,
    SEQ_MOD,
    SYNC,
    generate_dbc,
)
from .dbc_gen import SESSION_SET
from .e2e import DEFAULT_MAX_DELTA_COUNTER, CounterChecker, FrameStatus, crc8, crc8_e2e
from .endpoint import Protocol, Receiver, default_dbc_path, load_database

#: Messages each process sends / subscribes to.
CONTROLLER_TX = (SYNC, CMD, HEARTBEAT_CONTROLLER, EMCY_CONTROLLER)
EMULATOR_TX = (FB_ENC1, FB_ENC2, FB_DRIVE, HEARTBEAT_EMULATOR, EMCY_EMULATOR)

__all__ = [
    "CMD", "CONTROLLER_TX", "CounterChecker", "DEFAULT_MAX_DELTA_COUNTER", "EMCY_CONTROLLER",
    "EMCY_EMULATOR", "EMCY_REASONS", "EMULATOR_TX", "FB_DRIVE", "FB_ENC1", "FB_ENC2",
    "FrameStatus", "HEARTBEAT_CONTROLLER", "HEARTBEAT_EMULATOR", "LOCKSTEP_SET", "MessageCodec",
    "NO_SEQ", "NODE_IDS", "NODE_STATES", "PEER_NONCE_LO_BITS", "Protocol", "REALTIME_SET",
    "RUN_MODES", "Receiver", "SEQ_MOD", "SESSION_SET", "SYNC",
    "build_codecs", "crc8", "crc8_e2e", "default_dbc_path", "generate_dbc", "load_database",
]
