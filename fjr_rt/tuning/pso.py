"""Particle swarm optimization with the paper's time-varying parameters (docs/model.md §5).

Iteration numbering (the ``iter`` in the formulas)
--------------------------------------------------
* Iteration 0 is the evaluation of the initial swarm. It performs no velocity
  update, is not counted in ``nit`` and has no row in the histories.
* Iterations ``iter = 1, 2, ..., iter_max`` each perform one synchronous update
  of every particle, using ``w(iter)``, ``c1(iter)``, ``c2(iter)``, then one
  evaluation of the whole swarm, then the pbest/gbest update.
* Hence the first update uses ``w = w2 + (w1 - w2) (1 - 1/iter_max)^n`` (just
  below ``w1``) and the last uses exactly ``w2``, ``c1f``, ``c2f`` — the "final"
  values are the values of the final iteration.

Budget: ``nfev = n_particles * (iter_max + 1)`` (initial swarm + one swarm
evaluation per iteration), unless the callback stops the run early.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .result import (
    DEFAULT_NONFINITE_PENALTY,
    OptimizeResult,
    _call_callback,
    _Evaluator,
    _History,
    _make_rng,
    _parse_bounds,
)

__all__ = ["minimize_pso", "inertia_weight", "acceleration_coefficients", "BOUNDARY_RULES"]

BOUNDARY_RULES = ("clamp_zero_velocity", "clamp", "reflect")


def _check_iter(iter, iter_max):
    if iter_max <= 0:
        raise ValueError("iter_max must be positive")
    it = np.asarray(iter, dtype=float)
    if np.any(it < 0) or np.any(it > iter_max):
        raise ValueError(f"iter must lie in [0, iter_max={iter_max}], got {iter}")
    return it


def inertia_weight(iter, iter_max, w1: float = 0.9, w2: float = 0.4, n: float = 1.0):
    """Inertia weight ``w = (w1 - w2) ((iter_max - iter)/iter_max)^n + w2``.

    Pure function; ``iter`` may be a scalar or an array with values in
    ``[0, iter_max]``. The optimizer calls it with ``iter = 1 .. iter_max``.
    """
    it = _check_iter(iter, iter_max)
    w = (w1 - w2) * ((iter_max - it) / iter_max) ** n + w2
    return float(w) if np.ndim(w) == 0 else w


def acceleration_coefficients(
    iter,
    iter_max,
    c1i: float = 2.5,
    c1f: float = 0.5,
    c2i: float = 0.5,
    c2f: float = 2.5,
):
    """Return ``(c1, c2)`` with ``c = (ci - cf) (iter_max - iter)/iter_max + cf``.

    Pure function, same ``iter`` convention as :func:`inertia_weight`.
    With the defaults c1 falls 2.5 -> 0.5 and c2 rises 0.5 -> 2.5.
    """
    it = _check_iter(iter, iter_max)
    frac = (iter_max - it) / iter_max
    c1 = (c1i - c1f) * frac + c1f
    c2 = (c2i - c2f) * frac + c2f
    if np.ndim(c1) == 0:
        return float(c1), float(c2)
    return c1, c2


def _apply_boundary(x, v, lb, ub, rule):
    """Bring positions back into the closed box ``[lb, ub]``; adjust velocities."""
    if rule == "clamp_zero_velocity":
        out = (x < lb) | (x > ub)
        x = np.clip(x, lb, ub)
        v = np.where(out, 0.0, v)
    elif rule == "clamp":
        x = np.clip(x, lb, ub)
    elif rule == "reflect":
        span = ub - lb
        t = (x - lb) / span
        k = np.floor(t)  # number of walls crossed (signed); odd -> direction flipped
        y = (x - lb) - k * span  # in [0, span)
        out = (x < lb) | (x > ub)  # components on or inside the walls are untouched
        odd = out & ((k.astype(np.int64) % 2) != 0)
        x = np.where(out, np.where(odd, ub - y, lb + y), x)
        v = np.where(odd, -v, v)
        x = np.clip(x, lb, ub)  # guards the last ulp
    else:  # pragma: no cover - validated earlier
        raise ValueError(rule)
    return x, v


def minimize_pso(
    fun: Callable[[np.ndarray], np.ndarray],
    bounds,
    *,
    n_particles: int = 20,
    iter_max: int = 100,
    w1: float = 0.9,
    w2: float = 0.4,
    n_mod: float = 1.0,
    c1i: float = 2.5,
    c1f: float = 0.5,
    c2i: float = 0.5,
    c2f: float = 2.5,
    boundary: str = "clamp_zero_velocity",
    v_max_fraction: float | None = None,
    init_velocity_fraction: float = 0.0,
    rng=None,
    callback: Callable[[OptimizeResult], bool | None] | None = None,
    init_positions=None,
    nonfinite_penalty: float = DEFAULT_NONFINITE_PENALTY,
) -> OptimizeResult:
    """Minimize a population objective over a box by PSO (docs/model.md §5, eqs. 6–9).

    Parameters
    ----------
    fun : callable ``f(X) -> costs``
        ``X`` is an ``(n_particles, d)`` read-only array of candidates; it must
        return ``n_particles`` costs. **Caller contract:** a candidate that
        diverges or fails must get a large *finite* penalty from the objective,
        and the objective must not raise. Defensively, any NaN/±inf returned is
        replaced by ``nonfinite_penalty`` (and counted in ``n_nonfinite``). The
        objective must be deterministic and draw no random numbers from the
        optimizer's generator: all randomness is drawn here, so the result is the
        same however ``fun`` is evaluated (serially, in processes, on a cluster).
    bounds : sequence of ``(low, high)`` or ``scipy.optimize.Bounds``
        The search box, e.g. ``[(0, 600), (0, 600), (0, 20)]`` for (kp, kd, ki).
    n_particles, iter_max : int
        Swarm size and number of iterations (updates); see module docstring for
        numbering. ``nfev = n_particles * (iter_max + 1)``.
    w1, w2, n_mod : float
        Inertia schedule, :func:`inertia_weight` (``n_mod`` is the modulation
        index ``n``).
    c1i, c1f, c2i, c2f : float
        Acceleration schedules, :func:`acceleration_coefficients`.
    boundary : {"clamp_zero_velocity", "clamp", "reflect"}
        Applied to every component that left the box after ``x <- x + v``:
        ``clamp_zero_velocity`` (default): set it to the nearest bound and zero
        that velocity component; ``clamp``: set it to the bound, keep the
        velocity; ``reflect``: mirror it back off the wall (repeatedly, if the
        step spans the box several times) and negate that velocity component
        when the number of reflections is odd. Positions thus always lie in the
        *closed* box ``[low, high]`` (a bound itself can be evaluated).
    v_max_fraction : float or None
        If given, each velocity component is clipped to
        ``±v_max_fraction * (high - low)`` after the velocity update.
    init_velocity_fraction : float
        Initial velocities are ``U[-f, f] * (high - low)`` with this ``f``;
        default 0 (zero initial velocity, no random draw).
    rng : None, int or numpy.random.Generator
        Seed or generator; the only source of randomness.
    callback : callable(OptimizeResult) -> bool, optional
        Called after every iteration with the partial result (histories so far,
        ``extra`` holding the schedule values used). Returning True (or raising
        StopIteration) stops the run; the result then has ``success=False``.
    init_positions : array (k, d), optional, k <= n_particles
        Positions for the first ``k`` particles (must lie in the closed box); the
        other particles are random. The random draw is made in full anyway, so
        the random stream does not depend on ``k``.
    nonfinite_penalty : float
        Cost assigned to NaN/±inf values.

    Algorithm (synchronous, global-best topology)
    ---------------------------------------------
    Iteration 0: ``x ~ U[low, high)`` per particle and dimension (draw of shape
    ``(n_particles, d)``), then ``v`` (see ``init_velocity_fraction``), evaluate,
    ``pbest = x``, ``gbest = argmin`` (first index on ties).
    Iteration ``iter = 1..iter_max``: draw ``r1`` then ``r2``, each
    ``U[0, 1)`` of shape ``(n_particles, d)``;
    ``v <- w v + c1 r1 (pbest - x) + c2 r2 (gbest - x)``; optional ``v`` clip;
    ``x <- x + v``; boundary rule; evaluate; ``pbest`` replaced where the new
    cost is strictly lower; ``gbest`` replaced by the best pbest (first index on
    ties) when that is strictly lower than the current gbest.

    Returns
    -------
    OptimizeResult
        ``x``/``fun`` = gbest; ``extra`` has per-iteration ``w``, ``c1``, ``c2``.
    """
    lb, ub = _parse_bounds(bounds)
    d = lb.size
    n_particles = int(n_particles)
    iter_max = int(iter_max)
    if n_particles < 1:
        raise ValueError("n_particles must be >= 1")
    if iter_max < 1:
        raise ValueError("iter_max must be >= 1")
    if boundary not in BOUNDARY_RULES:
        raise ValueError(f"boundary must be one of {BOUNDARY_RULES}, got {boundary!r}")
    if v_max_fraction is not None and not v_max_fraction > 0:
        raise ValueError("v_max_fraction must be > 0 or None")
    if init_velocity_fraction < 0:
        raise ValueError("init_velocity_fraction must be >= 0")

    gen, seed, state0 = _make_rng(rng)
    evaluate = _Evaluator(fun, nonfinite_penalty)
    span = ub - lb
    vmax = None if v_max_fraction is None else float(v_max_fraction) * span

    options = dict(
        n_particles=n_particles, iter_max=iter_max, w1=w1, w2=w2, n_mod=n_mod,
        c1i=c1i, c1f=c1f, c2i=c2i, c2f=c2f, boundary=boundary,
        v_max_fraction=v_max_fraction, init_velocity_fraction=init_velocity_fraction,
        nonfinite_penalty=nonfinite_penalty,
        bounds=np.column_stack([lb, ub]).tolist(),
        init_positions=None if init_positions is None else np.asarray(init_positions, float).tolist(),
    )

    # ---- iteration 0 ------------------------------------------------------
    x = lb + span * gen.random((n_particles, d))
    if init_positions is not None:
        p0 = np.atleast_2d(np.asarray(init_positions, dtype=float))
        if p0.shape[1] != d or p0.shape[0] > n_particles:
            raise ValueError(f"init_positions must have shape (k<={n_particles}, {d})")
        if np.any(p0 < lb) or np.any(p0 > ub) or not np.all(np.isfinite(p0)):
            raise ValueError("init_positions must lie inside the box")
        x[: p0.shape[0]] = p0
    if init_velocity_fraction > 0:
        v = init_velocity_fraction * span * (2.0 * gen.random((n_particles, d)) - 1.0)
    else:
        v = np.zeros((n_particles, d))

    f = evaluate(x)
    pbest_x, pbest_f = x.copy(), f.copy()
    g = int(np.argmin(pbest_f))
    gbest_x, gbest_f = pbest_x[g].copy(), float(pbest_f[g])
    initial_x, initial_f = gbest_x.copy(), gbest_f

    hist = _History(d)
    w_hist: list[float] = []
    c1_hist: list[float] = []
    c2_hist: list[float] = []

    def build(nit, message, success):
        return OptimizeResult(
            x=gbest_x, fun=gbest_f, nit=nit, nfev=evaluate.nfev,
            initial_fun=initial_f, initial_x=initial_x, method="pso", seed=seed,
            rng_state=state0, options=options, message=message, success=success,
            n_nonfinite=evaluate.n_nonfinite,
            extra=dict(w=w_hist, c1=c1_hist, c2=c2_hist),
            **hist.kwargs(),
        )

    # ---- iterations 1..iter_max -----------------------------------------
    nit = 0
    stopped = False
    for it in range(1, iter_max + 1):
        w = inertia_weight(it, iter_max, w1, w2, n_mod)
        c1, c2 = acceleration_coefficients(it, iter_max, c1i, c1f, c2i, c2f)
        r1 = gen.random((n_particles, d))
        r2 = gen.random((n_particles, d))
        v = w * v + c1 * r1 * (pbest_x - x) + c2 * r2 * (gbest_x - x)
        if vmax is not None:
            v = np.clip(v, -vmax, vmax)
        x = x + v
        x, v = _apply_boundary(x, v, lb, ub, boundary)

        f = evaluate(x)
        improved = f < pbest_f
        pbest_x[improved] = x[improved]
        pbest_f[improved] = f[improved]
        g = int(np.argmin(pbest_f))
        if pbest_f[g] < gbest_f:
            gbest_x, gbest_f = pbest_x[g].copy(), float(pbest_f[g])

        nit = it
        w_hist.append(w)
        c1_hist.append(c1)
        c2_hist.append(c2)
        hist.record(gbest_f, gbest_x, evaluate.nfev, f)
        if callback is not None:
            # A stop request after the last iteration changes nothing: success.
            if _call_callback(callback, build(nit, "in progress", True)) and it < iter_max:
                stopped = True
                break

    if stopped:
        return build(nit, f"Stopped by callback after iteration {nit}.", False)
    return build(nit, f"Completed {nit} iterations.", True)
