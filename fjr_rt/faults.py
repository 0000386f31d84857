"""Fault injection between a HIL process and its python-can bus (off by default).

``FaultInjectingBus(bus, parse_fault_spec("drop=0.05,dir=tx,seed=3"))`` wraps a real bus
and, with a seeded numpy Generator, drops, delays, duplicates, reorders or corrupts frames
at configured rates, per direction, and can go silent for an interval. From the command
line of fjr-controller / fjr-emulator: ``--fault SPEC`` (repeatable; the specs are joined
with commas).

Spec: comma-separated ``key=value``; a rate key without a prefix applies to the
direction(s) given by ``dir``, a prefixed key (``tx.drop=0.1``, ``rx.corrupt=0.01``) to that
direction only.

=============  =========================================================================
key            meaning
=============  =========================================================================
drop=P         drop a frame with probability P
dup=P          deliver a frame twice (back to back)
reorder=P      swap a frame with the next one in the same direction (a held frame is
               released anyway after ``hold_ms`` if no next frame comes)
delay=P        hold a frame for ``delay_ms`` then release it (later frames overtake it)
delay_ms=MS    hold time of ``delay`` (default 5 ms)
hold_ms=MS     longest wait of ``reorder`` for the next frame (default 20 ms)
corrupt=P      replace a frame by a corrupted copy (``bits`` random bits flipped)
extra=R        add R corrupted copies per frame on average (integer part always, the
               fraction with that probability), delivered right after the original
bits=K|rand    bits flipped per corrupted frame: K distinct random bits of the data
               (default 1), or ``rand``: a uniformly random non-zero error pattern
               (the "random corruption" of CRC residual-error figures)
dir=D          tx, rx or both (default): direction of the unprefixed rate keys
silence=S:L    both directions silent (nothing sent, everything received discarded) for
               L s starting S s after the first frame this process sends
seed=N         seed of the numpy Generator (default 0)
=============  =========================================================================

Per frame the faults are tried in this order: silence, drop, corrupt, extra, dup, delay,
reorder. On a bus that echoes a process's own frames (udp_multicast) the echoes pass
untouched and uncounted. ``stats()`` counts what was injected, per direction; the HIL
processes write it into their summary.json under ``faults``. Errors in the spec are one-line
:class:`~fjr_rt.config.ConfigError` naming the bad key.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from .config import ConfigError
from .runtime.busio import BusWrapper

RATE_KEYS = ("drop", "dup", "reorder", "delay", "corrupt", "extra")
DIRECTIONS = ("tx", "rx")
COUNT_KEYS = ("frames", "dropped", "corrupted", "extra_corrupted", "duplicated", "delayed",
              "reordered", "silenced")

monotonic = time.monotonic


@dataclass(frozen=True)
class DirectionFaults:
    drop: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    delay: float = 0.0
    corrupt: float = 0.0
    extra: float = 0.0

    @property
    def active(self) -> bool:
        return any(getattr(self, k) > 0 for k in RATE_KEYS)


@dataclass(frozen=True)
class FaultSpec:
    tx: DirectionFaults = field(default_factory=DirectionFaults)
    rx: DirectionFaults = field(default_factory=DirectionFaults)
    delay_ms: float = 5.0
    hold_ms: float = 20.0
    bits: int = 1  # 0 = uniformly random non-zero error pattern ("rand")
    silence: tuple[float, float] | None = None  # (start, length) s after the first tx frame
    seed: int = 0
    text: str = ""

    @property
    def active(self) -> bool:
        return self.tx.active or self.rx.active or self.silence is not None


def _number(key: str, value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise ConfigError(f"--fault {key}: not a number: {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"--fault {key}: must be finite, got {value!r}")
    return v


def parse_fault_spec(text: str) -> FaultSpec:
    """Parse ``key=value,...`` (see the module docstring); one-line ConfigError naming the key."""
    rates: dict[str, dict[str, float]] = {"": {}, "tx": {}, "rx": {}}
    opts: dict[str, Any] = {}
    direction = "both"
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        if "=" not in item:
            raise ConfigError(f"--fault {item}: expected key=value")
        key, value = (s.strip() for s in item.split("=", 1))
        prefix, _, name = key.rpartition(".")
        if prefix and prefix not in DIRECTIONS:
            raise ConfigError(f"--fault {key}: unknown direction prefix {prefix!r} (tx. or rx.)")
        if name in RATE_KEYS:
            v = _number(key, value)
            top = math.inf if name == "extra" else 1.0
            if not 0.0 <= v <= top:
                raise ConfigError(f"--fault {key}: must be in [0, {top:g}], got {value}")
            rates[prefix][name] = v
            continue
        if prefix:
            raise ConfigError(f"--fault {key}: only rate keys take a direction prefix")
        if name == "dir":
            if value not in ("tx", "rx", "both"):
                raise ConfigError(f"--fault dir: must be tx, rx or both, got {value!r}")
            direction = value
        elif name in ("delay_ms", "hold_ms"):
            v = _number(name, value)
            if v < 0:
                raise ConfigError(f"--fault {name}: must be >= 0, got {value}")
            opts[name] = v
        elif name == "bits":
            if value == "rand":
                opts["bits"] = 0
            else:
                try:
                    k = int(value)
                except ValueError:
                    raise ConfigError(f"--fault bits: must be an integer 1..64 or rand, got {value!r}") from None
                if not 1 <= k <= 64:
                    raise ConfigError(f"--fault bits: must be an integer 1..64 or rand, got {value!r}")
                opts["bits"] = k
        elif name == "silence":
            parts = value.split(":")
            if len(parts) != 2:
                raise ConfigError(f"--fault silence: expected START:LENGTH in s, got {value!r}")
            start, length = (_number("silence", p) for p in parts)
            if start < 0 or length <= 0:
                raise ConfigError(f"--fault silence: need START >= 0 and LENGTH > 0, got {value!r}")
            opts["silence"] = (start, length)
        elif name == "seed":
            try:
                opts["seed"] = int(value)
            except ValueError:
                raise ConfigError(f"--fault seed: must be an integer, got {value!r}") from None
            if opts["seed"] < 0:
                raise ConfigError(f"--fault seed: must be >= 0, got {value}")
        else:
            raise ConfigError(f"--fault {key}: unknown key (known: {', '.join(RATE_KEYS)}, dir, "
                              "delay_ms, hold_ms, bits, silence, seed)")
    per = {}
    for d in DIRECTIONS:
        base = rates[""] if direction in (d, "both") else {}
        per[d] = DirectionFaults(**{**base, **rates[d]})
    return FaultSpec(tx=per["tx"], rx=per["rx"], text=text, **opts)


class FaultInjectingBus(BusWrapper):
    """A python-can bus wrapping ``bus`` that injects the faults of ``spec``.

    Single-threaded use (as the HIL nodes do): held frames are released from inside
    ``send`` and ``recv``; ``recv`` never sleeps past the next release.
    """

    def __init__(self, bus: can.BusABC, spec: FaultSpec | str, **kwargs: Any) -> None:
        self.bus = bus
        self.spec = parse_fault_spec(spec) if isinstance(spec, str) else spec
        self.rng = np.random.default_rng(self.spec.seed)
        self.channel_info = f"faults({getattr(bus, 'channel_info', bus)})"
        self._can_protocol = getattr(bus, "_can_protocol", can.CanProtocol.CAN_20)
        from .runtime.node import echoes_own_frames

        self.echoes_own_frames = echoes_own_frames(bus)
        self.counts = {d: dict.fromkeys(COUNT_KEYS, 0) for d in DIRECTIONS}
        self.release_errors = 0
        self._tx_ids: set[int] = set()
        self._t0: float | None = None  # monotonic time of the first frame sent
        self._wall0: float | None = None
        self._seq = itertools.count()
        self._held: dict[str, list] = {"tx": [], "rx": []}  # heaps of (release, seq, msg)
        self._reorder: dict[str, tuple[float, can.Message] | None] = {"tx": None, "rx": None}
        self._ready: deque[can.Message] = deque()
        super().__init__(channel=self.channel_info, **kwargs)

    def _before_shutdown(self) -> None:
        # frames still held on the way out are sent (a late frame, not a lost one)
        for msg in self._pending_tx():
            try:
                self.bus.send(msg)
            except (can.CanError, OSError, ValueError):
                self.release_errors += 1

    # -- statistics ------------------------------------------------------------------
    def stats(self) -> dict:
        """What was injected, per direction, plus the silence window (wall-clock s)."""
        out: dict[str, Any] = {"spec": self.spec.text, "seed": self.spec.seed,
                               "bits": "rand" if self.spec.bits == 0 else self.spec.bits,
                               "tx": dict(self.counts["tx"]), "rx": dict(self.counts["rx"]),
                               "release_errors": self.release_errors}
        for d in DIRECTIONS:
            c = self.counts[d]
            c_total = sum(v for k, v in c.items() if k != "frames")
            out[d]["injected"] = c_total
        if self.spec.silence is not None:
            start, length = self.spec.silence
            out["silence"] = {"start_s": start, "length_s": length,
                              "start_wall": None if self._wall0 is None else self._wall0 + start,
                              "end_wall": None if self._wall0 is None else self._wall0 + start + length}
        return out

    fault_stats = stats

    # -- fault machinery ---------------------------------------------------------------
    def _silent(self, t: float) -> bool:
        s = self.spec.silence
        if s is None or self._t0 is None:
            return False
        dt = t - self._t0
        return s[0] <= dt < s[0] + s[1]

    def _corrupted(self, msg: can.Message) -> can.Message:
        data = bytearray(msg.data)
        n = len(data)
        if n == 0:
            return _copy(msg, bytes(data))
        if self.spec.bits == 0:  # uniformly random non-zero error pattern
            while True:
                mask = self.rng.integers(0, 256, size=n, dtype=np.uint8)
                if mask.any():
                    break
            for i in range(n):
                data[i] ^= int(mask[i])
        else:
            k = min(self.spec.bits, 8 * n)
            for b in self.rng.choice(8 * n, size=k, replace=False):
                data[int(b) >> 3] ^= 1 << (int(b) & 7)
        return _copy(msg, bytes(data))

    def _inject(self, d: str, msg: can.Message, t: float) -> list[can.Message]:
        """Apply direction ``d``'s faults to one frame; returns the frames to pass on now."""
        f = getattr(self.spec, d)
        c = self.counts[d]
        c["frames"] += 1
        if self._silent(t):
            c["silenced"] += 1
            return []
        if not f.active:
            return [msg]
        r = self.rng.random(6)  # one draw per fault kind and frame: reproducible streams
        if r[0] < f.drop:
            c["dropped"] += 1
            return []
        if r[1] < f.corrupt:
            msg = self._corrupted(msg)
            c["corrupted"] += 1
        out = [msg]
        if f.extra > 0:
            n = int(f.extra) + (1 if r[2] < f.extra - int(f.extra) else 0)
            for _ in range(n):
                out.append(self._corrupted(msg))
            c["extra_corrupted"] += n
        if r[3] < f.dup:
            out.insert(1, _copy(msg, msg.data))
            c["duplicated"] += 1
        if r[4] < f.delay:
            heapq.heappush(self._held[d], (t + self.spec.delay_ms * 1e-3, next(self._seq), out[0]))
            c["delayed"] += 1
            out = out[1:]
        if out and r[5] < f.reorder and self._reorder[d] is None:
            self._reorder[d] = (t + self.spec.hold_ms * 1e-3, out[0])
            c["reordered"] += 1
            return out[1:]
        held = self._reorder[d]
        if held is not None and out:  # the next frame overtakes the held one
            self._reorder[d] = None
            out = out[:1] + [held[1]] + out[1:]
        return out

    def _due(self, t: float) -> tuple[list[can.Message], list[can.Message]]:
        """Frames whose hold time is over: (tx, rx)."""
        due: dict[str, list[can.Message]] = {"tx": [], "rx": []}
        for d in DIRECTIONS:
            heap = self._held[d]
            while heap and heap[0][0] <= t:
                due[d].append(heapq.heappop(heap)[2])
            held = self._reorder[d]
            if held is not None and held[0] <= t:
                self._reorder[d] = None
                due[d].append(held[1])
        return due["tx"], due["rx"]

    def _next_release(self) -> float:
        t = math.inf
        for d in DIRECTIONS:
            if self._held[d]:
                t = min(t, self._held[d][0][0])
            held = self._reorder[d]
            if held is not None:
                t = min(t, held[0])
        return t

    def _pending_tx(self) -> list[can.Message]:
        msgs = [m for _, _, m in sorted(self._held["tx"])]
        if self._reorder["tx"] is not None:
            msgs.append(self._reorder["tx"][1])
        self._held["tx"].clear()
        self._reorder["tx"] = None
        return msgs

    def _service(self, t: float) -> None:
        tx, rx = self._due(t)
        for msg in tx:
            if self._silent(t):
                self.counts["tx"]["silenced"] += 1
                continue
            try:
                self.bus.send(msg)
            except (can.CanError, OSError, ValueError):
                self.release_errors += 1
        if rx:
            wall = time.time()
            for msg in rx:  # a held frame arrives when it is released
                msg.timestamp = wall
            self._ready.extend(rx)

    # -- bus API -----------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        t = monotonic()
        if self._t0 is None:
            self._t0, self._wall0 = t, time.time()
        self._tx_ids.add(msg.arbitration_id)
        self._service(t)
        for m in self._inject("tx", msg, t):
            self.bus.send(m, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        end = None if timeout is None else monotonic() + max(timeout, 0.0)
        first = True
        while True:
            t = monotonic()
            self._service(t)
            if self._ready:
                return self._ready.popleft()
            if not first and end is not None and t >= end:
                return None
            first = False
            wait = None if end is None else max(end - t, 0.0)
            nxt = self._next_release()
            if nxt < math.inf:
                wait = max(nxt - t, 0.0) if wait is None else min(wait, max(nxt - t, 0.0))
            msg = self.bus.recv(wait)
            if msg is None:
                continue
            if self.echoes_own_frames and msg.arbitration_id in self._tx_ids:
                self._ready.append(msg)  # our own frame looped back: not a fault target
                continue
            self._ready.extend(self._inject("rx", msg, monotonic()))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), False


def _copy(msg: can.Message, data: bytes | bytearray) -> can.Message:
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                       is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                       is_error_frame=msg.is_error_frame, channel=msg.channel, dlc=len(data),
                       data=bytes(data), is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                       error_state_indicator=msg.error_state_indicator, is_rx=msg.is_rx)
