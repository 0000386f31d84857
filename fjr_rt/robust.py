"""The robust cost (ours, beyond the paper): a candidate judged over an ensemble of scenarios.

Each evaluation of a population ``X (n, d)`` (columns: controller parameters ``names``)
draws one ensemble of ``M`` scenarios, the same for every candidate of that call (common
random numbers). Scenario ``s``:

* structure: quantization on/off, RK4 substeps 2/4 and one extra control period of command
  latency (``simulation.command_delay``) on/off, cycling through the 8 combinations
  (s = 0: quantized, 2 substeps, no latency = the nominal case-2 settings);
* plant: the nominal plant for s mod (plant_draws + 1) = 0, else one of ``plant_draws``
  plants with every parameter of :data:`fjr_rt.batch.MC_PARAMETERS` scaled by U[1 - plant_spread,
  1 + plant_spread) (the controller keeps its nominal Kb, r);
* gains: every tuned parameter scaled by U[1 - gain_spread, 1 + gain_spread).

Per scenario  J_s = CF_s + w_du mean|du|_s + w_sat saturation_s  (mean|du| in V per period,
both motors summed; saturation = fraction of samples at +-u_max, both motors), and

    J = (1 - q_weight) mean_s J_s + q_weight quantile_q(J_s)      (numpy "linear" quantile)

A diverged scenario costs :data:`fjr_rt.sim.DIVERGED_COST` (so J is large, finite).

Seeds: the ensemble of call ``c`` of a run seeded ``seed`` is drawn from
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(c,)))``. Every scenario is an
independent compiled closed loop, so J does not depend on the number of threads, on how the
population is split into chunks, or on the backend (local / Dask).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from collections.abc import Mapping, Sequence

import numpy as np

from plant_emulator.params import pack_plant

from .batch import (
    M_CF, M_DIVERGED, M_MEAN_DU, M_SAT, MC_PARAMETERS, controller_rows, evaluate_rows,
    factor_columns, perturbed_plant,
)
from .config import Config, build, limits
from .controller import C_DELAY
from .sim import DIVERGED_COST


@dataclass(frozen=True)
class RobustSettings:
    """The ``robust:`` settings of the robust cost (tuning.robust / compare.robust)."""

    scenarios: int = 8  # M, scenarios per evaluation
    gain_spread: float = 0.02  # +- fraction on every tuned parameter
    plant_spread: float = 0.2  # +- fraction on every plant parameter
    plant_draws: int = 3  # perturbed plants per ensemble (besides the nominal one)
    quantile: float = 0.9  # q of the high quantile
    q_weight: float = 0.5  # weight of the quantile against the mean
    w_du: float = 5.0e-3  # rad^2 per V (per-period voltage change, both motors)
    w_sat: float = 0.1  # rad^2 per unit fraction of saturated samples
    seed: int = 11  # ensemble seed (a study adds its trial seed)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


# ranges of the validator (fjr_rt.validate), as written in configs/tuning.yaml
limits(RobustSettings, scenarios="[1, 1e4]", gain_spread="[0, 0.5]", plant_spread="[0, 0.9]",
       plant_draws="[0, 1e4]", quantile="[0, 1]", q_weight="[0, 1]", w_du="[0, 1e6]",
       w_sat="[0, 1e6]", seed="[0, 1e18]")


def parse_robust(data: Mapping | None, path: str, base: RobustSettings | None = None) -> RobustSettings:
    """Validate a ``robust:`` mapping strictly (one-line ConfigError naming the key path)."""
    base = base or RobustSettings()
    if data is None:
        return base
    return build(RobustSettings, data, path, base=base)


#: structural variants in order: (quantize, substeps, command_delay)
STRUCTURES = tuple((q, n, d) for d in (0, 1) for n in (2, 4) for q in (True, False))
# s = 0: (True, 2, 0), the nominal case-2 settings


@dataclass(frozen=True)
class Ensemble:
    """One ensemble of M scenarios (see the module docstring)."""

    structure: tuple[tuple[bool, int, int], ...]  # (quantize, substeps, delay) per scenario
    plant_index: np.ndarray  # (M,) 0 = nominal, k = plant_factors[k - 1]
    plant_factors: np.ndarray  # (plant_draws, n_factor_columns)
    gain_factors: np.ndarray  # (M, d)


def draw_ensemble(settings: RobustSettings, d: int, seed: int, call: int) -> Ensemble:
    """The ensemble of evaluation ``call`` (0, 1, ...) of a run seeded ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(call),)))
    m = settings.scenarios
    cols = factor_columns(MC_PARAMETERS)
    pf = rng.uniform(1 - settings.plant_spread, 1 + settings.plant_spread,
                     size=(settings.plant_draws, len(cols)))
    gf = rng.uniform(1 - settings.gain_spread, 1 + settings.gain_spread, size=(m, d))
    structure = tuple(STRUCTURES[s % len(STRUCTURES)] for s in range(m))
    pidx = np.array([s % (settings.plant_draws + 1) for s in range(m)], dtype=int)
    return Ensemble(structure, pidx, pf, gf)


def scenario_metrics(cfg: Config, names: Sequence[str], X: np.ndarray, ens: Ensemble) -> np.ndarray:
    """Metrics (n, M, len(METRICS)) of every candidate (rows of X) in every scenario: one
    batch of n M closed loops (the batch kernel groups them by substeps into full blocks)."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    n, m = X.shape[0], len(ens.structure)
    plants = [cfg.plant.effective()] + [perturbed_plant(cfg.plant, f) for f in ens.plant_factors]
    packed = [pack_plant(p) for p in plants]
    x0 = [p.x0() for p in plants]
    rows_x = np.concatenate([X * ens.gain_factors[s] for s in range(m)])  # scenario-major
    cps = controller_rows(cfg, names, rows_x)
    for s, (_q, _sub, delay) in enumerate(ens.structure):
        cps[s * n:(s + 1) * n, C_DELAY] = float(delay)
    ps = np.concatenate([np.tile(packed[ens.plant_index[s]], (n, 1)) for s in range(m)])
    x0s = np.concatenate([np.tile(x0[ens.plant_index[s]], (n, 1)) for s in range(m)])
    quantize = np.repeat([q for q, _sub, _d in ens.structure], n)
    substeps = np.repeat([sub for _q, sub, _d in ens.structure], n)
    met = evaluate_rows(cfg, cps, ps, x0s, substeps=substeps, quantize=quantize)
    return met.reshape(m, n, met.shape[1]).transpose(1, 0, 2).copy()


def combine(metrics: np.ndarray, settings: RobustSettings) -> np.ndarray:
    """Robust cost J (n,) from :func:`scenario_metrics` (n, M, ...)."""
    j = (metrics[..., M_CF] + settings.w_du * metrics[..., M_MEAN_DU]
         + settings.w_sat * metrics[..., M_SAT])
    j = np.where(metrics[..., M_DIVERGED] > 0, DIVERGED_COST, j)
    mean = j.mean(axis=1)
    high = np.quantile(j, settings.quantile, axis=1)
    out = (1.0 - settings.q_weight) * mean + settings.q_weight * high
    return np.minimum(out, DIVERGED_COST)


def robust_cost(cfg: Config, names: Sequence[str], X: np.ndarray, settings: RobustSettings,
                seed: int, call: int) -> np.ndarray:
    """J of every row of X under the ensemble of evaluation ``call`` (see the module docstring)."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    ens = draw_ensemble(settings, X.shape[1], seed, call)
    return combine(scenario_metrics(cfg, names, X, ens), settings)


class RobustObjective:
    """Population objective for an optimizer: call ``c`` uses ensemble ``c`` of ``seed``.

    ``chunks`` > 1 splits the population into that many contiguous chunks evaluated one
    after another (what a cluster would do): the result is the same whatever ``chunks``.
    ``begin(seed)`` restarts the call count (one optimizer run = one seed).
    """

    def __init__(self, cfg: Config, names: Sequence[str], settings: RobustSettings, seed: int = 0,
                 chunks: int = 1, mapper=None):
        self.cfg, self.names, self.settings = cfg, tuple(names), settings
        self.seed = int(seed)
        self.calls = 0
        self.chunks = max(1, int(chunks))
        self.mapper = mapper  # callable(fn, list_of_chunks) -> list of results (Dask), or None
        self.n_diverged = 0

    def begin(self, seed: int) -> None:
        self.seed = int(seed)
        self.calls = 0

    def __call__(self, X) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        call = self.calls
        self.calls += 1
        parts = [p for p in np.array_split(X, min(self.chunks, X.shape[0])) if p.shape[0]]
        args = [(self.cfg, self.names, p, self.settings, self.seed + self.settings.seed, call)
                for p in parts]
        if self.mapper is None:
            res = [robust_cost(*a) for a in args]
        else:
            res = self.mapper(args)
        out = np.concatenate(res)
        self.n_diverged += int(np.count_nonzero(out >= DIVERGED_COST))
        return out


def _robust_task(args):
    """Module-level task for a process pool / Dask (one chunk, one numba thread)."""
    import numba

    numba.set_num_threads(1)
    return robust_cost(*args)
