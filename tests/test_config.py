"""Strict configuration (fjr_rt.config): defaults file, case overlays, and every kind of bad input
reported as one ConfigError line naming the key path and the problem."""
from __future__ import annotations

import pytest

from fjr_rt.config import Config, ConfigError, load_config


def test_default_yaml_lists_every_default(repo_root):
    """configs/default.yaml writes out the built-in defaults: loading it changes nothing, and it
    names every field (so a new default must be added there too)."""
    import dataclasses

    import yaml

    from fjr_rt.runtime.options import RuntimeOptions, runtime_options

    path = repo_root / "configs" / "default.yaml"
    cfg = load_config(path)
    assert dataclasses.replace(cfg, extra={}) == Config()
    assert runtime_options(cfg) == RuntimeOptions()  # the bus: section too

    data = yaml.safe_load(path.read_text())

    def missing(obj, mapping, prefix=""):
        out = []
        for f in dataclasses.fields(obj):
            if f.name == "extra":
                continue
            key = f"{prefix}{f.name}"
            if f.name not in mapping:
                out.append(key)
            elif dataclasses.is_dataclass(getattr(obj, f.name)):
                out += missing(getattr(obj, f.name), mapping[f.name], key + ".")
        return out

    assert missing(Config(), data) == []
    assert missing(RuntimeOptions(), data["bus"]) == []


def test_cases_overlay_defaults():
    c1, c2, c3 = (load_config(case=n) for n in (1, 2, 3))
    assert (c1.controller.gains.kp, c1.controller.gains.kd, c1.controller.gains.ki) == (20, 2, 10)
    assert (c2.controller.gains.kp, c2.controller.gains.kd, c2.controller.gains.ki) == (
        408.89, 246.98, 13.87)
    assert c1.plant == c2.plant == Config().plant
    eff = c3.plant.effective()
    assert eff.motor.Kb == pytest.approx((0.208, 0.208))
    assert eff.links.m1 == pytest.approx(8.0)
    assert c3.controller.kb_nominal == 0.26  # the controller keeps nominal Kb
    assert c3.plant.tau_d.cos_amplitude == (-3.0, 0.0)
    assert c3.plant.tau_d.sin_amplitude == (0.0, 3.0)


def test_overlays_apply_in_order(tmp_path, repo_root):
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text("controller:\n  gains: {kp: 1.0}\n  ts: 2e-3\nplant:\n  motor: {R: [1.0, 2.0], L: 0.002}\n")
    gains = repo_root / "configs" / "gains" / "paper.yaml"
    cfg = load_config(cfg_file, gains, case=1)
    assert cfg.controller.gains.kp == 408.89  # the gains file is applied last
    assert cfg.controller.ts == 0.002  # 2e-3 (YAML 1.2 float without a dot) is a number
    assert cfg.plant.motor.R == (1.0, 2.0)
    assert cfg.plant.motor.L == (0.002, 0.002)  # one value applies to both joints


BAD = [
    # (yaml text, key path named, problem named)
    ("plant:\n  motor:\n    Rx: 1.0\n", "plant.motor.Rx", "unknown key"),
    ("plantt:\n  motor: {}\n", "plantt", "unknown section"),
    ("plant:\n  links:\n    m1: heavy\n", "plant.links.m1", "expected a number"),
    ("simulation:\n  substeps: 2.5\n", "simulation.substeps", "expected an integer"),
    ("simulation:\n  quantize: 1\n", "simulation.quantize", "expected true or false"),
    ("plant:\n  links: 3\n", "plant.links", "expected a mapping"),
    ("plant:\n  links:\n    m1: .nan\n", "plant.links.m1", "finite"),
    ("controller:\n  gains:\n    kp: .inf\n", "controller.gains.kp", "finite"),
    ("controller:\n  gains:\n    kd: -.inf\n", "controller.gains.kd", "finite"),
    ("controller:\n  gains:\n    kp: 1e400\n", "controller.gains.kp", "finite"),
    ("controller:\n  ts: 0.001\n  ts: 0.002\n", "controller.ts", "duplicate key"),
    ("controller: !!python/object:os.system {}\n", "controller", "unsupported YAML tag"),
    ("plant:\n  links:\n    m1: !!python/object/apply:os.system [echo]\n", "plant.links.m1",
     "unsupported YAML tag"),
    ("plant:\n  links:\n    m2: -8.0\n", "plant.links.m2", "must be in (0, 1e4]"),
    ("plant:\n  motor:\n    L: [0.001, -0.001]\n", "plant.motor.L", "must be in (0, 10]"),
    ("plant:\n  motor:\n    L: [0.001, 0.001, 0.001]\n", "plant.motor.L", "two (per joint)"),
    ("plant:\n  motor:\n    J: 0\n", "plant.motor.J", "must be in (0, 1e2]"),
    ("plant:\n  motor:\n    B: -0.001\n", "plant.motor.B", "must be in [0, 1e2]"),
    ("controller:\n  kind: pid\n", "controller.kind", "must be one of"),
    ("plant:\n  scale: {Q: 0.8}\n", "plant.scale.Q", "unknown parameter"),
    ("plant:\n  scale: {R: -0.8}\n", "plant.scale.R", "must be in (0, 10]"),
    ("plant:\n  initial_state: [1, 2, 3]\n", "plant.initial_state", "10 state values"),
    ("plant:\n  voltage_pulse: {width: 1.5}\n", "plant.voltage_pulse.width", "must be in [0, 1]"),
]


@pytest.mark.parametrize("text,key_path,problem", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_input_is_one_line_naming_key_and_problem(tmp_path, text, key_path, problem):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path, case=1)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    assert f"{key_path}:" in message
    assert problem in message


@pytest.mark.parametrize("text,problem", [
    ("plant: [1, 2\n", "invalid YAML"),
    ("- 1\n- 2\n", "top level must be a mapping"),
])
def test_unreadable_yaml(tmp_path, text, problem):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=problem):
        load_config(path)


def test_missing_file_and_case():
    with pytest.raises(ConfigError, match="cannot read"):
        load_config("/nonexistent/fjr.yaml")
    with pytest.raises(ConfigError, match="case 7"):
        load_config(case=7)


def test_empty_overlay_is_defaults(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("# nothing\n")
    assert load_config(path) == Config()
