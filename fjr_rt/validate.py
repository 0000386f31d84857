"""The one strict validator of every settings dataclass (run configuration, ``bus:``,
``tuning:``, ``compare:``): mapping -> frozen dataclass, with types, finiteness, documented
ranges and choices checked, every problem one :class:`ConfigError` line naming the key path.

Ranges are registered per (dataclass, field) with :func:`limits` in interval notation, the
same text ``configs/*.yaml`` writes beside each value (``# s, (0, 1e5]``);
``tests/test_ranges.py`` checks that the files and this registry agree and that every
numeric field of every settings dataclass has a range.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass
from typing import Any
from collections.abc import Mapping

#: Memory budget of one run's preallocated arrays (trace, error and command records), bytes.
MEMORY_BUDGET = 1 << 30
#: Bytes recorded per control period by the offline trace (25 float64 columns); the largest
#: per-period record of any run, so the budget allows MAX_STEPS periods.
BYTES_PER_STEP = 25 * 8
MAX_STEPS = MEMORY_BUDGET // BYTES_PER_STEP  # 5 368 709 control periods
#: Work budget of one closed loop: control periods x RK4 substeps.
MAX_RK4_STEPS = 2_000_000_000


class ConfigError(ValueError):
    """A configuration problem; ``str()`` is one line naming the key path."""


def fail(path: str, problem: str) -> typing.NoReturn:
    raise ConfigError(f"{path}: {problem}")


# ---- ranges ------------------------------------------------------------------------------
_RANGE = re.compile(r"^\s*([\[(])\s*([^,\s]+)\s*,\s*([^\]\s)]+)\s*([\])])\s*$")


@dataclass(frozen=True)
class Range:
    """A closed/open interval of valid values; ``text`` is its interval notation."""

    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    text: str

    @classmethod
    def parse(cls, text: str) -> Range:
        m = _RANGE.match(text)
        if not m:
            raise ValueError(f"not an interval: {text!r}")
        lo_b, lo, hi, hi_b = m.groups()
        return cls(float(lo), float(hi), lo_b == "(", hi_b == ")", text.strip())

    def contains(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below

    def check(self, v: float, path: str) -> None:
        if not self.contains(v):
            fail(path, f"must be in {self.text}, got {v}")


#: (dataclass, field name) -> Range of each numeric value of the field (per element of a tuple)
RANGES: dict[tuple[type, str], Range] = {}
#: (dataclass, field name) -> allowed strings
CHOICES: dict[tuple[type, str], tuple[str, ...]] = {}


def limits(cls: type, **ranges: str) -> None:
    """Register the valid range of fields of ``cls``: ``limits(Foo, ts="(0, 1]")``."""
    names = {f.name for f in dataclasses.fields(cls)}
    for name, text in ranges.items():
        if name not in names:
            raise TypeError(f"{cls.__name__} has no field {name!r}")  # programming error
        RANGES[(cls, name)] = Range.parse(text)


def choices(cls: type, **options: tuple[str, ...]) -> None:
    """Register the allowed values of string fields of ``cls``."""
    for name, values in options.items():
        CHOICES[(cls, name)] = tuple(values)


def range_of(cls: type, name: str) -> Range | None:
    return RANGES.get((cls, name))


def check_number(value: Any, path: str, rng: str | Range, integer: bool = False) -> float:
    """One number (a flag or a free-form key) against ``rng``; returns it."""
    rng = Range.parse(rng) if isinstance(rng, str) else rng
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
        fail(path, f"expected {'an integer' if integer else 'a number'}, got {type(value).__name__} {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        fail(path, f"must be finite, got {value}")
    rng.check(value, path)
    return value


def check_run_length(duration: float, ts: float, path: str, substeps: int = 1) -> int:
    """Control periods of a run of ``duration`` s at period ``ts``, within the budgets."""
    steps = duration / ts
    if round(steps) < 1:
        fail(path, f"shorter than one control period ({ts:g} s), got {duration:g} s")
    if steps > MAX_STEPS:
        fail(path, f"{duration:g} s at controller.ts = {ts:g} s is {steps:.3g} control periods; the "
             f"memory budget ({MEMORY_BUDGET >> 20} MiB of records) allows at most {MAX_STEPS} "
             f"(duration <= {MAX_STEPS * ts:.6g} s)")
    if steps * substeps > MAX_RK4_STEPS:
        fail(path, f"{steps:.3g} control periods x {substeps} substeps exceeds the work budget of "
             f"{MAX_RK4_STEPS:.3g} RK4 steps per run")
    return int(round(steps))


# ---- mapping -> dataclass ------------------------------------------------------------------
def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(path, f"expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        fail(path, f"must be finite, got {value}")
    return float(value)


def convert(tp: Any, value: Any, path: str) -> Any:
    """``value`` as type ``tp`` (dataclass, float, int, bool, str, Path, tuples, dicts, unions)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            fail(path, f"expected a mapping, got {type(value).__name__}")
        return build(typing.cast(type, tp), value, path)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:  # Optional[X]
            try:
                return convert(options[0], value, path)
            except ConfigError as exc:
                msg = str(exc).split(": ", 1)[-1]
                if msg.startswith("expected"):
                    msg = msg.replace(", got", " or null, got", 1)
                fail(path, msg)
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return convert(option, value, path)
            except ConfigError as exc:
                errors.append(str(exc).split(": ", 1)[-1])
        if type(None) in args:
            errors.append("null")
        fail(path, " or ".join(errors))
    if tp is float:
        return _number(value, path)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(path, f"expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            fail(path, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            fail(path, f"expected a string, got {type(value).__name__} {value!r}")
        return value
    if origin is tuple:
        if args == (float, float):  # per joint: a scalar applies to both joints
            if isinstance(value, (list, tuple)):
                if len(value) != 2:
                    fail(path, f"expected one value or two (per joint), got {len(value)}")
                return tuple(_number(v, f"{path}[{i}]") for i, v in enumerate(value))
            v = _number(value, path)
            return (v, v)
        if len(args) == 2 and args[1] is Ellipsis:
            if not isinstance(value, (list, tuple)):
                fail(path, f"expected a list, got {type(value).__name__}")
            return tuple(convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, Mapping):
            fail(path, f"expected a mapping, got {type(value).__name__}")
        _key_tp, val_tp = args
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                fail(path, f"keys must be strings, got {k!r}")
            out[k] = convert(val_tp, v, f"{path}.{k}") if val_tp is not Any else v
        return out
    if tp is Any:
        return value
    raise TypeError(f"{path}: unsupported field type {tp}")  # programming error


def _numbers(value: Any):
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        yield value
    elif isinstance(value, (tuple, list)):
        for v in value:
            yield from _numbers(v)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _numbers(v)


def check_field(cls: type, key: str, value: Any, path: str) -> None:
    """Range and choice checks of one converted field value."""
    rng = RANGES.get((cls, key))
    if rng is not None and isinstance(value, dict):
        for k, v in value.items():
            check_field(cls, key, v, f"{path}.{k}")
        return
    if rng is not None:
        for v in _numbers(value):
            if not rng.contains(v):
                shown = list(value) if isinstance(value, tuple) else value
                fail(path, f"must be in {rng.text}, got {shown}")
    allowed = CHOICES.get((cls, key))
    if allowed is not None:
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if v not in allowed:
                fail(path, f"must be one of {', '.join(allowed)}, got {v!r}")


def build(cls: type, data: Mapping[str, Any], path: str = "", base: Any = None) -> Any:
    """Instantiate dataclass ``cls`` from ``data`` over its defaults (or over the instance
    ``base``), strictly."""
    if not isinstance(data, Mapping):
        fail(path or "top level", f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    kwargs = {}
    for key, value in data.items():
        key_path = f"{path}.{key}" if path else str(key)
        if key not in names:
            fail(key_path, f"unknown key (expected one of: {', '.join(sorted(names))})")
        converted = convert(hints[key], value, key_path)
        check_field(cls, key, converted, key_path)
        kwargs[key] = converted
    return dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)


def bounds_pair(value: Any, path: str, rng: str | Range | None = None) -> tuple[float, float]:
    """A search-box interval ``[low, high]`` with low < high (each end within ``rng``)."""
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        fail(path, f"expected [low, high], got {value!r}")
    lo = _number(value[0], f"{path}[0]")
    hi = _number(value[1], f"{path}[1]")
    if rng is not None:
        r = Range.parse(rng) if isinstance(rng, str) else rng
        r.check(lo, f"{path}[0]")
        r.check(hi, f"{path}[1]")
    if not lo < hi:
        fail(path, f"low must be < high, got [{lo:g}, {hi:g}]")
    return (lo, hi)


def numeric_fields(cls: type) -> list[tuple[type, str]]:
    """(dataclass, field) of every numeric field reachable from ``cls`` (for the range test)."""
    out: list[tuple[type, str]] = []
    seen: set[type] = set()

    def numeric(tp) -> bool:
        if tp in (int, float):
            return True
        return any(numeric(a) for a in typing.get_args(tp) if a is not Ellipsis)

    def walk(c: type) -> None:
        if c in seen:
            return
        seen.add(c)
        hints = typing.get_type_hints(c)
        for f in dataclasses.fields(c):
            tp = hints[f.name]
            nested = [a for a in (tp, *typing.get_args(tp)) if dataclasses.is_dataclass(a)]
            for n in nested:
                walk(typing.cast(type, n))
            if not nested and numeric(tp) and tp is not bool:
                out.append((c, f.name))

    walk(cls)
    return out
