"""Configuration: frozen dataclasses with defaults, built from strict YAML overlays.

Built-in defaults are the nominal plant and the paper's case-1 controller. A run's
configuration is the defaults overlaid, in order, by the case file
(``configs/cases/caseN.yaml``), ``--config FILE`` and ``--gains FILE``.

Validation is strict (:mod:`fjr_rt.validate`, the one validator of every settings
dataclass) and reports one line naming the key path: unknown keys, wrong types, NaN/Inf,
values outside the documented range (written beside each value in configs/default.yaml),
a run longer than the memory budget, duplicate keys, YAML tags (``!!python/object`` ...),
oversized, non-UTF-8, too deeply nested or alias-bomb files are all :class:`ConfigError`.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import yaml

from plant_emulator.params import (
    Envelope, LinkParams, MotorParams, PlantParams, TorqueDisturbance, VoltagePulse,
    MOTOR_PARAMETERS, LINK_PARAMETERS,
)

from .kinds import KIND_NAMES
from .validate import (  # noqa: F401 - re-exported: the one validator of every settings dataclass
    MAX_STEPS, MEMORY_BUDGET, ConfigError, Range, bounds_pair, build, check_number,
    check_run_length, choices, convert, fail, limits,
)

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


@dataclass(frozen=True)
class Gains:
    """Outer-loop PID gains: theta_md = kp E + kd dE/dt + ki int E (rotor rad per link rad)."""

    kp: float = 20.0
    kd: float = 2.0
    ki: float = 10.0


@dataclass(frozen=True)
class ControllerConfig:
    """Controller of docs/model.md §3 and the comparison controllers (kind)."""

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
    gear_nominal: float = 0.01  # afc_ff: nominal gear ratio r of the reference feed-forward
    leakage: float = 0.0  # afc_ff: sigma-modification of the adaptation, 1/s (0 = none)
    theta_box: float = 0.0  # afc_ff: projection of every Theta entry onto [-box, box], V (0 = none)
    slew_rate: float = 0.0  # afc_ff: voltage slew-rate limit, V/s (0 = none)
    anti_windup: bool = True  # afc_ff: freeze the integrator while the command is saturated
    gravity_feedforward: bool = False  # afc_ff: add g(theta_d)/(K r) of the nominal plant to theta_md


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
    command_delay: int = 0  # extra control periods before a command applies (0 or 1)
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

#: Valid ranges (interval notation, as written beside each value in configs/default.yaml).
#: Motor and link values are nominal (before ``scale``); per-joint values are checked per element.
limits(MotorParams, R="(0, 1e3]", Kb="(0, 1e2]", L="(0, 10]", J="(0, 1e2]", B="[0, 1e2]",
       r="(0, 1]", K="(0, 1e7]", Km="(0, 1e2]")
limits(LinkParams, l1="(0, 1e2]", l2="(0, 1e2]", m1="(0, 1e4]", m2="(0, 1e4]", g="(0, 1e2]")
limits(PlantParams, u_max="(0, 1e3]", scale="(0, 10]", initial_state="[-1e6, 1e6]")
limits(VoltagePulse, amplitude="[-1e3, 1e3]", period="(0, 1e5]", delay="[0, 1e5]", width="[0, 1]")
limits(TorqueDisturbance, cos_amplitude="[-1e4, 1e4]", sin_amplitude="[-1e4, 1e4]", omega="[0, 1e4]")
limits(Envelope, theta_abs_max="(0, 1e6]", theta_m_abs_max="(0, 1e9]", current_abs_max="(0, 1e6]")
limits(Gains, kp="[0, 1e6]", kd="[0, 1e6]", ki="[0, 1e6]")
limits(ControllerConfig, ts="[1e-5, 1]", gamma1="(0, 1e9]", kb_nominal="(0, 1e2]", sigma="(0, 1e2]",
       u_max="(0, 1e3]", derivative_cutoff_hz="[0, 1e6]", inner_derivative_cutoff_hz="[0, 1e6]",
       inner_kp="[0, 1e6]", inner_kd="[0, 1e6]", r_nominal="[0, 1e3]", l_nominal="[0, 10]",
       fbl_alpha="[0, 1e6]", gear_nominal="(0, 1]", leakage="[0, 1e3]", theta_box="[0, 1e3]",
       slew_rate="[0, 1e9]")
limits(TrajectoryConfig, amplitude="[-1e2, 1e2]", half_period="(0, 1e5]")
limits(SimulationConfig, duration="(0, 1e5]", substeps="[1, 1000]", command_delay="[0, 1]")
CHOICES = {(ControllerConfig, "kind"): KIND_NAMES}
for (_cls, _name), _values in CHOICES.items():
    choices(_cls, **{_name: _values})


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


#: Limits of a configuration file: size, expanded nodes (alias bombs), nesting depth.
MAX_YAML_BYTES = 1 << 20
MAX_YAML_NODES = 100_000
MAX_YAML_DEPTH = 32


class _BoundedComposer(yaml.composer.Composer):
    """PyYAML's composer with a nesting-depth limit (its recursion would otherwise end in a
    RecursionError thousands of lines long)."""

    def compose_node(self, parent, index):
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise ConfigError(f"nested deeper than {MAX_YAML_DEPTH} levels at line {mark.line + 1}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _BoundedLoader(yaml.reader.Reader, yaml.scanner.Scanner, yaml.parser.Parser, _BoundedComposer,
                     yaml.constructor.SafeConstructor, yaml.resolver.Resolver):
    def __init__(self, stream):
        yaml.reader.Reader.__init__(self, stream)
        yaml.scanner.Scanner.__init__(self)
        yaml.parser.Parser.__init__(self)
        _BoundedComposer.__init__(self)
        yaml.constructor.SafeConstructor.__init__(self)
        yaml.resolver.Resolver.__init__(self)


_BoundedLoader.yaml_implicit_resolvers = _StrictLoader.yaml_implicit_resolvers


def _expanded_size(root: yaml.Node) -> int:
    """Nodes of the document with every alias expanded (memoized: linear in the graph),
    stopping as soon as the limit is passed."""
    memo: dict[int, int] = {}

    def size(node: yaml.Node, depth: int = 0) -> int:
        key = id(node)
        if key in memo:
            return memo[key]
        memo[key] = MAX_YAML_NODES + 1  # a cycle counts as too large
        if isinstance(node, yaml.MappingNode):
            n = 1 + sum(size(k) + size(v) for k, v in node.value)
        elif isinstance(node, yaml.SequenceNode):
            n = 1 + sum(size(v) for v in node.value)
        else:
            n = 1
        n = min(n, MAX_YAML_NODES + 1)
        memo[key] = n
        return n

    return size(root)


_QUOTED_OR_COMMENT = re.compile(r"'[^'\n]*'|\"(?:\\.|[^\"\\\n])*\"|(?:^|(?<=\s))#[^\n]*", re.M)
_BRACKET = re.compile(r"[\[\]{}\n]")


def _flow_too_deep(text: str) -> int:
    """Line of the first flow bracket ([ or {) nested deeper than MAX_YAML_DEPTH, else 0.

    A cheap pre-scan (quoted strings and comments blanked): PyYAML's pure-Python scanner
    reads a whole flow collection before the composer's depth limit can act, which takes
    seconds for a file of thousands of brackets."""
    if text.count("[") + text.count("{") <= MAX_YAML_DEPTH:
        return 0
    depth, line = 0, 1
    for m in _BRACKET.finditer(_QUOTED_OR_COMMENT.sub(lambda q: "\n" * q.group().count("\n"), text)):
        ch = m.group()
        if ch == "\n":
            line += 1
        elif ch in "[{":
            depth += 1
            if depth > MAX_YAML_DEPTH:
                return line
        else:
            depth = max(depth - 1, 0)
    return 0


def read_yaml(path: str | Path) -> dict:
    """Read one YAML mapping strictly; every problem is a one-line ConfigError naming the file.

    Refused: files over MAX_YAML_BYTES, non-UTF-8 bytes, nesting deeper than MAX_YAML_DEPTH,
    more than MAX_YAML_NODES nodes once aliases are expanded (alias bombs), duplicate keys,
    tags other than the plain YAML types."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_YAML_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(raw) > MAX_YAML_BYTES:
        raise ConfigError(f"{path}: larger than the {MAX_YAML_BYTES >> 20} MiB limit of a configuration file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}); is it a YAML file?") from None
    depth_line = _flow_too_deep(text)
    if depth_line:
        raise ConfigError(f"{path}: nested deeper than {MAX_YAML_DEPTH} levels at line {depth_line}")
    try:
        root = yaml.compose(text, Loader=_BoundedLoader)  # noqa: S506 (safe: compose only)
        if root is not None:
            if _expanded_size(root) > MAX_YAML_NODES:
                raise ConfigError(f"more than {MAX_YAML_NODES} values once aliases are expanded "
                                  "(alias bomb?)")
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
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


# ---- building dataclasses from mappings ------------------------------------------------
def _check_plant(cfg: Config) -> None:
    """Checks across fields of the run configuration (after the per-field ranges)."""
    plant = cfg.plant
    for name in plant.scale:
        if name not in MOTOR_PARAMETERS + LINK_PARAMETERS:
            fail(f"plant.scale.{name}", "unknown parameter (expected one of: "
                 f"{', '.join(MOTOR_PARAMETERS + LINK_PARAMETERS)})")
    if isinstance(plant.initial_state, str) and plant.initial_state not in ("zero", "equilibrium"):
        fail("plant.initial_state", f"must be zero, equilibrium or 10 numbers, got {plant.initial_state!r}")
    if isinstance(plant.initial_state, tuple) and len(plant.initial_state) != 10:
        fail("plant.initial_state", f"needs 10 state values, got {len(plant.initial_state)}")
    sim = cfg.simulation
    check_run_length(sim.duration, cfg.controller.ts, "simulation.duration", sim.substeps)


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


def _renamed(data: Mapping[str, Any]) -> dict[str, Any]:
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
                    fail(f"{section}.{old}", f"old name of {section}.{new}: give one of the two")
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
                fail(key, f"expected a mapping, got {type(value).__name__}")
            extra[key] = dict(value)
        else:
            fail(str(key), f"unknown section (expected one of: "
                  f"{', '.join(sorted(known | set(EXTRA_SECTIONS)))})")
    cfg = build(Config, sections)
    _check_plant(cfg)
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
