"""Comparison controllers, generic batch evaluation, effort cost, Monte Carlo, fjr-compare.

Short horizons throughout (a few hundred control periods): the real studies are run once by
``fjr-compare`` (docs/compare.md), not here.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fjr_rt.batch import (
    DEFAULT_WEIGHTS, M_CF, MC_PARAMETERS, cost_of_params, draw_factors, effort_cost,
    evaluate_rows, factor_columns, montecarlo, perturbed_plant, sequential_metrics, with_params,
    controller_rows,
)
from fjr_rt.config import ConfigError, load_config
from fjr_rt.sim import simulate

SHORT = 0.3  # s


def _cfg(kind: str, case: int = 2, duration: float = SHORT):
    cfg = load_config(case=case)
    return dataclasses.replace(
        cfg, controller=dataclasses.replace(cfg.controller, kind=kind),
        simulation=dataclasses.replace(cfg.simulation, duration=duration))


@pytest.mark.parametrize("kind", ["cascade_pd", "fbl"])
def test_comparison_controllers_run_by_name_in_fjr_sim(kind, tmp_path, capsys):
    from fjr_rt.cli.sim import main

    overlay = tmp_path / "c.yaml"
    overlay.write_text(f"controller: {{kind: {kind}}}\nsimulation: {{duration: {SHORT}}}\n")
    assert main(["--case", "2", "--config", str(overlay), "--out", str(tmp_path / kind),
                 "--no-figures"]) == 0
    assert f"controller {kind}" in capsys.readouterr().out
    summary = json.loads((tmp_path / kind / "summary.json").read_text())
    assert not summary["diverged"]
    # the named controller really ran: its voltages differ from the AFC's
    u = np.loadtxt(tmp_path / kind / "trace.csv", delimiter=",", skiprows=1)[:, 13:15]
    u_afc = simulate(_cfg("afc")).pair("u")
    assert u.shape == u_afc.shape and not np.array_equal(u, u_afc)


ROWS = {
    "afc": (("kp", "kd", "ki", "gamma1"), [[20.0, 2.0, 10.0, 200.0], [408.89, 246.98, 13.87, 150.0]]),
    "cascade_pd": (("kp", "kd", "ki", "inner_kp", "inner_kd"),
                   [[20.0, 2.0, 10.0, 2.0, 0.02], [300.0, 30.0, 5.0, 15.0, 0.1], [600, 600, 20, 50, 0.5]]),
    "fbl": (("kp", "kd", "ki", "fbl_alpha"), [[20.0, 2.0, 10.0, 50.0], [200.0, 100.0, 15.0, 400.0]]),
}


@pytest.mark.parametrize("kind", list(ROWS))
def test_cost_of_params_equals_sequential_simulate_bit_for_bit(kind):
    cfg = _cfg(kind)
    names, X = ROWS[kind]
    X = np.array(X, dtype=float)
    batch = cost_of_params(cfg, names, X)
    metrics = evaluate_rows(cfg, controller_rows(cfg, names, X))
    for i, x in enumerate(X):
        one = with_params(cfg, names, x)
        assert batch[i] == simulate(one).cost  # bit for bit, parallel vs sequential
        np.testing.assert_array_equal(metrics[i], sequential_metrics(one))
        eff = cost_of_params(cfg, names, X[i:i + 1], "effort")[0]
        assert eff == effort_cost(sequential_metrics(one), DEFAULT_WEIGHTS)[0]
    # row order and batch size do not matter
    np.testing.assert_array_equal(cost_of_params(cfg, names, X[::-1]), batch[::-1])


def test_effort_cost_exceeds_cf_and_is_monotone_in_its_weights():
    cfg = _cfg("cascade_pd")
    names, X = ROWS["cascade_pd"]
    X = np.array(X)
    cf = cost_of_params(cfg, names, X, "cf")
    previous = cf
    for w in [(1e-5, 0.0), (1e-4, 0.0), (1e-4, 1e-3), (1e-4, 1e-2), (1e-3, 1e-2)]:
        j = cost_of_params(cfg, names, X, "effort", w)
        assert np.all(j > cf)
        assert np.all(j >= previous)
        previous = j
    assert np.array_equal(cost_of_params(cfg, names, X, "effort", (0.0, 0.0)), cf)
    with pytest.raises(ConfigError):
        cost_of_params(cfg, names, X, "effort", (-1.0, 0.0))
    with pytest.raises(ConfigError):
        cost_of_params(cfg, names, X, "nope")
    with pytest.raises(ConfigError):
        cost_of_params(cfg, ("kp", "bogus"), X[:, :2])


def test_montecarlo_draws_reproducible_and_within_spread():
    a = draw_factors(100, seed=5)
    assert a.shape == (100, len(factor_columns(MC_PARAMETERS))) == (100, 20)
    np.testing.assert_array_equal(a, draw_factors(100, seed=5))
    assert not np.array_equal(a, draw_factors(100, seed=6))
    assert a.min() >= 0.8 and a.max() <= 1.2
    assert a.min() < 0.81 and a.max() > 1.19  # the whole range is used
    # per-joint motor factors are independent; the plant is the nominal one times the factors
    cols = factor_columns(MC_PARAMETERS)
    plant = perturbed_plant(load_config().plant, a[0])
    assert plant.motor.R == pytest.approx((1.26 * a[0, cols.index("R1")], 1.26 * a[0, cols.index("R2")]))
    assert plant.motor.R[0] != plant.motor.R[1]
    assert plant.links.m2 == pytest.approx(8.0 * a[0, cols.index("m2")])
    assert plant.links.g == 9.8  # gravity is not a plant parameter to perturb


def test_montecarlo_is_deterministic_and_matches_sequential_runs():
    cfg = _cfg("fbl")
    f = draw_factors(3, seed=11)
    r1 = montecarlo(cfg, f)
    r2 = montecarlo(cfg, f[::-1])
    np.testing.assert_array_equal(r1.metrics, r2.metrics[::-1])
    one = dataclasses.replace(cfg, plant=perturbed_plant(cfg.plant, f[1]))
    assert r1.metrics[1, M_CF] == simulate(one).cost
    assert r1.diverged.shape == (3,) and r1.max_error.shape == (3,)


def test_fjr_compare_end_to_end_short(tmp_path, capsys):
    from fjr_rt.cli.compare import main

    out, gains = tmp_path / "out", tmp_path / "gains"
    rc = main(["--tune", "--particles", "3", "--iterations", "1", "--duration", str(SHORT),
               "--gains-dir", str(gains), "--out", str(out), "--montecarlo", "--draws", "3",
               "--seed", "3"])
    assert rc == 0, capsys.readouterr().err
    for name in ("afc", "cascade_pd", "fbl"):
        for cost in ("cf", "effort"):
            cfg = load_config(gains / f"{name}_{cost}.yaml")  # a valid config overlay
            assert cfg.controller.kind == name
    for f in ("compare.md", "compare.json", "tracking_errors.png", "voltages_case1.png",
              "voltages_case2.png", "voltages_case3.png", "montecarlo.md", "montecarlo.json",
              "montecarlo_box.png"):
        assert (out / f).stat().st_size > 0, f
    res = json.loads((out / "compare.json").read_text())
    assert len(res["rows"]) == 7 * 3  # 3 controllers x 2 costs + the paper's AFC, cases 1-3
    assert all("degradation" in r for r in res["rows"] if r["case"] == 3)
    md = (out / "compare.md").read_text()
    assert "cascade_pd (effort-tuned)" in md and "case 3 vs 2" in md
    mc = json.loads((out / "montecarlo.json").read_text())
    assert mc["draws"] == 3 and mc["seed"] == 3 and len(mc["entries"]) == 7
    assert all(0 <= e["lost_tracking"] <= 3 for e in mc["entries"])
    assert 0.8 <= mc["factor_min"] and mc["factor_max"] <= 1.2


def test_fjr_compare_bad_settings_are_one_line_errors(tmp_path, capsys):
    from fjr_rt.cli.compare import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("compare:\n  montecarlo: {drawz: 3}\n")
    assert main(["--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "compare.montecarlo.drawz" in err and "\n" not in err
