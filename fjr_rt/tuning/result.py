"""Result object shared by the optimizers, and the common plumbing they use.

:class:`OptimizeResult` is a frozen dataclass in the spirit of
``scipy.optimize.OptimizeResult``. It is what :func:`~fjr_rt.tuning.minimize_pso`
and :func:`~fjr_rt.tuning.minimize_ga` return, and also what they pass to a
``callback`` after every iteration (a *partial* result: the histories so far).

Conventions (identical for both optimizers):

* "iteration" ``k`` runs over ``1 .. nit``; iteration 0 is the evaluation of the
  initial swarm / population and is **not** counted in ``nit`` and has no row in
  the ``history_*`` arrays (its best is in ``initial_fun`` / ``initial_x``).
* ``history_fun[k-1]`` / ``history_x[k-1]`` are the best-so-far cost / position
  after iteration ``k`` (monotone non-increasing in cost).
* ``history_nfev[k-1]`` is the cumulative number of objective evaluations after
  iteration ``k`` (including the initial ones).
* ``history_pop_min/median/max[k-1]`` are statistics of the costs evaluated in
  iteration ``k`` (after the non-finite -> penalty mapping).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any
from collections.abc import Callable

import numpy as np

__all__ = ["OptimizeResult", "DEFAULT_NONFINITE_PENALTY"]

#: Cost given by the optimizers to NaN / +inf / -inf values returned by the
#: objective. Finite (so results are JSON-safe) and larger than any penalty a
#: sensible caller would choose.
DEFAULT_NONFINITE_PENALTY = 1e300

_ARRAY_FIELDS = (
    "x",
    "history_fun",
    "history_x",
    "history_nfev",
    "history_pop_min",
    "history_pop_median",
    "history_pop_max",
    "initial_x",
)


def _frozen_array(a, dtype=float) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class OptimizeResult:
    """Outcome of a PSO / GA run (or a partial one, when passed to a callback).

    Attributes
    ----------
    x : ndarray (d,)
        Best position ever evaluated.
    fun : float
        Its cost (after the non-finite -> penalty mapping).
    nit : int
        Completed iterations (PSO) / generations (GA), initial evaluation excluded.
    nfev : int
        Objective evaluations, i.e. rows of ``X`` passed to the objective in total
        (initial swarm/population included).
    history_fun : ndarray (nit,)
        Best-so-far cost after each iteration.
    history_x : ndarray (nit, d)
        Best-so-far position after each iteration.
    history_nfev : ndarray (nit,) of int
        Cumulative evaluations after each iteration.
    history_pop_min, history_pop_median, history_pop_max : ndarray (nit,)
        Statistics of the costs evaluated in each iteration.
    initial_fun, initial_x
        Best cost / position of the initial (iteration-0) evaluation.
    method : str
        ``"pso"`` or ``"ga"``.
    seed : int or None
        The integer seed when one was given, else ``None``.
    rng_state : dict or None
        ``Generator.bit_generator.state`` *before* the first draw; with it the
        run can be replayed even when a Generator (not a seed) was passed.
    options : dict
        Every hyper-parameter the run used (JSON-able).
    message : str
    success : bool
        True when the full budget was run; False when stopped by the callback.
    n_nonfinite : int
        How many evaluations returned a non-finite cost.
    extra : dict
        Method-specific per-iteration arrays (PSO: ``"w"``, ``"c1"``, ``"c2"``).
    """

    x: np.ndarray
    fun: float
    nit: int
    nfev: int
    history_fun: np.ndarray
    history_x: np.ndarray
    history_nfev: np.ndarray
    history_pop_min: np.ndarray
    history_pop_median: np.ndarray
    history_pop_max: np.ndarray
    initial_fun: float
    initial_x: np.ndarray
    method: str
    seed: int | None = None
    rng_state: dict | None = None
    options: dict = field(default_factory=dict)
    message: str = ""
    success: bool = True
    n_nonfinite: int = 0
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in _ARRAY_FIELDS:
            dtype = np.int64 if name == "history_nfev" else float
            object.__setattr__(self, name, _frozen_array(getattr(self, name), dtype))
        d = self.x.shape[0]
        hx = self.history_x.reshape(-1, d) if self.history_x.size == 0 else self.history_x
        object.__setattr__(self, "history_x", hx)
        hx.flags.writeable = False
        object.__setattr__(
            self,
            "extra",
            {k: _frozen_array(v) for k, v in dict(self.extra).items()},
        )
        object.__setattr__(self, "fun", float(self.fun))
        object.__setattr__(self, "initial_fun", float(self.initial_fun))
        object.__setattr__(self, "nit", int(self.nit))
        object.__setattr__(self, "nfev", int(self.nfev))
        object.__setattr__(self, "n_nonfinite", int(self.n_nonfinite))
        object.__setattr__(self, "success", bool(self.success))

    # scipy-like conveniences -------------------------------------------------
    def __getitem__(self, key: str) -> Any:
        return getattr(self, key)

    def keys(self):
        return [f.name for f in dataclasses.fields(self)]

    def __repr__(self) -> str:  # short, readable
        return (
            f"OptimizeResult(method={self.method!r}, fun={self.fun:.6g}, "
            f"x={np.array2string(self.x, precision=6)}, nit={self.nit}, "
            f"nfev={self.nfev}, success={self.success}, message={self.message!r})"
        )

    # JSON -----------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain JSON-serialisable dict (arrays -> nested lists, floats exact)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif f.name == "extra":
                v = {k: np.asarray(a).tolist() for k, a in v.items()}
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> OptimizeResult:
        """Inverse of :meth:`to_dict` (unknown keys are ignored)."""
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        n_dim = len(kw["x"])
        if len(kw.get("history_x", [])) == 0:
            kw["history_x"] = np.zeros((0, n_dim))
        return cls(**kw)


# ---------------------------------------------------------------------------
# plumbing shared by pso.py and ga.py (private)
# ---------------------------------------------------------------------------

def _parse_bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    """Accept ``[(lo, hi), ...]``, an (d, 2) array or ``scipy.optimize.Bounds``."""
    if hasattr(bounds, "lb") and hasattr(bounds, "ub"):
        lb = np.atleast_1d(np.asarray(bounds.lb, dtype=float))
        ub = np.atleast_1d(np.asarray(bounds.ub, dtype=float))
    else:
        b = np.asarray(bounds, dtype=float)
        if b.ndim != 2 or b.shape[1] != 2:
            raise ValueError(f"bounds must be a sequence of (low, high) pairs, got shape {b.shape}")
        lb, ub = b[:, 0].copy(), b[:, 1].copy()
    if lb.shape != ub.shape or lb.ndim != 1 or lb.size == 0:
        raise ValueError("bounds: lb and ub must be 1-D of equal, non-zero length")
    if not (np.all(np.isfinite(lb)) and np.all(np.isfinite(ub))):
        raise ValueError("bounds must be finite (a box is required)")
    if not np.all(lb < ub):
        raise ValueError("bounds: every low must be < high")
    return lb, ub


def _make_rng(rng) -> tuple[np.random.Generator, int | None, dict]:
    """Return (generator, int seed or None, state before the first draw)."""
    seed = None
    if rng is None or isinstance(rng, (int, np.integer)):
        seed = None if rng is None else int(rng)
        gen = np.random.default_rng(seed)
    elif isinstance(rng, np.random.Generator):
        gen = rng
    else:
        raise TypeError("rng must be None, an int seed or a numpy.random.Generator")
    return gen, seed, _jsonable_state(gen.bit_generator.state)


def _jsonable_state(state):
    if isinstance(state, dict):
        return {k: _jsonable_state(v) for k, v in state.items()}
    if isinstance(state, np.ndarray):
        return state.tolist()
    if isinstance(state, np.integer):
        return int(state)
    return state


class _Evaluator:
    """Calls the population objective, checks the shape, maps non-finite costs."""

    def __init__(self, fun: Callable[[np.ndarray], np.ndarray], penalty: float):
        if not math.isfinite(penalty):
            raise ValueError("nonfinite_penalty must be finite")
        self.fun = fun
        self.penalty = float(penalty)
        self.nfev = 0
        self.n_nonfinite = 0

    def __call__(self, X: np.ndarray) -> np.ndarray:
        Xc = np.array(X, dtype=float, copy=True)  # the objective may not alter our state
        Xc.flags.writeable = False
        raw = self.fun(Xc)
        f = np.array(raw, dtype=float, copy=True).reshape(-1) if np.ndim(raw) <= 1 else None
        if f is None or f.shape[0] != X.shape[0]:
            raise ValueError(
                f"objective must return an array of shape ({X.shape[0]},), "
                f"got shape {np.shape(raw)}"
            )
        bad = ~np.isfinite(f)
        if bad.any():
            f[bad] = self.penalty
            self.n_nonfinite += int(bad.sum())
        self.nfev += X.shape[0]
        return f


class _History:
    def __init__(self, d: int):
        self.fun: list[float] = []
        self.x: list[np.ndarray] = []
        self.nfev: list[int] = []
        self.pmin: list[float] = []
        self.pmed: list[float] = []
        self.pmax: list[float] = []
        self.d = d

    def record(self, best_f, best_x, nfev, costs):
        self.fun.append(float(best_f))
        self.x.append(np.array(best_x, dtype=float))
        self.nfev.append(int(nfev))
        self.pmin.append(float(np.min(costs)))
        self.pmed.append(float(np.median(costs)))
        self.pmax.append(float(np.max(costs)))

    def kwargs(self) -> dict:
        return dict(
            history_fun=np.array(self.fun, dtype=float),
            history_x=np.array(self.x, dtype=float).reshape(-1, self.d),
            history_nfev=np.array(self.nfev, dtype=np.int64),
            history_pop_min=np.array(self.pmin, dtype=float),
            history_pop_median=np.array(self.pmed, dtype=float),
            history_pop_max=np.array(self.pmax, dtype=float),
        )


def _call_callback(callback, partial: OptimizeResult) -> bool:
    """True if the callback asks to stop (returns True or raises StopIteration)."""
    if callback is None:
        return False
    try:
        return bool(callback(partial))
    except StopIteration:
        return True
