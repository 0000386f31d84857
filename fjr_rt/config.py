"""Configuration: frozen dataclasses with defaults, built from strict YAML overlays.

Built-in defaults are the nominal plant and the paper's case-1 controller. A run's
configuration is the defaults overlaid, in order, by the case file
(``configs/cases/caseN.yaml``), ``--config FILE`` and ``--gains FILE``.

Validation is strict and reports one line naming the key path: unknown keys, wrong
types, NaN/Inf, duplicate keys, YAML tags (``!!python/object`` ...), and non-positive
physical parameters are all :class:`ConfigError`.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from plant_emulator.params import (
    Envelope, LinkParams, MotorParams, PlantParams, TorqueDisturbance, VoltagePulse,
    MOTOR_PARAMETERS, LINK_PARAMETERS,
)

from .kinds import KIND_NAMES

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


class ConfigError(ValueError):
    """A configuration problem; ``str()`` is one line naming the key path."""


@dataclass(frozen=True)
class Gains:
    """Outer-loop PID gains: theta_md = kp E + kd dE/dt + ki int E (rotor rad per link rad)."""

    kp: float = 20.0
    kd: float = 2.0
    ki: float = 10.0


@dataclass(frozen=True)
class ControllerConfig:
    """Controller of SYSTEM.md §3 and the comparison controllers (kind)."""

    kind: str = "afc"  # one of fjr_rt.kinds.KIND_NAMES
    ts: float = 0.001  # control period, s
    gains: Gains = field(default_factory=Gains)
    gamma1: float = 200.0  # adaptation gain
    kb_nominal: float = 0.26  # Kb used by the controller, V s/rad (never the true plant's)
    sigma: float = 0.5  # width of the Z membership function
    u_max: float = 40.0  # controller-side saturation, V
    derivative_cutoff_hz: float = 0.0  # low-pass on dE/dt, Hz (0 = raw difference)
    inner_derivative_cutoff_hz: float = 0.0  # low-pass on de/dt, Hz (0 = raw difference)
    inner_kp: float = 2.0  # cascade_pd: V per rotor rad
    inner_kd: float = 0.02  # cascade_pd: V s per rotor rad
    r_nominal: float = 1.26  # fbl: nominal armature resistance, ohm
    l_nominal: float = 0.001  # fbl: nominal inductance, H
    fbl_alpha: float = 50.0  # fbl: alpha of law (12), 1/s


@dataclass(frozen=True)
class TrajectoryConfig:
    """The desired link angles theta_d(t) = amplitude (1 - cos(pi t / half_period)), rad.

    YAML section ``simulation.trajectory`` (``simulation.reference`` is read as an old name)."""

    amplitude: tuple[float, float] = (1.0, 1.0)
    half_period: float = 20.0  # s


@dataclass(frozen=True)
class SimulationConfig:
    duration: float = 20.0  # s
    substeps: int = 2  # RK4 steps per control period
    quantize: bool = True  # sensor and command quantization (plant_emulator.sensors)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)


@dataclass(frozen=True)
class Config:
    """A complete run configuration."""

    plant: PlantParams = field(default_factory=PlantParams)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    #: free-form sections owned by other modules (validated there)
    extra: dict[str, Any] = field(default_factory=dict)


#: top-level sections owned by other modules; they validate their own contents
EXTRA_SECTIONS = ("tuning", "bus", "case", "compare")

#: (dataclass, field) -> check; values must be > 0 unless listed in NONNEGATIVE
POSITIVE = {
    (MotorParams, n) for n in MOTOR_PARAMETERS if n != "B"
} | {(LinkParams, n) for n in LINK_PARAMETERS} | {
    (PlantParams, "u_max"), (ControllerConfig, "ts"), (ControllerConfig, "gamma1"),
    (ControllerConfig, "kb_nominal"), (ControllerConfig, "sigma"), (ControllerConfig, "u_max"),
    (SimulationConfig, "duration"), (SimulationConfig, "substeps"), (TrajectoryConfig, "half_period"),
    (VoltagePulse, "period"), (Envelope, "theta_abs_max"), (Envelope, "theta_m_abs_max"),
    (Envelope, "current_abs_max"),
}
NONNEGATIVE = {(MotorParams, "B"), (VoltagePulse, "delay"), (VoltagePulse, "width"),
               (ControllerConfig, "derivative_cutoff_hz"), (ControllerConfig, "inner_derivative_cutoff_hz"),
               (Gains, "kp"), (Gains, "kd"), (Gains, "ki"), (ControllerConfig, "l_nominal"),
               (ControllerConfig, "r_nominal"), (ControllerConfig, "fbl_alpha")}
CHOICES = {(ControllerConfig, "kind"): KIND_NAMES}


# ---- YAML ----------------------------------------------------------------------------
class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys (and, being safe, every python/* tag)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise ConfigError(f"duplicate key {key!r} at line {key_node.start_mark.line + 1}")
        seen[key] = loader.construct_object(value_node, deep=deep)
    return seen


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
# YAML 1.2 floats: PyYAML (YAML 1.1) reads 1e-3 (no dot) as the *string* '1e-3'
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _check_duplicate_keys(node: yaml.Node, path: str = "") -> None:
    """Reject a key repeated in one mapping and any tag the safe loader cannot construct
    (``!!python/object`` ...), naming the full key path (before construction)."""
    if node.tag not in _StrictLoader.yaml_constructors:
        where = path or "top level"
        raise ConfigError(f"{where}: unsupported YAML tag {node.tag!r} at line {node.start_mark.line + 1}")
    if isinstance(node, yaml.MappingNode):
        seen = set()
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else "?"
            key_path = f"{path}.{key}" if path else str(key)
            if key in seen:
                raise ConfigError(f"{key_path}: duplicate key at line {key_node.start_mark.line + 1}")
            seen.add(key)
            _check_duplicate_keys(value_node, key_path)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _check_duplicate_keys(item, f"{path}[{i}]")


def read_yaml(path: str | Path) -> dict:
    """Read one YAML mapping strictly; every problem is a one-line ConfigError naming the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        root = yaml.compose(text, Loader=_StrictLoader)  # noqa: S506 (strict safe loader)
        if root is not None:
            _check_duplicate_keys(root)
        data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 (strict safe loader)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except yaml.constructor.ConstructorError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}: unsupported YAML tag{where}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML: {str(exc).splitlines()[0]}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


# ---- building dataclasses from mappings ------------------------------------------------
def _fail(path: str, problem: str) -> typing.NoReturn:
    raise ConfigError(f"{path}: {problem}")


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(path, f"expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        _fail(path, f"must be finite, got {value}")
    return float(value)


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            _fail(path, f"expected a mapping, got {type(value).__name__}")
        return build(tp, value, path)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in args:
            try:
                return _convert(option, value, path)
            except ConfigError as exc:
                errors.append(str(exc).split(": ", 1)[-1])
        _fail(path, " or ".join(errors))
    if tp is float:
        return _number(value, path)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(path, f"expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            _fail(path, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            _fail(path, f"expected a string, got {type(value).__name__} {value!r}")
        return value
    if origin is tuple:
        if args == (float, float):  # per joint: a scalar applies to both joints
            if isinstance(value, (list, tuple)):
                if len(value) != 2:
                    _fail(path, f"expected one value or two (per joint), got {len(value)}")
                return tuple(_number(v, f"{path}[{i}]") for i, v in enumerate(value))
            v = _number(value, path)
            return (v, v)
        if len(args) == 2 and args[1] is Ellipsis:
            if not isinstance(value, (list, tuple)):
                _fail(path, f"expected a list, got {type(value).__name__}")
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, Mapping):
            _fail(path, f"expected a mapping, got {type(value).__name__}")
        key_tp, val_tp = args
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                _fail(path, f"keys must be strings, got {k!r}")
            out[k] = _convert(val_tp, v, f"{path}.{k}") if val_tp is not Any else v
        return out
    if tp is Any:
        return value
    raise TypeError(f"{path}: unsupported field type {tp}")  # programming error


def build(cls: type, data: Mapping[str, Any], path: str = "") -> Any:
    """Instantiate dataclass ``cls`` from ``data`` over its defaults, strictly."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        key_path = f"{path}.{key}" if path else str(key)
        if key not in names:
            _fail(key_path, f"unknown key (expected one of: {', '.join(sorted(names))})")
        converted = _convert(hints[key], value, key_path)
        _check_value(cls, key, converted, key_path)
        kwargs[key] = converted
    return cls(**kwargs)


def _check_value(cls: type, key: str, value: Any, path: str) -> None:
    values = value if isinstance(value, tuple) else (value,)
    if (cls, key) in POSITIVE:
        for v in values:
            if v <= 0:
                _fail(path, f"must be > 0, got {value}")
    if (cls, key) in NONNEGATIVE:
        for v in values:
            if v < 0:
                _fail(path, f"must be >= 0, got {value}")
    if (cls, key) in CHOICES and value not in CHOICES[(cls, key)]:
        _fail(path, f"must be one of {', '.join(CHOICES[(cls, key)])}, got {value!r}")
    if cls is PlantParams and key == "scale":
        for name, factor in value.items():
            if name not in MOTOR_PARAMETERS + LINK_PARAMETERS:
                _fail(f"{path}.{name}", "unknown parameter (expected one of: "
                      f"{', '.join(MOTOR_PARAMETERS + LINK_PARAMETERS)})")
            if factor <= 0:
                _fail(f"{path}.{name}", f"must be > 0, got {factor}")
    if cls is PlantParams and key == "initial_state":
        if isinstance(value, str) and value not in ("zero", "equilibrium"):
            _fail(path, f"must be zero, equilibrium or 10 numbers, got {value!r}")
        if isinstance(value, tuple) and len(value) != 10:
            _fail(path, f"needs 10 state values, got {len(value)}")
    if cls is VoltagePulse and key == "width" and value > 1:
        _fail(path, f"is a fraction of the period, must be <= 1, got {value}")


# ---- overlays --------------------------------------------------------------------------
def deep_merge(base: dict, overlay: Mapping) -> dict:
    """Recursive dict merge: overlay wins; nested mappings merge key by key."""
    out = dict(base)
    for key, value in overlay.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


#: old key -> new key, per section (read, never written)
RENAMED_KEYS = {"simulation": {"reference": "trajectory"}}


def _renamed(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """``data`` with old key names (:data:`RENAMED_KEYS`) replaced by the new ones."""
    out = dict(data)
    for section, renames in RENAMED_KEYS.items():
        sec = out.get(section)
        if not isinstance(sec, Mapping) or not any(old in sec for old in renames):
            continue
        sec = dict(sec)
        for old, new in renames.items():
            if old in sec:
                if new in sec:
                    _fail(f"{section}.{old}", f"old name of {section}.{new}: give one of the two")
                sec[new] = sec.pop(old)
        out[section] = sec
    return out


def config_from_mapping(data: Mapping[str, Any]) -> Config:
    """Build a :class:`Config` from one merged mapping."""
    data = _renamed(data)
    known = {"plant", "controller", "simulation"}
    extra = {}
    sections = {}
    for key, value in data.items():
        if key in known:
            sections[key] = value
        elif key in EXTRA_SECTIONS:
            if not isinstance(value, Mapping):
                _fail(key, f"expected a mapping, got {type(value).__name__}")
            extra[key] = dict(value)
        else:
            _fail(str(key), f"unknown section (expected one of: "
                  f"{', '.join(sorted(known | set(EXTRA_SECTIONS)))})")
    cfg = build(Config, sections)
    return dataclasses.replace(cfg, extra=extra)


def case_file(case: int) -> Path:
    path = CONFIG_DIR / "cases" / f"case{case}.yaml"
    if not path.exists():
        raise ConfigError(f"case {case}: no case file {path}")
    return path


def load_config(*paths: str | Path | None, case: int | None = None) -> Config:
    """Defaults, then the case file (if ``case``), then each path in order (None skipped)."""
    merged: dict = {}
    sources = ([case_file(case)] if case is not None else []) + [p for p in paths if p]
    for source in sources:
        data = read_yaml(source)
        try:
            data = _renamed(data)
            config_from_mapping(data)  # validate each file on its own, to name it in errors
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
        merged = deep_merge(merged, data)
    return config_from_mapping(merged)


def to_mapping(obj: Any) -> Any:
    """Dataclass tree -> plain YAML-able mapping (tuples become lists)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_mapping(v) for k, v in obj.items()}
    return obj
