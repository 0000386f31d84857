"""The robust cost: same seed => same result, whatever the threads, chunks or backend."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fjr_rt.config import ConfigError, load_config
from fjr_rt.robust import (
    RobustObjective, RobustSettings, _robust_task, draw_ensemble, parse_robust, scenario_metrics,
)
from fjr_rt.sim import simulate

NAMES = ("kp", "kd", "ki", "gamma1")
SETTINGS = RobustSettings(scenarios=8, plant_draws=2)


def _cfg(duration=0.3):
    cfg = load_config(case=2)
    c = dataclasses.replace(cfg.controller, kind="afc_ff", derivative_cutoff_hz=200.0,
                            inner_derivative_cutoff_hz=20.0, leakage=0.1)
    return dataclasses.replace(cfg, controller=c,
                               simulation=dataclasses.replace(cfg.simulation, duration=duration))


def _population(n=7, seed=5):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.3, 3, n), rng.uniform(0.05, 1, n), rng.uniform(0.5, 4, n),
                            rng.uniform(5, 60, n)])


def test_same_seed_same_cost_on_any_threads_and_chunks():
    import numba

    cfg, X = _cfg(), _population()
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = RobustObjective(cfg, NAMES, SETTINGS, seed=3)(X)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = RobustObjective(cfg, NAMES, SETTINGS, seed=3, chunks=3)(X)
    finally:
        numba.set_num_threads(old)
    assert np.array_equal(one, many)
    # a candidate's cost does not depend on the other candidates of the call
    alone = RobustObjective(cfg, NAMES, SETTINGS, seed=3)(X[2:3])
    assert alone[0] == one[2]
    # another seed draws another ensemble; another call of the same run too
    assert not np.array_equal(RobustObjective(cfg, NAMES, SETTINGS, seed=4)(X), one)
    obj = RobustObjective(cfg, NAMES, SETTINGS, seed=3)
    first, second = obj(X), obj(X)
    assert np.array_equal(first, one) and not np.array_equal(second, first)
    obj.begin(3)
    assert np.array_equal(obj(X), one)


def test_scenario_zero_is_the_nominal_run_with_perturbed_gains():
    from fjr_rt.batch import with_params

    cfg, X = _cfg(), _population(2)
    ens = draw_ensemble(SETTINGS, len(NAMES), 7, 0)
    assert ens.structure[0] == (True, 2, 0) and ens.plant_index[0] == 0
    m = scenario_metrics(cfg, NAMES, X, ens)
    for i in range(2):
        assert m[i, 0, 0] == simulate(with_params(cfg, NAMES, X[i] * ens.gain_factors[0])).cost
    # the ensemble covers quantization off, 4 substeps and one period of latency
    assert {s[0] for s in ens.structure} == {True, False}
    assert {s[1] for s in ens.structure} == {2, 4} and {s[2] for s in ens.structure} == {0, 1}


def test_dask_backend_gives_the_same_costs():
    dd = pytest.importorskip("dask.distributed", reason="needs the 'cluster' extra (dask[distributed])")
    cfg, X = _cfg(0.1), _population(4)
    local = RobustObjective(cfg, NAMES, SETTINGS, seed=9)(X)
    with dd.Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        def mapper(args):
            return client.gather(client.map(_robust_task, args, pure=False))

        remote = RobustObjective(cfg, NAMES, SETTINGS, seed=9, chunks=2, mapper=mapper)(X)
    assert np.array_equal(local, remote)


def test_robust_settings_are_validated():
    assert parse_robust({"scenarios": 4}, "tuning.robust").scenarios == 4
    for bad, msg in (({"scenarios": 0}, "tuning.robust.scenarios"), ({"gain_spread": 2.0}, "gain_spread"),
                     ({"quantile": float("nan")}, "quantile"), ({"nope": 1}, "tuning.robust.nope")):
        with pytest.raises(ConfigError, match=msg):
            parse_robust(bad, "tuning.robust")


def test_compare_robust_cost_and_complete_gains_overlay(tmp_path):
    """fjr-compare's robust cost tunes afc_ff on top of its base file and writes a complete overlay."""
    from fjr_rt.compare import load_settings, tune_controller, write_gains

    import yaml

    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(yaml.safe_dump({"compare": {
        "costs": ["robust"], "pso": {"particles": 2, "iterations": 1, "seed": 3},
        "robust": {"scenarios": 2, "plant_draws": 1}, "gains_dir": str(tmp_path),
        "controllers": {"ff": {"kind": "afc_ff", "base": "configs/recommended.yaml",
                               "bounds": {"kp": [0.5, 1.0]}}}}}))
    settings = load_settings(cfg_file)
    out = tune_controller(settings.controllers["ff"], "robust", settings, duration=0.2)
    path = write_gains(out, settings)
    cfg = load_config(path, case=2)
    from fjr_rt.config import CONFIG_DIR

    rec = load_config(CONFIG_DIR / "recommended.yaml", case=2)
    assert cfg.controller.kind == "afc_ff" and cfg.controller.gains.kp == out.params["kp"]
    assert cfg.controller.theta_box == rec.controller.theta_box  # the base's fixed settings kept
    assert cfg.controller.gravity_feedforward and 0.5 <= out.params["kp"] <= 1.0
