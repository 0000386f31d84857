"""Documented ranges = enforced ranges: every numeric setting in configs/default.yaml,
configs/tuning.yaml and configs/compare.yaml carries ``range [a, b]`` beside its value, that
text is exactly the range the one validator (fjr_rt.validate) enforces, every numeric field of
every settings dataclass has a range, and a value just outside each range is refused with one
line naming the key and the range."""
from __future__ import annotations

import dataclasses
import math
import re
import typing

import pytest

from fjr_rt.compare import CompareSection, parse_settings
from fjr_rt.config import Config, ConfigError, config_from_mapping
from fjr_rt.runtime.options import RuntimeOptions, runtime_options
from fjr_rt.tuning.study import TuningSettings, parse_tuning
from fjr_rt.validate import RANGES, Range, numeric_fields

ROOTS = {"plant": Config, "controller": Config, "simulation": Config, "bus": RuntimeOptions,
         "tuning": TuningSettings, "compare": CompareSection}
FILES = ("default.yaml", "tuning.yaml", "compare.yaml")
LINE = re.compile(r"^(\s*)([A-Za-z_][A-Za-z_0-9]*):\s*([^#]*?)\s*(?:#\s*(.*))?$")
RANGE_TEXT = re.compile(r"range ([\[(][^\])]*[\])])")


def documented(path):
    """(key path, value text, range text or None) of every key line of a config file."""
    stack: list[tuple[int, str]] = []
    for line in path.read_text().splitlines():
        m = LINE.match(line)
        if not m or line.lstrip().startswith("#"):
            continue
        indent, key, value, comment = len(m.group(1)), m.group(2), m.group(3), m.group(4) or ""
        while stack and stack[-1][0] >= indent:
            stack.pop()
        keys = [k for _, k in stack] + [key]
        stack.append((indent, key))
        r = RANGE_TEXT.search(comment)
        yield ".".join(keys), value, r.group(1) if r else None


def field_of(keys: list[str]):
    """(dataclass, field) a key path names, or None for free-form parts (bounds, controllers)."""
    cls = ROOTS[keys[0]]
    rest = keys if cls is Config else keys[1:]
    for i, key in enumerate(rest):
        hints = typing.get_type_hints(cls)
        if key not in hints:
            return None
        tp = hints[key]
        if i == len(rest) - 1:
            return cls, key
        if not dataclasses.is_dataclass(tp):
            return None
        cls = tp
    return None


def _is_number_text(v: str) -> bool:
    return bool(re.match(r"^\[?[-+0-9.e, ]+\]?$", v)) and any(ch.isdigit() for ch in v)


@pytest.mark.parametrize("name", FILES)
def test_each_numeric_value_documents_the_enforced_range(repo_root, name):
    from fjr_rt.tuning.study import GAIN_BOX_RANGE

    seen = 0
    for key, value, text in documented(repo_root / "configs" / name):
        if key == "tuning.bounds":  # each end of the search box (a free-form mapping)
            assert text == GAIN_BOX_RANGE
            continue
        target = field_of(key.split("."))
        if target is None:
            continue
        enforced = RANGES.get(target)
        if _is_number_text(value) or value == "null" and enforced is not None:
            assert text is not None, f"{name}: {key} has no 'range [a, b]' beside its value"
        if text is not None:
            assert enforced is not None, f"{name}: {key} documents {text} but nothing enforces it"
            assert Range.parse(text) == Range.parse(enforced.text), (key, text, enforced.text)
            seen += 1
    assert seen >= 9


def test_every_numeric_field_has_a_range():
    missing = [f"{c.__name__}.{n}" for root in set(ROOTS.values()) for c, n in numeric_fields(root)
               if (c, n) not in RANGES]
    assert missing == []


def _load(section: str, mapping: dict):
    if section == "bus":
        return runtime_options(config_from_mapping({"bus": mapping}))
    if section == "tuning":
        return parse_tuning(mapping)
    if section == "compare":
        import yaml
        from fjr_rt.config import CONFIG_DIR, deep_merge

        base = yaml.safe_load((CONFIG_DIR / "compare.yaml").read_text())["compare"]
        return parse_settings(deep_merge(base, mapping))
    return config_from_mapping({section: mapping})


def _outside(rng: Range, integer: bool):
    out = []
    if math.isfinite(rng.hi):
        out.append(rng.hi * 10 + 10 if not rng.hi_open else rng.hi)
    out.append(rng.lo if rng.lo_open else (rng.lo - 1 if integer else rng.lo - abs(rng.lo) * 0.5 - 1e-3))
    return [int(v) if integer else float(v) for v in out]


def _cases():
    for name in FILES:
        from pathlib import Path

        for key, value, text in documented(Path(__file__).resolve().parent.parent / "configs" / name):
            target = field_of(key.split("."))
            if text is None or target is None or not _is_number_text(value):
                continue
            yield pytest.param(key, value, text, id=key)


@pytest.mark.parametrize("key, value, text", list(_cases()))
def test_just_outside_the_range_is_one_line_naming_key_and_range(key, value, text):
    rng = Range.parse(text)
    integer = re.fullmatch(r"-?\d+", value.strip()) is not None
    keys = key.split(".")
    for bad in _outside(rng, integer):
        v: object = bad
        if value.strip().startswith("["):
            v = [bad, bad]
        mapping: dict = v  # type: ignore[assignment]
        for k in reversed(keys[1:]):
            mapping = {k: mapping}
        with pytest.raises(ConfigError) as info:
            _load(keys[0], mapping)  # type: ignore[arg-type]
        msg = str(info.value)
        assert "\n" not in msg and key in msg and text in msg, msg
