"""The paper's cost around the CF-tuned optimum (configs/gains/pso_best.yaml): the cliff.

    python scripts/cliff.py      (writes docs/figures/deploy/cliff.json; prints one line each)

Rounded gains as printed, +0.5 % kp, -1 % kd, 200 seeded random +-1 % changes of (kp, kd),
quantization off, and the quantization effect for case 1 and the paper's gains.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from fjr_rt.batch import cost_of_params  # noqa: E402
from fjr_rt.config import load_config  # noqa: E402
from fjr_rt.sim import simulate  # noqa: E402


def main() -> int:
    best = load_config(REPO / "configs/gains/pso_best.yaml", case=2)
    g = best.controller.gains
    x0 = np.array([g.kp, g.kd, g.ki])
    names = ("kp", "kd", "ki")
    one = lambda x: float(cost_of_params(best, names, np.atleast_2d(x))[0])  # noqa: E731
    rng = np.random.default_rng(2026)
    X = np.tile(x0, (200, 1))
    X[:, :2] *= rng.uniform(0.99, 1.01, size=(200, 2))
    cloud = cost_of_params(best, names, X)
    unq = lambda cfg: simulate(dataclasses.replace(  # noqa: E731
        cfg, simulation=dataclasses.replace(cfg.simulation, quantize=False))).cost
    c1 = load_config(case=1)
    paper = load_config(case=2)
    r = {
        "gains_full_precision": x0.tolist(), "cf": one(x0),
        "cf_rounded_as_printed": one(np.array([282.34, 31.22, 20.00])),
        "cf_kp_plus_0.5pct": one(x0 * [1.005, 1, 1]), "cf_kd_minus_1pct": one(x0 * [1, 0.99, 1]),
        "random_1pct_kp_kd": {"n": 200, "seed": 2026, "median": float(np.median(cloud)),
                              "fraction_above_0.2": float(np.mean(cloud > 0.2)),
                              "min": float(cloud.min()), "max": float(cloud.max())},
        "quantize_off": {"pso_best": [simulate(best).cost, unq(best)],
                         "case1": [simulate(c1).cost, unq(c1)], "paper_gains": [simulate(paper).cost, unq(paper)]},
    }
    for k, v in r.items():
        print(k, v)
    out = REPO / "docs/figures/deploy/cliff.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(r, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
