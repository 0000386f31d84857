"""The controller-kind registry (fjr_rt.kinds) is the one definition the rest derives from."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fjr_rt import batch, compare, config
from fjr_rt.config import Config, ConfigError, ControllerConfig, config_from_mapping
from fjr_rt.kinds import (
    C_ALPHA_INNER, C_ALPHA_OUTER, KIND_NAMES, KINDS, N_CONTROLLER_PARAMS, PARAMS, kind_code,
    reported_parameters,
)
from fjr_rt.sim import pack_controller

#: ControllerConfig fields that are not a vector entry of their own
NOT_PACKED = {"kind", "gains", "derivative_cutoff_hz", "inner_derivative_cutoff_hz",
              "anti_windup", "gravity_feedforward"}  # derived entries (flags packed as 1.0 / 0.0)


def _get(obj, path):
    for part in path:
        obj = getattr(obj, part)
    return obj


def test_every_parameter_path_is_a_config_field_and_every_field_is_packed():
    paths = {p.path for p in PARAMS if p.path is not None}
    for path in paths:
        assert isinstance(_get(ControllerConfig(), path), float), path
    fields = {f.name for f in dataclasses.fields(ControllerConfig)} - NOT_PACKED
    fields |= {f"gains.{f.name}" for f in dataclasses.fields(config.Gains)}
    assert fields == {".".join(p) for p in paths}


def test_pack_controller_puts_each_field_at_its_index():
    """Distinct values per field land at the registry's index (a swapped index fails)."""
    c = ControllerConfig()
    values = {}
    for i, p in enumerate(x for x in PARAMS if x.path is not None):
        values[p.path] = 1.0 + i / 64
    gains = config.Gains(**{k[1]: v for k, v in values.items() if k[0] == "gains"})
    c = dataclasses.replace(c, gains=gains, **{k[0]: v for k, v in values.items() if len(k) == 1},
                            derivative_cutoff_hz=10.0, inner_derivative_cutoff_hz=20.0)
    cp = pack_controller(dataclasses.replace(Config(), controller=c))
    assert cp.shape == (N_CONTROLLER_PARAMS,)
    for p in PARAMS:
        if p.path is not None:
            assert cp[p.index] == values[p.path], p.name
    ts = c.ts
    assert cp[C_ALPHA_OUTER] == pytest.approx(np.exp(-2 * np.pi * 10.0 * ts))
    assert cp[C_ALPHA_INNER] == pytest.approx(np.exp(-2 * np.pi * 20.0 * ts))


def test_kinds_drive_config_compare_and_batch():
    for name in KIND_NAMES:
        cfg = config_from_mapping({"controller": {"kind": name}})
        assert kind_code(cfg.controller.kind) == KINDS[name].code
        for p in reported_parameters(name):
            assert p in batch.PARAMETERS
        settings = compare.parse_settings({"controllers": {name: {"bounds": {"kp": [1, 2]}}}})
        assert settings.controllers[name].kind == name
    with pytest.raises(ConfigError, match="must be one of afc, cascade_pd, fbl"):
        config_from_mapping({"controller": {"kind": "lqr"}})
    with pytest.raises(KeyError, match="unknown controller kind"):
        kind_code("lqr")
    assert set(batch.PARAMETERS) == {p.name for p in PARAMS if p.tunable}


def test_trajectory_section_and_its_old_name():
    new = config_from_mapping({"simulation": {"trajectory": {"half_period": 7.0}}})
    old = config_from_mapping({"simulation": {"reference": {"half_period": 7.0}}})
    assert new == old and new.simulation.trajectory.half_period == 7.0
    with pytest.raises(ConfigError, match="simulation.reference: old name of simulation.trajectory"):
        config_from_mapping({"simulation": {"reference": {}, "trajectory": {}}})
