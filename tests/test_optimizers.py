"""Tests of fjr_rt.tuning: PSO and GA on standard functions, schedules, box,
determinism across evaluation backends, non-finite costs, callback, budget."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import rosen

from fjr_rt.tuning import (
    DEFAULT_NONFINITE_PENALTY,
    OptimizeResult,
    ProcessPoolBackend,
    SerialBackend,
    acceleration_coefficients,
    inertia_weight,
    make_backend,
    minimize_ga,
    minimize_pso,
)
from fjr_rt.tuning.pso import BOUNDARY_RULES, _apply_boundary

BOX3 = [(-5.0, 5.0)] * 3
GAIN_BOX = [(0.0, 600.0), (0.0, 600.0), (0.0, 20.0)]  # docs/model.md §5 (kp, kd, ki)


def sphere(X):
    return np.sum(np.asarray(X) ** 2, axis=1)


def rosenbrock(X):
    X = np.asarray(X)
    return np.sum(100.0 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1.0 - X[:, :-1]) ** 2, axis=1)


class Recorder:
    """Population objective that records every X and checks it is inside the box."""

    def __init__(self, fun, bounds):
        self.fun = fun
        b = np.asarray(bounds, float)
        self.lb, self.ub = b[:, 0], b[:, 1]
        self.calls: list[np.ndarray] = []

    def __call__(self, X):
        X = np.asarray(X)
        assert np.all(np.isfinite(X))
        assert np.all(X >= self.lb), X[(X < self.lb).any(axis=1)]
        assert np.all(X <= self.ub), X[(X > self.ub).any(axis=1)]
        self.calls.append(X.copy())
        return self.fun(X)

    @property
    def rows(self):
        return sum(c.shape[0] for c in self.calls)


# --------------------------------------------------------------------------
# finding minima
# --------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
def test_pso_sphere(seed):
    r = minimize_pso(sphere, BOX3, n_particles=20, iter_max=100, rng=seed)
    assert r.fun < 1e-6
    assert np.all(np.abs(r.x) < 1e-3)
    assert r.success and r.nit == 100


@pytest.mark.parametrize("seed", range(5))
def test_pso_rosenbrock_3d(seed):
    # 40 seeds checked during development: worst f = 6.5e-4 at this budget.
    r = minimize_pso(rosenbrock, BOX3, n_particles=40, iter_max=500, rng=seed)
    assert r.fun < 1e-2
    assert np.allclose(r.x, 1.0, atol=0.2)


@pytest.mark.parametrize("seed", range(5))
def test_ga_sphere(seed):
    # 40 seeds checked: worst f = 2e-8.
    r = minimize_ga(sphere, BOX3, population=30, generations=300, rng=seed)
    assert r.fun < 1e-6
    assert r.success and r.nit == 300


@pytest.mark.parametrize("seed", range(5))
def test_ga_rosenbrock_3d(seed):
    # The GA is much weaker on the curved valley: looser tolerance
    # (40 seeds checked: median 0.04, worst 0.30).
    r = minimize_ga(rosenbrock, BOX3, population=40, generations=500, rng=seed)
    assert r.fun < 0.5


@pytest.mark.parametrize("crossover,mutation", [("blend", "gaussian"), ("sbx", "gaussian"),
                                                ("blend", "polynomial")])
def test_ga_other_operators_sphere(crossover, mutation):
    r = minimize_ga(sphere, BOX3, population=30, generations=200, rng=3,
                    crossover=crossover, mutation=mutation)
    assert r.fun < 1e-3


@pytest.mark.parametrize("boundary", BOUNDARY_RULES)
def test_pso_each_boundary_rule_converges(boundary):
    r = minimize_pso(sphere, BOX3, n_particles=20, iter_max=100, rng=1, boundary=boundary)
    assert r.fun < 1e-6


def test_pso_minimum_on_the_boundary():
    # Minimum outside the box -> best point is the corner of the box.
    f = lambda X: np.sum((np.asarray(X) - np.array([700.0, -50.0, 25.0])) ** 2, axis=1)
    r = minimize_pso(f, GAIN_BOX, n_particles=20, iter_max=100, rng=0)
    np.testing.assert_allclose(r.x, [600.0, 0.0, 20.0])


# --------------------------------------------------------------------------
# schedules
# --------------------------------------------------------------------------

def test_inertia_schedule_first_middle_last_n1():
    # iter numbering: 1..iter_max (see fjr_rt.tuning.pso docstring)
    assert inertia_weight(1, 100) == pytest.approx(0.5 * 0.99 + 0.4)  # 0.895
    assert inertia_weight(50, 100) == pytest.approx(0.65)
    assert inertia_weight(100, 100) == pytest.approx(0.4)
    assert inertia_weight(0, 100) == pytest.approx(0.9)


@pytest.mark.parametrize("n", [2.0, 0.5, 3.0])
def test_inertia_schedule_modulation_index(n):
    for it in (1, 50, 100):
        expected = (0.9 - 0.4) * ((100 - it) / 100) ** n + 0.4
        assert inertia_weight(it, 100, 0.9, 0.4, n) == pytest.approx(expected, abs=1e-15)
    # n > 1 lowers w in mid-run, n < 1 raises it
    w_mid = inertia_weight(50, 100, n=n)
    assert (w_mid < 0.65) if n > 1 else (w_mid > 0.65)


def test_inertia_schedule_n2_literal_values():
    assert inertia_weight(1, 100, n=2.0) == pytest.approx(0.5 * 0.9801 + 0.4)
    assert inertia_weight(50, 100, n=2.0) == pytest.approx(0.5 * 0.25 + 0.4)
    assert inertia_weight(100, 100, n=2.0) == pytest.approx(0.4)


def test_acceleration_schedule_first_middle_last():
    c1, c2 = acceleration_coefficients(1, 100)
    assert (c1, c2) == (pytest.approx(2.48), pytest.approx(0.52))
    c1, c2 = acceleration_coefficients(50, 100)
    assert (c1, c2) == (pytest.approx(1.5), pytest.approx(1.5))
    c1, c2 = acceleration_coefficients(100, 100)
    assert (c1, c2) == (pytest.approx(0.5), pytest.approx(2.5))
    # non-default constants follow the formula
    c1, c2 = acceleration_coefficients(25, 100, c1i=3.0, c1f=1.0, c2i=1.0, c2f=2.0)
    assert c1 == pytest.approx((3.0 - 1.0) * 0.75 + 1.0)
    assert c2 == pytest.approx((1.0 - 2.0) * 0.75 + 2.0)


def test_schedules_vectorised_and_range_checked():
    it = np.arange(1, 11)
    w = inertia_weight(it, 10, n=2.0)
    assert w.shape == (10,) and np.all(np.diff(w) < 0)
    c1, c2 = acceleration_coefficients(it, 10)
    assert np.all(np.diff(c1) < 0) and np.all(np.diff(c2) > 0)
    with pytest.raises(ValueError):
        inertia_weight(11, 10)
    with pytest.raises(ValueError):
        acceleration_coefficients(-1, 10)


def test_schedules_need_a_positive_iter_max_and_take_one():
    """iter_max = 0 (or less) is refused by both schedules with a clear message instead of a 0/0;
    iter_max = 1, a one-iteration run, is valid: the schedules' two ends."""
    for bad in (0, -1, -0.5):
        with pytest.raises(ValueError, match="iter_max must be positive"):
            inertia_weight(0, bad)
        with pytest.raises(ValueError, match="iter_max must be positive"):
            acceleration_coefficients(0, bad)
    assert inertia_weight(0, 1) == pytest.approx(0.9) and inertia_weight(1, 1) == pytest.approx(0.4)
    assert acceleration_coefficients(1, 1) == pytest.approx((0.5, 2.5))
    with pytest.raises(ValueError, match=r"iter must lie in \[0, iter_max=1\]"):
        inertia_weight(1.5, 1)


def test_optimizer_uses_the_schedules_with_documented_numbering():
    r = minimize_pso(sphere, BOX3, n_particles=5, iter_max=100, n_mod=2.0, rng=0)
    it = np.arange(1, 101)
    np.testing.assert_allclose(r.extra["w"], inertia_weight(it, 100, 0.9, 0.4, 2.0), rtol=0, atol=0)
    c1, c2 = acceleration_coefficients(it, 100)
    np.testing.assert_array_equal(r.extra["c1"], c1)
    np.testing.assert_array_equal(r.extra["c2"], c2)
    assert r.extra["w"][-1] == 0.4 and r.extra["c1"][-1] == 0.5 and r.extra["c2"][-1] == 2.5


def _reference_pso(fun, lb, ub, n, iters, seed, w1=0.9, w2=0.4, nm=1.0,
                   c1i=2.5, c1f=0.5, c2i=0.5, c2f=2.5):
    """Independent scalar re-implementation of §5 with the documented draw order
    and the default boundary rule; returns the gbest cost history."""
    rng = np.random.default_rng(seed)
    d = len(lb)
    x = lb + (ub - lb) * rng.random((n, d))
    v = [[0.0] * d for _ in range(n)]
    x = [list(row) for row in x]
    f = [float(fun(np.array([row]))[0]) for row in x]
    pb = [row[:] for row in x]
    pf = f[:]
    g = min(range(n), key=lambda i: (pf[i], i))
    gx, gf = pb[g][:], pf[g]
    hist = []
    for it in range(1, iters + 1):
        w = (w1 - w2) * ((iters - it) / iters) ** nm + w2
        c1 = (c1i - c1f) * (iters - it) / iters + c1f
        c2 = (c2i - c2f) * (iters - it) / iters + c2f
        r1 = rng.random((n, d))
        r2 = rng.random((n, d))
        for i in range(n):
            for j in range(d):
                v[i][j] = (w * v[i][j] + c1 * r1[i, j] * (pb[i][j] - x[i][j])
                           + c2 * r2[i, j] * (gx[j] - x[i][j]))
                x[i][j] = x[i][j] + v[i][j]
                if x[i][j] < lb[j] or x[i][j] > ub[j]:
                    x[i][j] = min(max(x[i][j], lb[j]), ub[j])
                    v[i][j] = 0.0
        for i in range(n):
            fi = float(fun(np.array([x[i]]))[0])
            if fi < pf[i]:
                pf[i], pb[i] = fi, x[i][:]
        g = min(range(n), key=lambda i: (pf[i], i))
        if pf[g] < gf:
            gx, gf = pb[g][:], pf[g]
        hist.append(gf)
    return np.array(hist), np.array(gx)


def test_pso_matches_independent_reference_implementation():
    lb, ub = np.array([-5.0, -5.0, -5.0]), np.array([5.0, 5.0, 5.0])
    h_ref, x_ref = _reference_pso(rosenbrock, lb, ub, n=6, iters=30, seed=11, nm=1.5)
    r = minimize_pso(rosenbrock, BOX3, n_particles=6, iter_max=30, n_mod=1.5, rng=11)
    np.testing.assert_allclose(r.history_fun, h_ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(r.x, x_ref, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------
# box
# --------------------------------------------------------------------------

def _outside_pull(X):
    # minimum far outside the box: the swarm is pushed into the walls hard
    X = np.asarray(X)
    return np.sum((X - np.array([2000.0, -900.0, 77.0])) ** 2, axis=1) + np.sin(X[:, 0])


@pytest.mark.parametrize("boundary", BOUNDARY_RULES)
@pytest.mark.parametrize("v_max_fraction", [None, 0.2])
def test_pso_positions_never_leave_box(boundary, v_max_fraction):
    for fun in (_outside_pull, rosenbrock):
        rec = Recorder(fun, GAIN_BOX)
        r = minimize_pso(rec, GAIN_BOX, n_particles=15, iter_max=60, rng=5,
                         boundary=boundary, v_max_fraction=v_max_fraction,
                         init_velocity_fraction=0.5)
        assert rec.rows == r.nfev == 15 * 61
        lb, ub = np.array(GAIN_BOX).T
        assert np.all(r.history_x >= lb) and np.all(r.history_x <= ub)


@pytest.mark.parametrize("crossover", ["sbx", "blend"])
@pytest.mark.parametrize("mutation", ["polynomial", "gaussian"])
def test_ga_positions_never_leave_box(crossover, mutation):
    for fun in (_outside_pull, rosenbrock):
        rec = Recorder(fun, GAIN_BOX)
        r = minimize_ga(rec, GAIN_BOX, population=15, generations=60, rng=5,
                        crossover=crossover, mutation=mutation, mutation_prob=0.5)
        assert rec.rows == r.nfev == 15 * 61


@settings(max_examples=300, deadline=None)
@example(x=[0.0, 600.0, 20.0], v=[1.0, 1.0, 1.0], rule="reflect")
@example(x=[-1e-300, 600.0000001, 40.0], v=[1.0, -1.0, 1.0], rule="reflect")
@given(
    x=st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3),
    v=st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3),
    rule=st.sampled_from(BOUNDARY_RULES),
)
def test_boundary_rule_property(x, v, rule):
    lb, ub = np.array(GAIN_BOX).T
    x, v = np.array([x]), np.array([v])
    inside = (x >= lb) & (x <= ub)
    x2, v2 = _apply_boundary(x, v, lb, ub, rule)
    assert np.all(x2 >= lb) and np.all(x2 <= ub)
    # components already inside are untouched
    assert np.array_equal(x2[inside], x[inside]) and np.array_equal(v2[inside], v[inside])
    if rule == "clamp_zero_velocity":
        assert np.all(v2[~inside] == 0.0)
    if rule == "clamp":
        assert np.array_equal(v2, v)
    if rule == "reflect":
        assert np.all(np.abs(v2) == np.abs(v))


def test_reflect_simple_cases():
    lb, ub = np.array([0.0]), np.array([10.0])
    for x0 in (0.0, 10.0, 4.0):  # on the wall or inside: untouched
        x, v = _apply_boundary(np.array([[x0]]), np.array([[1.0]]), lb, ub, "reflect")
        assert x[0, 0] == x0 and v[0, 0] == 1.0
    x, v = _apply_boundary(np.array([[12.0]]), np.array([[5.0]]), lb, ub, "reflect")
    assert x[0, 0] == 8.0 and v[0, 0] == -5.0
    x, v = _apply_boundary(np.array([[-3.0]]), np.array([[-4.0]]), lb, ub, "reflect")
    assert x[0, 0] == 3.0 and v[0, 0] == 4.0
    x, v = _apply_boundary(np.array([[23.0]]), np.array([[30.0]]), lb, ub, "reflect")
    assert x[0, 0] == 3.0 and v[0, 0] == 30.0  # two reflections


def test_init_positions_used_and_validated():
    p0 = np.array([[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]])
    rec = Recorder(rosenbrock, BOX3)
    r = minimize_pso(rec, BOX3, n_particles=8, iter_max=3, rng=0, init_positions=p0)
    np.testing.assert_array_equal(rec.calls[0][:2], p0)
    assert r.initial_fun == 0.0 and r.fun == 0.0
    # the rest of the swarm is the same as without init_positions
    rec2 = Recorder(rosenbrock, BOX3)
    minimize_pso(rec2, BOX3, n_particles=8, iter_max=3, rng=0)
    np.testing.assert_array_equal(rec.calls[0][2:], rec2.calls[0][2:])
    with pytest.raises(ValueError):
        minimize_pso(sphere, BOX3, n_particles=8, iter_max=3, init_positions=[[9.0, 0, 0]])
    rg = minimize_ga(rosenbrock, BOX3, population=8, generations=3, rng=0, init_positions=p0)
    assert rg.fun == 0.0


# --------------------------------------------------------------------------
# determinism and backends
# --------------------------------------------------------------------------

def _assert_same(a: OptimizeResult, b: OptimizeResult):
    np.testing.assert_array_equal(a.x, b.x)
    assert a.fun == b.fun and a.nit == b.nit and a.nfev == b.nfev
    np.testing.assert_array_equal(a.history_fun, b.history_fun)
    np.testing.assert_array_equal(a.history_x, b.history_x)
    np.testing.assert_array_equal(a.history_pop_median, b.history_pop_median)


@pytest.mark.parametrize("opt", [minimize_pso, minimize_ga])
def test_same_seed_same_result_different_seed_different(opt):
    kw = dict(n_particles=10, iter_max=40) if opt is minimize_pso else dict(population=10, generations=40)
    a = opt(rosenbrock, BOX3, rng=123, **kw)
    b = opt(rosenbrock, BOX3, rng=123, **kw)
    _assert_same(a, b)
    c = opt(rosenbrock, BOX3, rng=124, **kw)
    assert not np.array_equal(a.history_x, c.history_x)
    assert a.seed == 123 and c.seed == 124
    # a Generator with the same seed, and a replay from the recorded state
    d = opt(rosenbrock, BOX3, rng=np.random.default_rng(123), **kw)
    _assert_same(a, d)
    assert d.seed is None
    g = np.random.default_rng()
    g.bit_generator.state = a.rng_state
    _assert_same(a, opt(rosenbrock, BOX3, rng=g, **kw))


def _rosen_batch(X):
    return np.array([rosen(x) for x in np.asarray(X)])


@pytest.mark.parametrize("opt", [minimize_pso, minimize_ga])
def test_serial_vs_process_pool_identical(opt):
    kw = dict(n_particles=11, iter_max=25) if opt is minimize_pso else dict(population=11, generations=25)
    with SerialBackend(rosen) as ser:
        a = opt(ser, BOX3, rng=7, **kw)
    with ProcessPoolBackend(rosen, 2) as pool:
        b = opt(pool, BOX3, rng=7, **kw)
    with ProcessPoolBackend(_rosen_batch, 2, batch=True) as poolb:
        c = opt(poolb, BOX3, rng=7, **kw)
    vec = opt(rosenbrock, BOX3, rng=7, **kw)  # vectorised numpy objective
    _assert_same(a, b)
    _assert_same(a, c)
    np.testing.assert_allclose(a.history_fun, vec.history_fun, rtol=1e-12)


def test_backends_preserve_order_and_chunking():
    X = np.arange(21.0).reshape(7, 3)
    expected = np.array([rosen(x) for x in X])
    with ProcessPoolBackend(rosen, 3) as pool:
        np.testing.assert_array_equal(pool(X), expected)
        np.testing.assert_array_equal(pool(X[:2]), expected[:2])  # fewer rows than workers
        assert pool(np.zeros((0, 3))).shape == (0,)
    assert isinstance(make_backend(rosen, workers=1), SerialBackend)
    with make_backend(rosen, workers=2) as b:
        assert isinstance(b, ProcessPoolBackend)
        np.testing.assert_array_equal(b(X), expected)


def test_dask_backend_identical_to_serial():
    distributed = pytest.importorskip(
        "dask.distributed",
        reason="!!! dask[distributed] NOT INSTALLED: the cluster backend (DaskBackend) "
               "was NOT tested; install the 'cluster' extra to test it !!!",
    )
    from fjr_rt.tuning import DaskBackend

    kw = dict(n_particles=8, iter_max=10)
    a = minimize_pso(SerialBackend(rosen), BOX3, rng=3, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with DaskBackend(rosen, cluster.scheduler_address) as dask_b:
            b = minimize_pso(dask_b, BOX3, rng=3, **kw)
    _assert_same(a, b)


def test_dask_backend_missing_gives_clear_error(monkeypatch):
    import sys

    from fjr_rt.tuning import DaskBackend

    # make the import fail whether or not the extra is installed
    monkeypatch.setitem(sys.modules, "dask", None)
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError, match="cluster"):
        DaskBackend(rosen, "tcp://127.0.0.1:1")


# --------------------------------------------------------------------------
# non-finite costs, callback, budget, JSON
# --------------------------------------------------------------------------

def _partly_nan(X):
    X = np.asarray(X)
    f = sphere(X - 1.0)
    f = np.where(X[:, 0] < 0.0, np.nan, f)
    f = np.where(X[:, 1] > 3.0, np.inf, f)
    f = np.where(X[:, 2] < -3.0, -np.inf, f)
    return f


@pytest.mark.parametrize("opt", [minimize_pso, minimize_ga])
def test_nonfinite_costs_are_penalised_not_raised(opt):
    kw = dict(n_particles=20, iter_max=60) if opt is minimize_pso else dict(population=20, generations=60)
    with np.errstate(all="ignore"):
        r = opt(_partly_nan, BOX3, rng=2, **kw)
    assert r.n_nonfinite > 0
    assert math.isfinite(r.fun) and r.fun < 1e-2
    assert np.all(np.isfinite(r.history_fun)) and np.all(np.isfinite(r.history_pop_max))
    # everything non-finite: still no exception, the penalty is the best cost
    allnan = lambda X: np.full(len(X), np.nan)
    r = opt(allnan, BOX3, rng=2, **kw)
    assert r.fun == DEFAULT_NONFINITE_PENALTY and r.n_nonfinite == r.nfev
    json.dumps(r.to_dict())


def test_bad_objective_shape_raises():
    with pytest.raises(ValueError, match="shape"):
        minimize_pso(lambda X: np.zeros((len(X), 2)), BOX3, n_particles=4, iter_max=2)
    with pytest.raises(ValueError, match="shape"):
        minimize_ga(lambda X: np.zeros(len(X) + 1), BOX3, population=4, generations=2)


@pytest.mark.parametrize("opt", [minimize_pso, minimize_ga])
def test_nfev_counted_exactly(opt):
    rec = Recorder(sphere, BOX3)
    kw = dict(n_particles=7, iter_max=13) if opt is minimize_pso else dict(population=7, generations=13)
    r = opt(rec, BOX3, rng=0, **kw)
    assert r.nfev == rec.rows == 7 * (13 + 1)
    assert len(rec.calls) == 14 and all(c.shape == (7, 3) for c in rec.calls)
    np.testing.assert_array_equal(r.history_nfev, 7 * (np.arange(1, 14) + 1))
    assert r.history_fun.shape == (13,) and r.history_x.shape == (13, 3)
    assert np.all(np.diff(r.history_fun) <= 0)
    assert r.history_fun[-1] == r.fun and np.array_equal(r.history_x[-1], r.x)
    assert r.initial_fun >= r.history_fun[0]


@pytest.mark.parametrize("opt", [minimize_pso, minimize_ga])
@pytest.mark.parametrize("how", ["return", "raise"])
def test_callback_early_stop(opt, how):
    seen = []

    def cb(partial):
        seen.append((partial.nit, partial.nfev, partial.fun, len(partial.history_fun)))
        if partial.nit == 5:
            if how == "raise":
                raise StopIteration
            return True
        return None

    rec = Recorder(sphere, BOX3)
    kw = dict(n_particles=6, iter_max=50) if opt is minimize_pso else dict(population=6, generations=50)
    r = opt(rec, BOX3, rng=0, callback=cb, **kw)
    assert r.nit == 5 and not r.success and "callback" in r.message
    assert r.nfev == rec.rows == 6 * 6
    assert [s[0] for s in seen] == [1, 2, 3, 4, 5]
    assert [s[1] for s in seen] == [6 * (k + 1) for k in range(1, 6)]
    assert [s[3] for s in seen] == [1, 2, 3, 4, 5]
    assert r.history_fun.shape == (5,)
    # the first 5 iterations are those of the unstopped run
    full = opt(sphere, BOX3, rng=0, **kw)
    np.testing.assert_array_equal(full.history_fun[:5], r.history_fun)


def test_callback_true_on_last_iteration_is_success():
    r = minimize_pso(sphere, BOX3, n_particles=4, iter_max=3, rng=0, callback=lambda p: True)
    assert r.nit == 1 and not r.success
    r = minimize_pso(sphere, BOX3, n_particles=4, iter_max=3, rng=0,
                     callback=lambda p: p.nit == 3)
    assert r.nit == 3 and r.success


@pytest.mark.parametrize("opt", [minimize_pso, minimize_ga])
def test_result_json_roundtrip_and_frozen(opt):
    r = opt(rosenbrock, GAIN_BOX, rng=9, **({"iter_max": 5} if opt is minimize_pso else {"generations": 5}))
    text = json.dumps(r.to_dict())
    r2 = OptimizeResult.from_dict(json.loads(text))
    _assert_same(r, r2)
    assert r2.options == r.options and r2.rng_state == r.rng_state and r2.seed == 9
    assert r2.method == r.method and r2.message == r.message
    for k in r.extra:
        np.testing.assert_array_equal(r.extra[k], r2.extra[k])
    with pytest.raises(Exception):  # noqa: B017 (frozen: whatever the dataclass machinery raises)
        r.fun = 0.0
    with pytest.raises(ValueError):
        r.x[0] = 1.0
    assert r["nfev"] == r.nfev and "history_fun" in r.keys()
    assert r.options["bounds"] == [list(b) for b in GAIN_BOX]


def test_ga_budget_matches_pso():
    g = minimize_ga(rosenbrock, BOX3, population=20, generations=100, rng=4)
    p = minimize_pso(rosenbrock, BOX3, n_particles=20, iter_max=100, rng=4)
    assert g.nfev == p.nfev == 20 * 101
    assert np.all(np.diff(g.history_fun) <= 0) and g.fun <= g.initial_fun


@pytest.mark.parametrize("elite", [0, 1, 3])
def test_ga_next_population_is_the_elites_plus_the_best_children(elite, monkeypatch):
    """Step 5 of the GA, observed from outside: the population each tournament draws from (the
    costs it is given) is the ``elite`` best of the previous population plus the best
    ``population - elite`` children (the objective's calls give both); with elite >= 1 the
    best cost ever evaluated is always in it."""
    import fjr_rt.tuning.ga as ga

    seen: list[np.ndarray] = []
    real = ga._tournament

    def spy(gen, costs, n_select, k):
        seen.append(np.array(costs))
        return real(gen, costs, n_select, k)

    monkeypatch.setattr(ga, "_tournament", spy)
    calls: list[np.ndarray] = []

    def fun(X):
        c = rosenbrock(X)
        calls.append(np.array(c))
        return c

    n, gens = 10, 12
    r = minimize_ga(fun, BOX3, population=n, generations=gens, elite=elite, rng=7)
    assert len(calls) == gens + 1 and len(seen) == gens
    pop = calls[0]
    best = pop.min()
    lost = 0
    for g in range(1, gens + 1):
        np.testing.assert_array_equal(np.sort(seen[g - 1]), np.sort(pop), err_msg=f"generation {g}")
        children = calls[g]
        pop = np.concatenate([np.sort(pop)[:elite], np.sort(children)[: n - elite]])
        best = min(best, children.min())
        lost += pop.min() > best
        if elite:
            assert pop.min() == best, f"generation {g}: the best so far left the population"
    assert r.fun == best
    if not elite:
        assert lost > 0  # the check can see a lost best (it happens without elitism)


def test_invalid_arguments():
    with pytest.raises(ValueError):
        minimize_pso(sphere, [(1.0, 0.0)])
    with pytest.raises(ValueError):
        minimize_pso(sphere, [(0.0, np.inf)])
    with pytest.raises(ValueError):
        minimize_pso(sphere, BOX3, boundary="wrap")
    with pytest.raises(ValueError):
        minimize_ga(sphere, BOX3, elite=20, population=20)
    with pytest.raises(ValueError):
        minimize_ga(sphere, BOX3, crossover="uniform")
    with pytest.raises(TypeError):
        minimize_pso(sphere, BOX3, rng="seed")


def test_reflect_in_a_box_off_zero():
    """The reflect rule folds about the walls of any box (not only one starting at 0)."""
    lb, ub = np.array([2.0]), np.array([12.0])
    for x0, v0, want_x, want_v in ((14.0, 5.0, 10.0, -5.0), (-1.0, -4.0, 5.0, 4.0), (25.0, 30.0, 5.0, 30.0),
                                   (2.0, 1.0, 2.0, 1.0), (12.0, 1.0, 12.0, 1.0)):
        x, v = _apply_boundary(np.array([[x0]]), np.array([[v0]]), lb, ub, "reflect")
        assert (x[0, 0], v[0, 0]) == (want_x, want_v), x0


@pytest.mark.parametrize("rule", BOUNDARY_RULES)
def test_positions_on_the_walls_are_untouched(rule):
    """A component exactly on a wall is inside the closed box: position and velocity stay."""
    lb, ub = np.array([-5.0, 0.0]), np.array([5.0, 20.0])
    x0 = np.array([[-5.0, 20.0], [5.0, 0.0]])
    v0 = np.array([[1.5, -2.0], [3.0, 4.0]])
    x, v = _apply_boundary(x0.copy(), v0.copy(), lb, ub, rule)
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(v, v0)


def test_ga_tournament_winners_are_the_best_drawn_and_any_index_can_win():
    from fjr_rt.tuning.ga import _tournament

    costs = np.arange(10.0)
    gen = np.random.default_rng(5)
    wins = _tournament(gen, costs, 2000, 3)
    counts = np.bincount(wins, minlength=10)
    assert counts[0] > 400 and counts[-1] < 20  # P(best wins) = 0.271, P(worst wins) = 0.001 (k = 3)
    assert np.all(np.diff(counts[:7]) < 0)  # lower cost, more wins
    one = _tournament(np.random.default_rng(6), costs, 5000, 1)  # k = 1: uniform, every index
    assert set(one.tolist()) == set(range(10))


def test_sbx_crosses_about_half_of_the_variables():
    """SBX (var_prob 0.5): in a crossed pair each variable takes part with probability 1/2."""
    from fjr_rt.tuning.ga import _sbx

    gen = np.random.default_rng(8)
    n, d = 4000, 3
    lb, ub = np.full(d, -5.0), np.full(d, 5.0)
    p1, p2 = gen.uniform(-4, 4, (n, d)), gen.uniform(-4, 4, (n, d))
    c1, c2 = _sbx(gen, p1, p2, lb, ub, 15.0, 1.0)
    changed = np.mean((c1 != p1) & (c1 != p2))
    assert 0.45 < changed < 0.55
    assert np.all((c1 >= lb) & (c1 <= ub) & (c2 >= lb) & (c2 <= ub))
    kept = np.mean((c1 == p1) | (c1 == p2))
    assert 0.45 < kept < 0.55
    crossed = (c1 != p1) & (c1 != p2)  # which child gets the upper value: a fair coin
    upper = np.mean(c1[crossed] > 0.5 * (p1 + p2)[crossed])
    assert 0.4 < upper < 0.6


# --------------------------------------------------------------------------
# the GA operators against scalar implementations of their published form
# (same generator, same draws in the order each docstring gives)
# --------------------------------------------------------------------------

def _parents(seed, n=400, d=3):
    """Parents in the box [-1, 3]^d, some near the walls, some equal, some exactly 1e-14 apart."""
    gen = np.random.default_rng(seed)
    lb, ub = np.full(d, -1.0), np.full(d, 3.0)
    p1, p2 = gen.uniform(-1.0, 3.0, (n, d)), gen.uniform(-1.0, 3.0, (n, d))
    p1[:20], p2[:20] = -1.0 + 1e-3 * gen.random((20, d)), 3.0 - 1e-3 * gen.random((20, d))  # at the walls
    p2[20:30] = p1[20:30]  # equal variables: never crossed
    p1[30:40], p2[30:40] = 0.0, 1e-14  # NSGA-II's EPS: a difference of exactly 1e-14 is not crossed
    return p1, p2, lb, ub


def _sbx_scalar(gen, p1, p2, lb, ub, eta, prob, var_prob=0.5):
    """SBX as in Deb's NSGA-II C code (realcross), one variable at a time."""
    n, d = p1.shape
    do_pair, do_var = gen.random(n) < prob, gen.random((n, d)) < var_prob
    u, coin = gen.random((n, d)), gen.random((n, d))
    c1, c2 = p1.copy(), p2.copy()
    for i in range(n):
        for j in range(d):
            if not (do_pair[i] and do_var[i, j] and abs(p1[i, j] - p2[i, j]) > 1e-14):
                continue
            y1, y2 = min(p1[i, j], p2[i, j]), max(p1[i, j], p2[i, j])
            out = []
            for beta, sign in ((1.0 + 2.0 * (y1 - lb[j]) / (y2 - y1), -1.0), (1.0 + 2.0 * (ub[j] - y2) / (y2 - y1), 1.0)):
                alpha = 2.0 - math.pow(beta, -(eta + 1.0))
                r = u[i, j]
                betaq = (math.pow(r * alpha, 1.0 / (eta + 1.0)) if r <= 1.0 / alpha
                         else math.pow(1.0 / (2.0 - r * alpha), 1.0 / (eta + 1.0)))
                out.append(min(max(0.5 * ((y1 + y2) + sign * betaq * (y2 - y1)), lb[j]), ub[j]))
            a, b = out
            c1[i, j], c2[i, j] = (b, a) if coin[i, j] < 0.5 else (a, b)
    return c1, c2


@pytest.mark.parametrize("eta, prob", [(2.0, 0.9), (15.0, 1.0)])
def test_sbx_equals_scalar_nsga2_form(eta, prob):
    """Every child variable as Deb's code computes it (both betaq branches, the spread toward
    each wall, the swap coin); no floating-point warning for the variables that do not cross."""
    import warnings

    from fjr_rt.tuning.ga import _sbx

    p1, p2, lb, ub = _parents(11)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a division by a zero difference would warn
        got = _sbx(np.random.default_rng(3), p1, p2, lb, ub, eta, prob)
    want = _sbx_scalar(np.random.default_rng(3), p1, p2, lb, ub, eta, prob)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15)
    crossed = got[0] != p1
    assert crossed.mean() > 0.2 and crossed[:20].any() and not crossed[20:40].any()


def test_blend_equals_scalar_blx_alpha():
    """BLX-alpha: each child variable uniform on [min - alpha I, max + alpha I], clipped."""
    from fjr_rt.tuning.ga import _blend

    p1, p2, lb, ub = _parents(12)
    alpha, prob = 0.5, 0.8
    c1, c2 = _blend(np.random.default_rng(4), p1, p2, lb, ub, alpha, prob)
    gen = np.random.default_rng(4)
    n, d = p1.shape
    do_pair, u1, u2 = gen.random(n) < prob, gen.random((n, d)), gen.random((n, d))
    for i in range(n):
        for j in range(d):
            if not do_pair[i]:
                assert (c1[i, j], c2[i, j]) == (p1[i, j], p2[i, j])
                continue
            lo, hi = min(p1[i, j], p2[i, j]), max(p1[i, j], p2[i, j])
            a, b = lo - alpha * (hi - lo), hi + alpha * (hi - lo)
            for c, r in ((c1[i, j], u1[i, j]), (c2[i, j], u2[i, j])):
                assert c == pytest.approx(min(max(a + r * (b - a), lb[j]), ub[j]), rel=1e-12, abs=1e-15)
    assert 0.7 < do_pair.mean() < 0.9


def test_polynomial_mutation_equals_scalar_nsga2_form():
    """Polynomial mutation as in Deb's NSGA-II C code (real_mutate_ind), one variable at a time."""
    from fjr_rt.tuning.ga import _polynomial_mutation

    x, _, lb, ub = _parents(13)
    eta, prob = 20.0, 0.3
    y = _polynomial_mutation(np.random.default_rng(5), x, lb, ub, eta, prob)
    gen = np.random.default_rng(5)
    mask, u = gen.random(x.shape) < prob, gen.random(x.shape)
    mut_pow = 1.0 / (eta + 1.0)
    for (i, j), xv in np.ndenumerate(x):
        if not mask[i, j]:
            assert y[i, j] == xv
            continue
        d1, d2, r = (xv - lb[j]) / (ub[j] - lb[j]), (ub[j] - xv) / (ub[j] - lb[j]), u[i, j]
        if r < 0.5:
            deltaq = math.pow(2.0 * r + (1.0 - 2.0 * r) * math.pow(1.0 - d1, eta + 1.0), mut_pow) - 1.0
        else:
            deltaq = 1.0 - math.pow(2.0 * (1.0 - r) + 2.0 * (r - 0.5) * math.pow(1.0 - d2, eta + 1.0), mut_pow)
        assert y[i, j] == pytest.approx(min(max(xv + deltaq * (ub[j] - lb[j]), lb[j]), ub[j]), rel=1e-12, abs=1e-15)
    assert 0.25 < mask.mean() < 0.35


def test_gaussian_mutation_equals_scalar_form():
    """x + N(0, (scale (ub - lb))^2) per mutated variable, clipped to the box."""
    from fjr_rt.tuning.ga import _gaussian_mutation

    x, _, lb, ub = _parents(14)
    lb, ub = lb * np.array([1.0, 2.0, 0.5]), ub * np.array([1.0, 2.0, 0.5])  # spans differ per variable
    x = np.clip(x, lb, ub)
    scale, prob = 0.1, 0.4
    y = _gaussian_mutation(np.random.default_rng(6), x, lb, ub, scale, prob)
    gen = np.random.default_rng(6)
    mask, z = gen.random(x.shape) < prob, gen.standard_normal(x.shape)
    for (i, j), xv in np.ndenumerate(x):
        want = min(max(xv + z[i, j] * scale * (ub[j] - lb[j]), lb[j]), ub[j]) if mask[i, j] else xv
        assert y[i, j] == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert np.any(y == lb) and np.any(y == ub) and 0.35 < mask.mean() < 0.45
