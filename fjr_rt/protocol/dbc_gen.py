"""Generate the project's CAN database (``fjr_rt/data/fjr.dbc``).

The DBC is the single definition of the wire protocol; this module is the single
definition of the DBC. Scaling and ranges of every measured or commanded signal
come from :mod:`plant_emulator.sensors`, so the bus carries exactly the numbers
the offline simulation produces with :func:`plant_emulator.sensors.quantize`.

Regenerate the shipped file with::

    python -m fjr_rt.protocol.dbc_gen > fjr_rt/data/fjr.dbc
    python -m fjr_rt.protocol.dbc_gen --fd > fjr_rt/data/fjr_fd.dbc   # authenticated (CAN FD)

(a test checks that the shipped file equals :func:`generate_dbc`).

Layout rules common to every frame (classic CAN, 11-bit ID, DLC 8, Intel order):

* byte 0 (bits 0..7): ``crc``, CRC-8 of AUTOSAR E2E profile 11 style
  (see :mod:`fjr_rt.protocol.e2e`);
* bits 8..11 (low nibble of byte 1): ``counter``, 4-bit rolling counter 0..14
  (15 is reserved and always rejected);
* bits 12..63: payload; bits not covered by a signal are reserved, sent as 0
  and a frame with a non-zero reserved bit is rejected.

Session binding (:mod:`fjr_rt.protocol.session`): every message but the heartbeats
is protected for one controller/emulator session once the pair is bound; its CRC is
then seeded with both session nonces instead of the data ID alone.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from decimal import Decimal

from plant_emulator import sensors
from plant_emulator.sensors import SignalResolution

PROTOCOL_VERSION = 2

NODE_CONTROLLER = "CONTROLLER"
NODE_EMULATOR = "EMULATOR"
#: CANopen-flavoured node IDs (the low bits of the node's own frame IDs).
NODE_IDS = {NODE_CONTROLLER: 1, NODE_EMULATOR: 2}

# Message names (public constants, re-exported by fjr_rt.protocol).
SYNC = "SYNC"
EMCY_CONTROLLER = "EMCY_CONTROLLER"
EMCY_EMULATOR = "EMCY_EMULATOR"
CMD = "CMD"
FB_ENC1 = "FB_ENC1"
FB_ENC2 = "FB_ENC2"
FB_DRIVE = "FB_DRIVE"
HEARTBEAT_CONTROLLER = "HEARTBEAT_CONTROLLER"
HEARTBEAT_EMULATOR = "HEARTBEAT_EMULATOR"

#: Name of the E2E signals present in every message.
CRC_SIGNAL = "crc"
COUNTER_SIGNAL = "counter"

#: Width of CMD.cmd_seq and FB_DRIVE.cmd_seq_echo: sequence numbers run modulo SEQ_MOD;
#: NO_SEQ (the top value) is the echo before any command was applied and the cmd_seq of the
#: safe-stop commands.
CMD_SEQ_BITS = 14
SEQ_MOD = 1 << CMD_SEQ_BITS
NO_SEQ = SEQ_MOD - 1
#: Width of the heartbeats' peer_nonce_lo (low bits of the peer's session nonce).
PEER_NONCE_LO_BITS = 12

#: Data ID of a message = DATA_ID_BASE | CAN ID (unique because CAN IDs are).
DATA_ID_BASE = 0xF000

EMCY_REASONS = {
    0: "none",
    1: "feedback_timeout",
    2: "command_timeout",
    3: "startup_timeout",
    4: "peer_restarted",
    5: "bus_error",
    6: "shutdown",
    7: "invalid_data",
    8: "envelope_exceeded",
    9: "deadline_overrun",
    10: "internal_error",
    11: "drive_owned",
    12: "session_lost",
}
NODE_STATES = {0: "boot", 1: "pre_operational", 2: "operational", 3: "fault", 4: "stopping"}
RUN_MODES = {0: "unknown", 1: "lockstep", 2: "realtime"}


@dataclass(frozen=True)
class SignalDef:
    name: str
    start: int
    length: int
    signed: bool = False
    scale: float = 1
    offset: float = 0
    minimum: float | None = None  # default: full raw range
    maximum: float | None = None
    unit: str = ""
    comment: str = ""
    choices: dict[int, str] | None = None

    def range(self) -> tuple[float, float]:
        lo: float
        hi: float
        if self.signed:
            lo, hi = -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        else:
            lo, hi = 0, (1 << self.length) - 1
        lo = lo * self.scale + self.offset if self.minimum is None else self.minimum
        hi = hi * self.scale + self.offset if self.maximum is None else self.maximum
        return lo, hi


@dataclass(frozen=True)
class MessageDef:
    name: str
    frame_id: int
    sender: str
    receivers: tuple[str, ...]
    signals: tuple[SignalDef, ...]
    comment: str
    cycle_time_ms: int = 0  # 0: event-driven
    length: int = 8
    data_id: int = field(default=-1)

    def __post_init__(self) -> None:
        if self.data_id < 0:
            object.__setattr__(self, "data_id", DATA_ID_BASE | self.frame_id)


def _quantized(name: str, start: int, res: SignalResolution, comment: str) -> SignalDef:
    """A signed fixed-point signal whose scale, width and range come from sensors.py."""
    return SignalDef(
        name=name,
        start=start,
        length=res.bits,
        signed=True,
        scale=res.scale,
        minimum=res.minimum,
        maximum=res.maximum,
        unit=res.unit,
        comment=f"{comment} Resolution {_dec(res.scale)} {res.unit} (2^{_log2(res.scale)}), "
        f"range [{_dec(res.minimum)}, {_dec(res.maximum)}] {res.unit}, "
        f"from plant_emulator.sensors.{res.name.upper()}.",
    )


def _log2(x: float) -> int:
    return math.frexp(x)[1] - 1


def _e2e_signals() -> tuple[SignalDef, SignalDef]:
    return (
        SignalDef(CRC_SIGNAL, 0, 8, comment="E2E CRC-8 (poly 0x1D, init 0, no final XOR) over "
                  "DataID low byte, DataID high byte, data bytes 1..7."),
        SignalDef(COUNTER_SIGNAL, 8, 4, minimum=0, maximum=14,
                  comment="E2E rolling counter 0..14 (15 reserved: always rejected)."),
    )


def _flag(name: str, start: int, comment: str) -> SignalDef:
    return SignalDef(name, start, 1, comment=comment)


def messages() -> tuple[MessageDef, ...]:
    """The frame set, in frame-ID order."""
    c, e = NODE_CONTROLLER, NODE_EMULATOR
    crc, ctr = _e2e_signals()
    V, TH, THM, IA = sensors.VOLTAGE, sensors.THETA, sensors.THETA_M, sensors.CURRENT

    def emcy(name: str, node: str, other: str) -> MessageDef:
        return MessageDef(
            name, 0x080 + NODE_IDS[node], node, (other,),
            (crc, ctr,
             SignalDef("reason", 12, 8, choices=EMCY_REASONS,
                       comment="Fault reason code (unknown codes are still emergencies)."),
             SignalDef("detail", 20, 32, comment="Reason-specific detail (e.g. cycle number)."),
             SignalDef("session_nonce_lo", 52, 12,
                       comment="Low 12 bits of the sender's session nonce.")),
            f"Emergency from the {node.lower()}: it has entered FAULT (event-driven).",
        )

    def heartbeat(name: str, node: str, other: str) -> MessageDef:
        return MessageDef(
            name, 0x700 + NODE_IDS[node], node, (other,),
            (crc, ctr,
             SignalDef("state", 12, 4, minimum=0, maximum=max(NODE_STATES), choices=NODE_STATES,
                       comment="Node state."),
             SignalDef("mode", 16, 2, minimum=0, maximum=max(RUN_MODES), choices=RUN_MODES,
                       comment="Timing mode the node runs in."),
             _flag("peer_valid", 18, "peer_nonce_lo names the session this node claims (controller) "
                   "or is bound to (emulator)."),
             SignalDef("session_nonce", 20, 32,
                       comment="Random per process start: this node's session nonce."),
             SignalDef("peer_nonce_lo", 52, PEER_NONCE_LO_BITS,
                       comment="Low 12 bits of the peer's session nonce (session binding).")),
            f"Heartbeat / boot-up of the {node.lower()} (first frame after start is state boot).",
            cycle_time_ms=100,
        )

    def enc(j: int) -> MessageDef:
        return MessageDef(
            f"FB_ENC{j}", 0x180 + j, e, (c,),
            (crc, ctr,
             _quantized(f"theta{j}", 12, TH, f"Joint {j} link-side encoder angle."),
             _quantized(f"theta_m{j}", 36, THM, f"Joint {j} rotor (motor-side) encoder angle.")),
            f"Joint {j} encoder feedback, every control period.",
            cycle_time_ms=1,
        )

    return (
        MessageDef(
            SYNC, 0x080, c, (e,),
            (crc, ctr, SignalDef("cycle", 12, 32, comment="Control-period number.")),
            "Lock-step SYNC: the emulator integrates exactly one period per SYNC.",
            cycle_time_ms=1,
        ),
        emcy(EMCY_CONTROLLER, c, e),
        emcy(EMCY_EMULATOR, e, c),
        enc(1),
        enc(2),
        MessageDef(
            FB_DRIVE, 0x183, e, (c,),
            (crc, ctr,
             _quantized("ia1", 12, IA, "Motor 1 armature current."),
             _quantized("ia2", 28, IA, "Motor 2 armature current."),
             _flag("enabled1", 44, "Drive 1 output stage enabled."),
             _flag("saturating1", 45, "Drive 1 voltage command saturated."),
             _flag("fault1", 46, "Drive 1 fault (voltage forced to 0, latched)."),
             _flag("enabled2", 47, "Drive 2 output stage enabled."),
             _flag("saturating2", 48, "Drive 2 voltage command saturated."),
             _flag("fault2", 49, "Drive 2 fault (voltage forced to 0, latched)."),
             SignalDef("cmd_seq_echo", 50, CMD_SEQ_BITS,
                       comment="cmd_seq of the last applied CMD (round trip, lock-step match).")),
            "Drive feedback (currents, status), every control period.",
            cycle_time_ms=1,
        ),
        MessageDef(
            CMD, 0x201, c, (e,),
            (crc, ctr,
             _quantized("u1", 12, V, "Motor 1 voltage command."),
             _quantized("u2", 28, V, "Motor 2 voltage command."),
             _flag("enable1", 44, "Enable drive 1 (0: output 0 V)."),
             _flag("enable2", 45, "Enable drive 2 (0: output 0 V)."),
             SignalDef("cmd_seq", 46, CMD_SEQ_BITS,
                       comment=f"Command sequence number (= cycle mod 2^{CMD_SEQ_BITS} in lock-step).")),
            "Motor voltage commands, every control period.",
            cycle_time_ms=1,
        ),
        heartbeat(HEARTBEAT_CONTROLLER, c, e),
        heartbeat(HEARTBEAT_EMULATOR, e, c),
    )


#: The frames sent every control period in each timing mode (for the bus budget).
REALTIME_SET = (CMD, FB_ENC1, FB_ENC2, FB_DRIVE)
LOCKSTEP_SET = (SYNC, CMD, FB_ENC1, FB_ENC2, FB_DRIVE)
HEARTBEAT_SET = (HEARTBEAT_CONTROLLER, HEARTBEAT_EMULATOR)
#: Messages protected for the bound session (everything but the heartbeats, which bind).
SESSION_SET = (SYNC, EMCY_CONTROLLER, EMCY_EMULATOR, FB_ENC1, FB_ENC2, FB_DRIVE, CMD)


def _dec(x: float) -> str:
    """Exact decimal text of a float (powers of two have finite expansions)."""
    if float(x).is_integer():
        return str(int(x))
    text = format(Decimal(float(x)), "f")
    return text.rstrip("0").rstrip(".") if "." in text else text


def _check(msgs: tuple[MessageDef, ...]) -> None:
    ids, data_ids, names = set(), set(), set()
    for m in msgs:
        assert m.frame_id < 0x800 and m.frame_id not in ids, m.name
        assert m.data_id not in data_ids and 0 <= m.data_id <= 0xFFFF, m.name
        assert m.name not in names
        ids.add(m.frame_id)
        data_ids.add(m.data_id)
        names.add(m.name)
        used = 0
        for s in m.signals:
            mask = ((1 << s.length) - 1) << s.start
            assert not used & mask and s.start + s.length <= 8 * m.length, (m.name, s.name)
            used |= mask
        assert m.signals[0].name == CRC_SIGNAL and m.signals[1].name == COUNTER_SIGNAL


def fd_messages() -> tuple[MessageDef, ...]:
    """The authenticated (CAN FD, 16-byte) variant: each frame is the classic 8-byte PDU
    followed by the SecOC trailer (:mod:`fjr_rt.protocol.secoc`)."""
    out = []
    for m in messages():
        trailer = (
            SignalDef("secoc_fv", 64, 24, comment="Low 24 bits of the sender's freshness value "
                      "(the receiver rebuilds the full value)."),
            SignalDef("secoc_mac", 88, 40, comment="Authenticator: keyed BLAKE2s-40 over the session "
                      "nonces, frame ID, bytes 0..7 and the full freshness value."),
        )
        out.append(MessageDef(m.name, m.frame_id, m.sender, m.receivers, m.signals + trailer,
                              m.comment, m.cycle_time_ms, 16, m.data_id))
    return tuple(out)


def generate_dbc(fd: bool = False) -> str:
    """Return the DBC text of the protocol (deterministic); ``fd``: the authenticated
    CAN FD variant (``fjr_rt/data/fjr_fd.dbc``)."""
    msgs = fd_messages() if fd else messages()
    _check(msgs)
    nodes = (NODE_CONTROLLER, NODE_EMULATOR)
    out: list[str] = [
        f'VERSION "fjr protocol {PROTOCOL_VERSION}"',
        "",
        "",
        "NS_ :",
        *("\t" + k for k in ("NS_DESC_", "CM_", "BA_DEF_", "BA_", "VAL_", "BA_DEF_DEF_")),
        "",
        "BS_:",
        "",
        "BU_: " + " ".join(nodes),
        "",
        "",
    ]
    for m in msgs:
        out.append(f"BO_ {m.frame_id} {m.name}: {m.length} {m.sender}")
        for s in m.signals:
            lo, hi = s.range()
            sign = "-" if s.signed else "+"
            out.append(
                f" SG_ {s.name} : {s.start}|{s.length}@1{sign} ({_dec(s.scale)},{_dec(s.offset)}) "
                f'[{_dec(lo)}|{_dec(hi)}] "{s.unit}" {",".join(m.receivers)}'
            )
        out.append("")
    out.append("")
    out.append('CM_ "fjr two-link flexible-joint robot HIL protocol. Generated by '
               'python -m fjr_rt.protocol.dbc_gen; do not edit.";')
    out.append(f'CM_ BU_ {NODE_CONTROLLER} "fjr-controller (node ID 1).";')
    out.append(f'CM_ BU_ {NODE_EMULATOR} "fjr-emulator (node ID 2).";')
    for m in msgs:
        out.append(f'CM_ BO_ {m.frame_id} "{m.comment}";')
        for s in m.signals:
            if s.comment:
                out.append(f'CM_ SG_ {m.frame_id} {s.name} "{s.comment}";')
    out += [
        'BA_DEF_  "BusType" STRING ;',
        'BA_DEF_  "DBName" STRING ;',
        'BA_DEF_  "ProtocolVersion" INT 0 255;',
        'BA_DEF_ BU_  "NodeID" INT 0 127;',
        'BA_DEF_ BO_  "DataID" INT 0 65535;',
        'BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;',
        *(['BA_DEF_ BO_  "VFrameFormat" ENUM  "StandardCAN","ExtendedCAN","reserved","reserved",'
           '"reserved","reserved","reserved","reserved","reserved","reserved","reserved",'
           '"reserved","reserved","reserved","StandardCAN_FD","ExtendedCAN_FD";'] if fd else []),
        'BA_DEF_DEF_  "BusType" "CAN";',
        'BA_DEF_DEF_  "DBName" "";',
        'BA_DEF_DEF_  "ProtocolVersion" 0;',
        'BA_DEF_DEF_  "NodeID" 0;',
        'BA_DEF_DEF_  "DataID" 0;',
        'BA_DEF_DEF_  "GenMsgCycleTime" 0;',
        *(['BA_DEF_DEF_  "VFrameFormat" "StandardCAN";'] if fd else []),
        'BA_ "BusType" "CAN FD";' if fd else 'BA_ "BusType" "CAN";',
        'BA_ "DBName" "fjr";',
        f'BA_ "ProtocolVersion" {PROTOCOL_VERSION};',
    ]
    for n in nodes:
        out.append(f'BA_ "NodeID" BU_ {n} {NODE_IDS[n]};')
    for m in msgs:
        out.append(f'BA_ "DataID" BO_ {m.frame_id} {m.data_id};')
        out.append(f'BA_ "GenMsgCycleTime" BO_ {m.frame_id} {m.cycle_time_ms};')
        if fd:
            out.append(f'BA_ "VFrameFormat" BO_ {m.frame_id} 14;')
    for m in msgs:
        for s in m.signals:
            if s.choices:
                pairs = " ".join(f'{k} "{v}"' for k, v in sorted(s.choices.items(), reverse=True))
                out.append(f"VAL_ {m.frame_id} {s.name} {pairs} ;")
    out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    """``python -m fjr_rt.protocol.dbc_gen [--fd]``: print the DBC (``--fd``: the CAN FD variant)."""
    args = sys.argv[1:] if argv is None else argv
    sys.stdout.write(generate_dbc(fd="--fd" in args))


if __name__ == "__main__":
    main()
