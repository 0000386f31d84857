"""Real-coded genetic algorithm, the GA baseline of docs/model.md §5 (written plainly).

The paper gives no operators; this is a standard elitist real-coded GA:
tournament selection, simulated-binary (SBX, bounded) or blend (BLX-α)
crossover, polynomial (bounded) or Gaussian mutation, elitism.

Generation numbering and budget
-------------------------------
Generation 0 is the evaluation of the initial population (not counted in
``nit``, no history row). Generations ``1 .. generations`` each create and
evaluate exactly ``population`` children, so

    nfev = population * (generations + 1)

— the same budget as :func:`~fjr_rt.tuning.minimize_pso` with
``n_particles = population`` and ``iter_max = generations``. Elites are carried
over with their known cost and are not re-evaluated.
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

__all__ = ["minimize_ga", "CROSSOVERS", "MUTATIONS"]

CROSSOVERS = ("sbx", "blend")
MUTATIONS = ("polynomial", "gaussian")


def _tournament(gen, costs, n_select, k):
    """Indices of ``n_select`` winners of size-``k`` tournaments (with replacement)."""
    contenders = gen.integers(0, costs.size, size=(n_select, k))
    winner_col = np.argmin(costs[contenders], axis=1)  # first drawn wins ties
    return contenders[np.arange(n_select), winner_col]


def _sbx(gen, p1, p2, lb, ub, eta, prob, var_prob=0.5):
    """Bounded simulated binary crossover (Deb & Agrawal 1995; NSGA-II code form).

    Per pair: crossover with probability ``prob``; inside a crossing pair each
    variable takes part with probability ``var_prob`` (0.5), and the two
    resulting values are swapped between the children with probability 0.5.
    Random draws (always all of them, fixed order): pair mask (n,), variable
    mask (n, d), u (n, d), swap mask (n, d).
    """
    n, d = p1.shape
    do_pair = gen.random(n) < prob
    do_var = gen.random((n, d)) < var_prob
    u = gen.random((n, d))
    swap = gen.random((n, d)) < 0.5

    y1 = np.minimum(p1, p2)
    y2 = np.maximum(p1, p2)
    diff = y2 - y1
    active = do_pair[:, None] & do_var & (diff > 1e-14)
    safe = np.where(active, diff, 1.0)
    e1 = 1.0 / (eta + 1.0)

    def betaq(beta):
        alpha = 2.0 - beta ** (-(eta + 1.0))
        ua = u * alpha
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(u <= 1.0 / alpha, ua ** e1, (1.0 / (2.0 - ua)) ** e1)

    bq1 = betaq(1.0 + 2.0 * (y1 - lb) / safe)
    bq2 = betaq(1.0 + 2.0 * (ub - y2) / safe)
    c1 = np.clip(0.5 * ((y1 + y2) - bq1 * diff), lb, ub)
    c2 = np.clip(0.5 * ((y1 + y2) + bq2 * diff), lb, ub)
    a = np.where(swap, c2, c1)
    b = np.where(swap, c1, c2)
    return np.where(active, a, p1), np.where(active, b, p2)


def _blend(gen, p1, p2, lb, ub, alpha, prob):
    """BLX-α: each child variable ~ U[min - αI, max + αI], I = |p1 - p2|, clipped.

    Draws: pair mask (n,), u1 (n, d), u2 (n, d).
    """
    n, d = p1.shape
    do_pair = gen.random(n) < prob
    u1 = gen.random((n, d))
    u2 = gen.random((n, d))
    lo = np.minimum(p1, p2)
    span = np.abs(p1 - p2)
    base, width = lo - alpha * span, (1.0 + 2.0 * alpha) * span
    c1 = np.clip(base + u1 * width, lb, ub)
    c2 = np.clip(base + u2 * width, lb, ub)
    m = do_pair[:, None]
    return np.where(m, c1, p1), np.where(m, c2, p2)


def _polynomial_mutation(gen, x, lb, ub, eta, prob):
    """Bounded polynomial mutation (Deb & Goyal 1996; NSGA-II code form).

    Each variable mutates with probability ``prob``. Draws: mask (n, d), u (n, d).
    """
    n, d = x.shape
    mask = gen.random((n, d)) < prob
    u = gen.random((n, d))
    span = ub - lb
    d1 = (x - lb) / span
    d2 = (ub - x) / span
    p = 1.0 / (eta + 1.0)
    lo = u < 0.5
    val_lo = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - d1) ** (eta + 1.0)
    val_hi = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * (1.0 - d2) ** (eta + 1.0)
    dq = np.where(lo, val_lo ** p - 1.0, 1.0 - val_hi ** p)
    y = np.clip(x + dq * span, lb, ub)
    return np.where(mask, y, x)


def _gaussian_mutation(gen, x, lb, ub, scale, prob):
    """Gaussian mutation: ``x + N(0, (scale (high - low))^2)`` per mutated variable,
    clipped to the box. Draws: mask (n, d), z (n, d)."""
    n, d = x.shape
    mask = gen.random((n, d)) < prob
    z = gen.standard_normal((n, d))
    y = np.clip(x + z * scale * (ub - lb), lb, ub)
    return np.where(mask, y, x)


def minimize_ga(
    fun: Callable[[np.ndarray], np.ndarray],
    bounds,
    *,
    population: int = 20,
    generations: int = 100,
    elite: int = 2,
    tournament: int = 3,
    crossover: str = "sbx",
    crossover_prob: float = 0.9,
    eta_c: float = 15.0,
    blend_alpha: float = 0.5,
    mutation: str = "polynomial",
    mutation_prob: float | None = None,
    eta_m: float = 20.0,
    mutation_scale: float = 0.1,
    rng=None,
    callback: Callable[[OptimizeResult], bool | None] | None = None,
    init_positions=None,
    nonfinite_penalty: float = DEFAULT_NONFINITE_PENALTY,
) -> OptimizeResult:
    """Minimize a population objective over a box with an elitist real-coded GA.

    Parameters
    ----------
    fun : callable ``f(X) -> costs``
        Same contract as for :func:`~fjr_rt.tuning.minimize_pso`: ``X`` is a
        read-only ``(k, d)`` array (``k = population`` every call), return ``k``
        finite costs (penalty for failures), deterministic, no randomness of its
        own. NaN/±inf are replaced by ``nonfinite_penalty`` defensively.
    bounds : sequence of ``(low, high)`` or ``scipy.optimize.Bounds``
    population, generations : int
        ``nfev = population * (generations + 1)``.
    elite : int
        Number of best individuals copied unchanged into the next generation
        (``0 <= elite < population``).
    tournament : int
        Tournament size for parent selection (contenders drawn uniformly with
        replacement; the lowest cost wins, first drawn on ties).
    crossover : {"sbx", "blend"}
        ``"sbx"``: bounded simulated binary crossover with distribution index
        ``eta_c`` (each variable of a crossing pair takes part with probability
        0.5; the children's values are swapped with probability 0.5).
        ``"blend"``: BLX-α with ``blend_alpha``, clipped to the box.
    crossover_prob : float
        Probability that a parent pair is crossed (else the children are copies).
    mutation : {"polynomial", "gaussian"}
        ``"polynomial"``: bounded polynomial mutation with index ``eta_m``.
        ``"gaussian"``: additive ``N(0, (mutation_scale (high - low))^2)``, clipped.
    mutation_prob : float or None
        Per-variable mutation probability; default ``1/d``.
    rng, callback, init_positions, nonfinite_penalty
        As for :func:`~fjr_rt.tuning.minimize_pso` (``init_positions`` seeds the
        first rows of the initial population).

    Algorithm
    ---------
    Generation 0: population ``~ U[low, high)`` (draw of shape
    ``(population, d)``), evaluate.
    Generation ``g = 1..generations``:

    1. select ``2 * ceil(population / 2)`` parents by tournament;
    2. pair them consecutively (1st with 2nd, 3rd with 4th, ...), cross each
       pair, keep the first ``population`` children;
    3. mutate every child;
    4. evaluate the ``population`` children;
    5. next population = the ``elite`` best of the current population plus the
       ``population - elite`` best children (stable sort: earlier index wins
       ties).

    The result's ``x``/``fun`` is the best individual ever evaluated; with
    ``elite >= 1`` it is always in the population.
    """
    lb, ub = _parse_bounds(bounds)
    d = lb.size
    population = int(population)
    generations = int(generations)
    elite = int(elite)
    tournament = int(tournament)
    if population < 2:
        raise ValueError("population must be >= 2")
    if generations < 1:
        raise ValueError("generations must be >= 1")
    if not 0 <= elite < population:
        raise ValueError("elite must satisfy 0 <= elite < population")
    if tournament < 1:
        raise ValueError("tournament must be >= 1")
    if crossover not in CROSSOVERS:
        raise ValueError(f"crossover must be one of {CROSSOVERS}, got {crossover!r}")
    if mutation not in MUTATIONS:
        raise ValueError(f"mutation must be one of {MUTATIONS}, got {mutation!r}")
    if not 0.0 <= crossover_prob <= 1.0:
        raise ValueError("crossover_prob must be in [0, 1]")
    if mutation_prob is None:
        mutation_prob = 1.0 / d
    if not 0.0 <= mutation_prob <= 1.0:
        raise ValueError("mutation_prob must be in [0, 1]")

    gen, seed, state0 = _make_rng(rng)
    evaluate = _Evaluator(fun, nonfinite_penalty)
    span = ub - lb
    options = dict(
        population=population, generations=generations, elite=elite,
        tournament=tournament, crossover=crossover, crossover_prob=crossover_prob,
        eta_c=eta_c, blend_alpha=blend_alpha, mutation=mutation,
        mutation_prob=mutation_prob, eta_m=eta_m, mutation_scale=mutation_scale,
        nonfinite_penalty=nonfinite_penalty,
        bounds=np.column_stack([lb, ub]).tolist(),
        init_positions=None if init_positions is None else np.asarray(init_positions, float).tolist(),
    )

    # ---- generation 0 -------------------------------------------------------
    pop = lb + span * gen.random((population, d))
    if init_positions is not None:
        p0 = np.atleast_2d(np.asarray(init_positions, dtype=float))
        if p0.shape[1] != d or p0.shape[0] > population:
            raise ValueError(f"init_positions must have shape (k<={population}, {d})")
        if np.any(p0 < lb) or np.any(p0 > ub) or not np.all(np.isfinite(p0)):
            raise ValueError("init_positions must lie inside the box")
        pop[: p0.shape[0]] = p0
    cost = evaluate(pop)
    b = int(np.argmin(cost))
    best_x, best_f = pop[b].copy(), float(cost[b])
    initial_x, initial_f = best_x.copy(), best_f

    hist = _History(d)
    n_pairs = (population + 1) // 2

    def build(nit, message, success):
        return OptimizeResult(
            x=best_x, fun=best_f, nit=nit, nfev=evaluate.nfev,
            initial_fun=initial_f, initial_x=initial_x, method="ga", seed=seed,
            rng_state=state0, options=options, message=message, success=success,
            n_nonfinite=evaluate.n_nonfinite, **hist.kwargs(),
        )

    nit = 0
    stopped = False
    for g in range(1, generations + 1):
        idx = _tournament(gen, cost, 2 * n_pairs, tournament)
        p1, p2 = pop[idx[0::2]], pop[idx[1::2]]
        if crossover == "sbx":
            c1, c2 = _sbx(gen, p1, p2, lb, ub, eta_c, crossover_prob)
        else:
            c1, c2 = _blend(gen, p1, p2, lb, ub, blend_alpha, crossover_prob)
        children = np.empty((2 * n_pairs, d))
        children[0::2], children[1::2] = c1, c2
        children = children[:population]
        if mutation == "polynomial":
            children = _polynomial_mutation(gen, children, lb, ub, eta_m, mutation_prob)
        else:
            children = _gaussian_mutation(gen, children, lb, ub, mutation_scale, mutation_prob)

        child_cost = evaluate(children)
        cb = int(np.argmin(child_cost))
        if child_cost[cb] < best_f:
            best_x, best_f = children[cb].copy(), float(child_cost[cb])

        keep_e = np.argsort(cost, kind="stable")[:elite]
        keep_c = np.argsort(child_cost, kind="stable")[: population - elite]
        pop = np.concatenate([pop[keep_e], children[keep_c]])
        cost = np.concatenate([cost[keep_e], child_cost[keep_c]])

        nit = g
        hist.record(best_f, best_x, evaluate.nfev, child_cost)
        if callback is not None:
            if _call_callback(callback, build(nit, "in progress", True)) and g < generations:
                stopped = True
                break

    if stopped:
        return build(nit, f"Stopped by callback after generation {nit}.", False)
    return build(nit, f"Completed {nit} generations.", True)
