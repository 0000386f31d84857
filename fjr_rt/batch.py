"""Generic batch evaluation of the closed loop: any controller parameters, any plant draws.

Two entry points, both on the SIMD batch kernel (:func:`fjr_rt.sim.batch_kernel`: blocks
of rows as vector lanes, blocks in parallel on all cores) and deterministic
(each row is an independent closed loop; the result of a row does not depend on the
number of threads or on the other rows):

* :func:`cost_of_params` — one cost per row of ``X (n, d)``, where column ``k`` is the
  controller parameter ``names[k]`` (``"kp"``, ``"kd"``, ``"ki"``, ``"inner_kp"``,
  ``"inner_kd"``, ``"fbl_alpha"``, ``"gamma1"``, ...: see :data:`PARAMETERS`). Cost
  ``"cf"`` is CF of docs/model.md §5; cost ``"effort"`` is

      J = CF + w_u2 * mean(u1^2 + u2^2) + w_du * mean(|du1| + |du2|)

  with the means over the control periods t_0 .. t_{N-1} of the commanded (bus) voltages
  and du_k = u_k - u_{k-1} per control period (see :data:`fjr_rt.sim.ST_MEAN_U2`). A
  diverged run costs :data:`fjr_rt.sim.DIVERGED_COST` under either cost.
* :func:`montecarlo` — the closed loop of one controller on ``n`` random plants whose
  parameters are drawn by :func:`draw_factors` (uniform in ±spread, seeded).

Both go through :func:`evaluate_rows`, which returns every metric the kernel accumulates
(:data:`METRICS`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from plant_emulator.params import (
    LINK_PARAMETERS, MOTOR_PARAMETERS, N_STATES, PlantParams, pack_plant,
)

from .config import Config, ConfigError
from .kinds import PARAMS
from .sim import (
    DIVERGED_COST, N_STATS, N_TRACE, ST_MAX_E1, ST_MAX_E2, ST_MEAN_DU, ST_MEAN_U2, ST_SAT,
    closed_loop_core, evaluate_batch, kernel_args, pack_controller,
)

#: tunable controller parameter -> (index in the controller vector, config path); from fjr_rt.kinds
PARAMETERS: dict[str, tuple[int, tuple[str, ...]]] = {
    p.name: (p.index, p.path) for p in PARAMS if p.tunable and p.path is not None
}

COSTS = ("cf", "effort")

#: columns of :func:`evaluate_rows`
METRICS = ("cf", "diverged", "mean_u2", "mean_du", "max_e1", "max_e2", "saturation")
M_CF, M_DIVERGED, M_MEAN_U2, M_MEAN_DU, M_MAX_E1, M_MAX_E2, M_SAT = range(len(METRICS))

#: default effort weights: w_u2 in 1/V^2 (rad^2 per V^2), w_du in rad^2 per V
DEFAULT_WEIGHTS = (1.0e-4, 1.0e-2)

#: plant parameters perturbed by the Monte-Carlo study (motor ones independently per joint)
MC_PARAMETERS = MOTOR_PARAMETERS + ("m1", "m2", "l1", "l2")


def factor_columns(names: Sequence[str] = MC_PARAMETERS) -> tuple[str, ...]:
    """Column names of :func:`draw_factors`: motor parameters per joint (R1, R2, ...), links once."""
    cols = []
    for name in names:
        if name in MOTOR_PARAMETERS:
            cols += [f"{name}1", f"{name}2"]
        elif name in LINK_PARAMETERS:
            cols.append(name)
        else:
            raise ConfigError(f"montecarlo.parameters: unknown plant parameter {name!r}")
    return tuple(cols)


def evaluate_rows(cfg: Config, cps: np.ndarray, ps: np.ndarray | None = None,
                  x0s: np.ndarray | None = None, lanes: int | None = None,
                  substeps: np.ndarray | None = None, quantize: np.ndarray | None = None) -> np.ndarray:
    """Metrics (n, len(METRICS)) of n closed loops sharing ``cfg``'s kind, horizon and reference.

    ``cps`` (n, N_CONTROLLER_PARAMS) are the controller vectors; ``ps`` (n, N_PLANT_PARAMS)
    and ``x0s`` (n, 10) the plants and initial states (default: ``cfg``'s, for every row);
    ``substeps`` (n,) and ``quantize`` (n,) per-row RK4 substeps and quantization (default:
    ``cfg.simulation``'s), so that rows of different structure share one batch.
    Runs :func:`fjr_rt.sim.batch_kernel` (SIMD lanes of ``lanes`` rows, blocks on all cores);
    row i equals :func:`sequential_metrics` of that row (the scalar kernel) bit for bit.
    """
    ka = kernel_args(cfg)
    x0, p = ka.x0, ka.p
    cps = np.ascontiguousarray(np.atleast_2d(cps), dtype=np.float64)
    n = cps.shape[0]
    ps = np.tile(p, (n, 1)) if ps is None else np.ascontiguousarray(ps, dtype=np.float64)
    x0s = np.tile(x0, (n, 1)) if x0s is None else np.ascontiguousarray(x0s, dtype=np.float64)
    if ps.shape != (n, p.size) or x0s.shape != (n, N_STATES):
        raise ValueError(f"rows: cps {cps.shape}, ps {ps.shape}, x0s {x0s.shape} do not match")
    sub = ka.substeps if substeps is None else np.asarray(substeps, dtype=np.int64)
    qnt = ka.quant if quantize is None else np.asarray(quantize, dtype=np.bool_)
    raw = evaluate_batch(x0s, ps, cps, ka.kind, ka.steps, sub, ka.q, qnt, ka.amp,
                         ka.half_period, lanes)
    out = np.empty((n, len(METRICS)))
    out[:, M_CF] = raw[:, 0]
    out[:, M_DIVERGED] = raw[:, 1]
    out[:, M_MEAN_U2] = raw[:, 2 + ST_MEAN_U2]
    out[:, M_MEAN_DU] = raw[:, 2 + ST_MEAN_DU]
    out[:, M_MAX_E1] = raw[:, 2 + ST_MAX_E1]
    out[:, M_MAX_E2] = raw[:, 2 + ST_MAX_E2]
    out[:, M_SAT] = raw[:, 2 + ST_SAT]
    return out


# ---- controller parameters -----------------------------------------------------------
def _indices(names: Sequence[str]) -> list[int]:
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown:
        raise ConfigError(f"unknown controller parameter(s) {', '.join(map(repr, unknown))} "
                          f"(expected some of: {', '.join(PARAMETERS)})")
    if len(set(names)) != len(names):
        raise ConfigError(f"controller parameters repeated: {', '.join(names)}")
    return [PARAMETERS[n][0] for n in names]


def controller_rows(cfg: Config, names: Sequence[str], X: np.ndarray) -> np.ndarray:
    """Controller vectors (n, N_CONTROLLER_PARAMS): ``cfg``'s, with column k of X as ``names[k]``."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    if X.shape[1] != len(names):
        raise ValueError(f"X has {X.shape[1]} columns for {len(names)} names {tuple(names)}")
    cps = np.tile(pack_controller(cfg), (X.shape[0], 1))
    for k, idx in enumerate(_indices(names)):
        cps[:, idx] = X[:, k]
    return cps


def with_params(cfg: Config, names: Sequence[str], x: Sequence[float] | np.ndarray) -> Config:
    """``cfg`` with the named controller parameters set to ``x`` (the config-level equivalent)."""
    _indices(names)
    c = cfg.controller
    for name, value in zip(names, x, strict=True):
        path = PARAMETERS[name][1]
        if len(path) == 2:
            c = dataclasses.replace(c, gains=dataclasses.replace(c.gains, **{path[1]: float(value)}))  # type: ignore[arg-type]
        else:
            c = dataclasses.replace(c, **{path[0]: float(value)})  # type: ignore[arg-type]
    return dataclasses.replace(cfg, controller=c)


def params_of(cfg: Config, names: Sequence[str]) -> dict[str, float]:
    """The current values of the named controller parameters in ``cfg``."""
    _indices(names)
    out = {}
    for name in names:
        obj: Any = cfg.controller
        for part in PARAMETERS[name][1]:
            obj = getattr(obj, part)
        out[name] = float(obj)
    return out


def effort_cost(metrics: np.ndarray, weights: Sequence[float] = DEFAULT_WEIGHTS) -> np.ndarray:
    """J = CF + w_u2 mean(u^2) + w_du mean|du| from :func:`evaluate_rows` metrics (diverged: penalty)."""
    w_u2, w_du = (float(w) for w in weights)
    if not (w_u2 >= 0 and w_du >= 0 and math.isfinite(w_u2) and math.isfinite(w_du)):
        raise ConfigError(f"effort weights must be finite and >= 0, got {tuple(weights)}")
    m = np.atleast_2d(metrics)
    j = m[:, M_CF] + w_u2 * m[:, M_MEAN_U2] + w_du * m[:, M_MEAN_DU]
    return np.where(m[:, M_DIVERGED] > 0, DIVERGED_COST, j)


def cost_from_metrics(metrics: np.ndarray, cost: str = "cf",
                      weights: Sequence[float] = DEFAULT_WEIGHTS) -> np.ndarray:
    if cost == "cf":
        return np.atleast_2d(metrics)[:, M_CF].copy()
    if cost == "effort":
        return effort_cost(metrics, weights)
    raise ConfigError(f"cost must be one of {', '.join(COSTS)}, got {cost!r}")


def cost_of_params(cfg: Config, names: Sequence[str], X: np.ndarray, cost: str = "cf",
                   weights: Sequence[float] = DEFAULT_WEIGHTS) -> np.ndarray:
    """Cost of each row of X (n, len(names)), all cores; a diverged run costs DIVERGED_COST.

    Row i equals ``simulate(with_params(cfg, names, X[i])).cost`` bit for bit (cost "cf").
    """
    if cost not in COSTS:
        raise ConfigError(f"cost must be one of {', '.join(COSTS)}, got {cost!r}")
    metrics = evaluate_rows(cfg, controller_rows(cfg, names, X))
    return cost_from_metrics(metrics, cost, weights)


def sequential_metrics(cfg: Config) -> np.ndarray:
    """The metrics of :func:`evaluate_rows` for ``cfg`` alone, computed serially (no prange)."""
    stats = np.zeros(N_STATS)
    cost, _, diverged = closed_loop_core(*kernel_args(cfg), np.zeros((0, N_TRACE)), stats)
    bad = diverged or not math.isfinite(cost)
    row = np.empty(len(METRICS))
    row[M_CF] = DIVERGED_COST if bad else cost
    row[M_DIVERGED] = float(bad)
    row[M_MEAN_U2], row[M_MEAN_DU] = stats[ST_MEAN_U2], stats[ST_MEAN_DU]
    row[M_MAX_E1], row[M_MAX_E2], row[M_SAT] = stats[ST_MAX_E1], stats[ST_MAX_E2], stats[ST_SAT]
    return row


# ---- Monte Carlo over plant parameters -----------------------------------------------
def draw_factors(n: int, seed: int, spread: float = 0.2,
                 names: Sequence[str] = MC_PARAMETERS) -> np.ndarray:
    """(n, len(factor_columns(names))) factors, each independent U[1 - spread, 1 + spread).

    Reproducible from ``seed`` (numpy PCG64); one row per draw, columns :func:`factor_columns`.
    """
    if not 0 <= spread < 1:
        raise ConfigError(f"montecarlo.spread must lie in [0, 1), got {spread}")
    cols = factor_columns(names)
    rng = np.random.default_rng(seed)
    return rng.uniform(1.0 - spread, 1.0 + spread, size=(int(n), len(cols)))


def perturbed_plant(plant: PlantParams, factors: Sequence[float],
                    names: Sequence[str] = MC_PARAMETERS) -> PlantParams:
    """The effective ``plant`` with one draw of :func:`draw_factors` applied (on top of its scale)."""
    base = plant.effective()
    cols = factor_columns(names)
    f = dict(zip(cols, (float(v) for v in factors), strict=True))
    motor = {}
    links = {}
    for name in names:
        if name in MOTOR_PARAMETERS:
            v = getattr(base.motor, name)
            motor[name] = (v[0] * f[f"{name}1"], v[1] * f[f"{name}2"])
        else:
            links[name] = getattr(base.links, name) * f[name]
    return dataclasses.replace(base, motor=dataclasses.replace(base.motor, **motor),
                               links=dataclasses.replace(base.links, **links))


@dataclass(frozen=True)
class MonteCarloResult:
    factors: np.ndarray  # (n, n_columns)
    columns: tuple[str, ...]
    metrics: np.ndarray  # (n, len(METRICS))

    @property
    def diverged(self) -> np.ndarray:
        return self.metrics[:, M_DIVERGED] > 0

    @property
    def cf(self) -> np.ndarray:
        return self.metrics[:, M_CF]

    @property
    def max_error(self) -> np.ndarray:
        """max |E| over both joints, per draw."""
        return np.maximum(self.metrics[:, M_MAX_E1], self.metrics[:, M_MAX_E2])


def montecarlo(cfg: Config, factors: np.ndarray, names: Sequence[str] = MC_PARAMETERS) -> MonteCarloResult:
    """Closed loop of ``cfg``'s controller on each perturbed plant (one row of ``factors`` each)."""
    plants = [perturbed_plant(cfg.plant, row, names) for row in np.atleast_2d(factors)]
    ps = np.stack([pack_plant(pl) for pl in plants])
    x0s = np.stack([pl.x0() for pl in plants])
    cps = np.tile(pack_controller(cfg), (len(plants), 1))
    metrics = evaluate_rows(cfg, cps, ps, x0s)
    return MonteCarloResult(np.atleast_2d(factors).copy(), factor_columns(names), metrics)


def weights_from(mapping: Mapping | None) -> tuple[float, float]:
    """(w_u2, w_du) from a ``{w_u2: .., w_du: ..}`` mapping (defaults for missing keys)."""
    mapping = mapping or {}
    unknown = set(mapping) - {"w_u2", "w_du"}
    if unknown:
        raise ConfigError(f"cost weights: unknown key(s) {', '.join(sorted(unknown))} (expected w_u2, w_du)")
    w = (float(mapping.get("w_u2", DEFAULT_WEIGHTS[0])), float(mapping.get("w_du", DEFAULT_WEIGHTS[1])))
    effort_cost(np.zeros((1, len(METRICS))), w)  # validates
    return w
