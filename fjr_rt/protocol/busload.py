"""CAN bus budget: worst-case bus load of a periodic frame set.

Frame length of a classic CAN data frame with an 11-bit identifier and DLC
``n`` data bytes, in bits, with worst-case bit stuffing (Davis, Burns,
Bril, Lukkien, "Controller Area Network (CAN) schedulability analysis:
Refuted, revisited and revised", Real-Time Systems 35(3), 2007, eq. (2)
with g = 34)::

    C(n) = 47 + 8 n + floor((34 + 8 n - 1) / 4)

* 47 = fixed overhead: SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4,
  CRC 15, CRC delimiter 1, ACK slot 1, ACK delimiter 1, EOF 7 and the 3-bit
  inter-frame space;
* 34 + 8 n = the bits exposed to stuffing (SOF through the CRC sequence);
* floor((34 + 8 n - 1) / 4) = the worst-case number of stuff bits (after
  the first 5 equal bits, one stuff bit per 4 further bits).

For n = 8: 111 bits unstuffed, 135 bits worst case (135 us at 1 Mbit/s).
Bus load of a set = sum(C(n_i) * frames_per_period_i) / (bitrate * period).

CAN FD (authenticated frames, :mod:`fjr_rt.protocol.secoc`), ISO 11898-1:2015 FD base
frame with bit-rate switch, worst case: at the nominal rate SOF 1, ID 11, RRS, IDE,
FDF, res, BRS (17 bits, 4 dynamic stuff bits), CRC delimiter, ACK 2, EOF 7, IFS 3;
at the data rate ESI 1, DLC 4, 8 n data bits, ceil((5 + 8 n) / 4) dynamic stuff bits,
stuff count 4, CRC 17 (n <= 16) or 21, and the fixed stuff bits (one per 4 bits of
stuff count + CRC, rounded up). A 16-byte frame: 34 nominal + 194 data-phase bits.

Run ``python -m fjr_rt.protocol.busload [--bitrate B] [--period S] [--data-bitrate D]``
for the tables of the configured frame sets, classic and authenticated.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable, Sequence

from .dbc_gen import HEARTBEAT_SET, LOCKSTEP_SET, REALTIME_SET

DEFAULT_BITRATE = 1_000_000
DEFAULT_PERIOD = 1e-3
BUDGET = 0.60
HEARTBEAT_PERIOD = 0.1  # nominal GenMsgCycleTime of the heartbeats in the DBC


def frame_bits(dlc: int = 8, stuffing: bool = True) -> int:
    """Bits on the wire of one classic 11-bit-ID data frame incl. 3-bit IFS.

    ``47 + 8*dlc + floor((34 + 8*dlc - 1)/4)`` with worst-case stuffing,
    ``47 + 8*dlc`` without.
    """
    if not 0 <= dlc <= 8:
        raise ValueError("classic CAN DLC is 0..8")
    bits = 47 + 8 * dlc
    if stuffing:
        bits += (34 + 8 * dlc - 1) // 4
    return bits


def fd_frame_bits(nbytes: int) -> tuple[int, int]:
    """(bits at the nominal rate, bits at the data rate) of one CAN FD base frame with
    bit-rate switch and ``nbytes`` data bytes, worst-case stuffing, 3-bit IFS included."""
    if nbytes not in (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64):
        raise ValueError("CAN FD data length must be 0..8, 12, 16, 20, 24, 32, 48 or 64")
    crc = 17 if nbytes <= 16 else 21
    nominal = 17 + 4 + 1 + 2 + 7 + 3
    data = 1 + 4 + 8 * nbytes + math.ceil((5 + 8 * nbytes) / 4) + 4 + crc + math.ceil((4 + crc) / 4)
    return nominal, data


def fd_frame_time(nbytes: int, bitrate: float = DEFAULT_BITRATE,
                  data_bitrate: float = 5_000_000) -> float:
    """Seconds on the wire of one CAN FD frame (worst case), see :func:`fd_frame_bits`."""
    nominal, data = fd_frame_bits(nbytes)
    return nominal / bitrate + data / data_bitrate


def auth_table(period: float = DEFAULT_PERIOD, bitrate: float = DEFAULT_BITRATE,
               data_bitrates: Sequence[float] = (2_000_000, 5_000_000), budget: float = BUDGET) -> str:
    """Bus load of the two ways to authenticate every frame (README, Security)."""
    from .secoc import FRAME_BYTES

    fd_nom, fd_dat = fd_frame_bits(FRAME_BYTES)
    rows = [
        f"Authenticated frame sets at {bitrate / 1e6:g} Mbit/s arbitration, control period "
        f"{period * 1e3:g} ms, worst-case stuffing (budget {budget:.0%}); CAN FD {FRAME_BYTES}-byte "
        f"frame = {fd_nom} bits nominal + {fd_dat} bits at the data rate",
        "",
        "| frame set | framing | frames / period | time on the bus / period | load | + heartbeats "
        "| fastest period within budget |",
        "|---|---|---|---|---|---|---|",
    ]
    hb_rate = len(HEARTBEAT_SET) / HEARTBEAT_PERIOD
    for label, names in frame_sets().items():
        n = len(names)
        options = []
        for dr in data_bitrates:
            options.append((f"CAN FD {FRAME_BYTES} B, data {dr / 1e6:g} Mbit/s", n,
                            fd_frame_time(FRAME_BYTES, bitrate, dr), fd_frame_time(FRAME_BYTES, bitrate, dr)))
        t1 = (fd_nom + fd_dat) / bitrate
        options.append((f"CAN FD {FRAME_BYTES} B, no bit-rate switch", n, t1, t1))
        senders = 2  # controller, emulator: one authenticator frame each per period
        options.append(("classic 8 B + one 8-byte authenticator frame per sender", n + senders,
                        frame_bits(8) / bitrate, frame_bits(8) / bitrate))
        for framing, count, t_frame, t_hb in options:
            busy = count * t_frame
            load = busy / period
            with_hb = load + hb_rate * t_hb
            fastest = math.ceil(round(busy / budget / 1e-6, 9)) * 1e-6
            ok = "ok" if load <= budget else "over budget"
            rows.append(f"| {label} | {framing} | {count} | {busy * 1e6:.1f} us | {load:.1%} ({ok}) "
                        f"| {with_hb:.1%} | {fastest * 1e6:.0f} us |")
    return "\n".join(rows)


def bus_load(frames: Iterable[int | tuple[int, float]], period: float = DEFAULT_PERIOD,
             bitrate: float = DEFAULT_BITRATE, stuffing: bool = True) -> float:
    """Bus load (fraction of the bit time) of a frame set sent every ``period``.

    ``frames``: DLCs of the frames sent once per ``period``, or ``(dlc,
    own_period)`` pairs for frames with a period of their own (e.g.
    heartbeats). Worst-case bit stuffing unless ``stuffing=False``.
    """
    bits_per_second = 0.0
    for f in frames:
        dlc, own = (f, period) if isinstance(f, int) else f
        bits_per_second += frame_bits(dlc, stuffing) / own
    return bits_per_second / bitrate


def fastest_period(frames: Sequence[int], bitrate: float = DEFAULT_BITRATE,
                   budget: float = BUDGET, stuffing: bool = True,
                   resolution: float = 1e-6) -> float:
    """Shortest period (rounded up to ``resolution`` s) keeping the load <= ``budget``."""
    bits = sum(frame_bits(d, stuffing) for d in frames)
    steps = math.ceil(round(bits / (bitrate * budget) / resolution, 9))
    return steps * resolution


def frame_sets(db=None) -> dict[str, tuple[str, ...]]:
    """The configured frame sets (message names) sent every control period."""
    return {"real-time": REALTIME_SET, "lock-step": LOCKSTEP_SET}


def _dlcs(names: Iterable[str], db=None) -> list[int]:
    if db is None:
        from .endpoint import load_database
        db = load_database()
    return [db.get_message_by_name(n).length for n in names]


def table(period: float = DEFAULT_PERIOD, bitrate: float = DEFAULT_BITRATE,
          budget: float = BUDGET, db=None) -> str:
    """Markdown table of the bus load of each frame set, with and without heartbeats."""
    rows = [
        f"Bus load at {bitrate / 1e6:g} Mbit/s, control period {period * 1e3:g} ms "
        f"(classic CAN, 11-bit IDs, worst-case stuffing: {frame_bits(8)} bits per 8-byte frame; "
        f"budget {budget:.0%})",
        "",
        "| frame set | frames / period | bits / period (worst case) | load (worst case) "
        "| load (no stuffing) | + heartbeats | fastest period within budget |",
        "|---|---|---|---|---|---|---|",
    ]
    hb = [(d, HEARTBEAT_PERIOD) for d in _dlcs(HEARTBEAT_SET, db)]
    for label, names in frame_sets(db).items():
        dlcs = _dlcs(names, db)
        load = bus_load(dlcs, period, bitrate)
        plain = bus_load(dlcs, period, bitrate, stuffing=False)
        with_hb = bus_load([*dlcs, *hb], period, bitrate)
        fastest = fastest_period(dlcs, bitrate, budget)
        ok = "ok" if load <= budget else "over budget"
        rows.append(
            f"| {label}: {' + '.join(names)} | {len(dlcs)} | {sum(frame_bits(d) for d in dlcs)} "
            f"| {load:.1%} ({ok}) | {plain:.1%} | {with_hb:.1%} | {fastest * 1e6:.0f} us |"
        )
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bitrate", type=float, default=DEFAULT_BITRATE, help="bit/s (default 1e6)")
    ap.add_argument("--period", type=float, default=DEFAULT_PERIOD,
                    help="control period in s (default 1e-3)")
    ap.add_argument("--budget", type=float, default=BUDGET, help="load budget (default 0.6)")
    ap.add_argument("--data-bitrate", type=float, action="append",
                    help="CAN FD data-phase bit/s for the authenticated table (repeatable; "
                         "default 2e6 and 5e6)")
    args = ap.parse_args(argv)
    print(table(args.period, args.bitrate, args.budget))
    print()
    print(auth_table(args.period, args.bitrate, args.data_bitrate or (2_000_000, 5_000_000), args.budget))


if __name__ == "__main__":
    main()
