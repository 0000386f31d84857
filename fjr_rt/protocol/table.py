"""Markdown table of every frame and signal, generated from the DBC.

``python -m fjr_rt.protocol.table [DBC]`` prints it (for the README).
"""

from __future__ import annotations

import math
import sys
from decimal import Decimal

from .codec import build_codecs
from .endpoint import load_database


def _num(x: float) -> str:
    x = float(x)
    if x.is_integer():
        return str(int(x))
    text = format(Decimal(x), "f").rstrip("0")
    return text if len(text) <= 12 else f"{x:.10g}"


def _res(scale: float) -> str:
    if scale == 1:
        return "1"
    m, e = math.frexp(scale)
    if m == 0.5:
        return f"2^{e - 1} (≈{scale:.4g})"
    return f"{scale:g}"


def _runs(mask: int) -> list[tuple[int, int]]:
    """(start, length) of each run of set bits of a 64-bit mask."""
    runs, b = [], 0
    while b < 64:
        if mask >> b & 1:
            start = b
            while b < 64 and mask >> b & 1:
                b += 1
            runs.append((start, b - start))
        else:
            b += 1
    return runs


def markdown_table(db=None) -> str:
    db = load_database() if db is None else db
    codecs = build_codecs(db)
    lines = [
        "| ID | frame | sender | DataID | signal | start bit | length | signed | scale "
        "(= resolution) | unit | range | values |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        codec = codecs[msg.name]
        for i, s in enumerate(codec.all_signals):
            head = (f"0x{msg.frame_id:03X}", msg.name, ",".join(msg.senders),
                    f"0x{codec.data_id:04X}") if i == 0 else ("", "", "", "")
            values = ", ".join(f"{k} {v}" for k, v in sorted(s.choices.items())) if s.choices else ""
            lines.append(
                "| " + " | ".join(head) + f" | {s.name} | {s.start} | {s.length} | "
                f"{'yes' if s.signed else 'no'} | {_res(s.scale)} | {s.unit} | "
                f"[{_num(s.minimum)}, {_num(s.maximum)}] | {values} |"
            )
        for start, length in _runs(codec.reserved_mask):
            lines.append(f"| | | | | *reserved (0)* | {start} | {length} | | | | | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    db = load_database(argv[0]) if argv else None
    print(markdown_table(db))


if __name__ == "__main__":
    main()
