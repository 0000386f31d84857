"""configs/recommended.yaml: a complete overlay that keeps its CF under gain perturbations."""

from __future__ import annotations

import numpy as np

from fjr_rt.config import CONFIG_DIR, load_config
from fjr_rt.deploy import GAIN_FIELDS, TARGETS, perturb_gains, run_metrics
from fjr_rt.sim import simulate

RECOMMENDED = CONFIG_DIR / "recommended.yaml"


def test_recommended_nominal_targets():
    cfg = load_config(RECOMMENDED, case=2)
    assert cfg.controller.kind == "afc_ff"
    m = run_metrics(cfg)
    assert not m["diverged"]
    assert m["cf"] <= TARGETS["cf"]
    assert m["max_e_after_2s"] <= TARGETS["max_e_after_2s"]
    assert max(m["saturation"]) <= TARGETS["saturation"]
    assert max(m["tv"]) <= TARGETS["tv"]


def test_recommended_keeps_cf_under_seeded_gain_perturbations():
    cfg = load_config(RECOMMENDED, case=2)
    nominal = simulate(cfg).cost
    rng = np.random.default_rng(20261215)
    fields = [f for f in GAIN_FIELDS if (getattr(cfg.controller.gains, f, None)
                                         if f in ("kp", "kd", "ki") else getattr(cfg.controller, f))]
    assert {"kp", "kd", "ki", "gamma1", "leakage", "theta_box"} <= set(fields)
    ratios = []
    for _ in range(6):
        factors = dict(zip(fields, rng.uniform(0.95, 1.05, len(fields))))
        ratios.append(simulate(perturb_gains(cfg, factors)).cost / nominal)
    assert max(ratios) <= TARGETS["gain_ratio"], ratios
    assert min(ratios) != max(ratios)  # the perturbations did change the run
