"""Fuzzy system of docs/model.md §3: membership functions against their closed forms, continuity
at the knots, normalized firing strengths (hypothesis) and the rule numbering l = 3 iA + iB."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fjr_rt.fuzzy import (
    N_RULES, RULE_LABELS, firing_strengths, mu_negative, mu_positive, mu_zero,
)

SIGMA = 0.5
KNOTS = (-1.0, -0.5, 0.0, 0.5, 1.0)


# ---- closed forms, written out from docs/model.md §3 (vectorized, independent of the kernel) ----
@np.errstate(over="ignore")
def zmf(x):
    x = np.asarray(x, dtype=float)
    return np.select(
        [x <= -1.0, x <= -0.5, x <= 0.0],
        [np.ones_like(x), 1.0 - 2.0 * (x + 1.0) ** 2, 2.0 * x**2],
        default=0.0,
    )


@np.errstate(over="ignore")
def smf(x):
    x = np.asarray(x, dtype=float)
    return np.select(
        [x <= 0.0, x <= 0.5, x <= 1.0],
        [np.zeros_like(x), 2.0 * x**2, 1.0 - 2.0 * (x - 1.0) ** 2],
        default=1.0,
    )


@np.errstate(over="ignore")
def gauss(x):
    return np.exp(-np.asarray(x, dtype=float) ** 2 / (2.0 * SIGMA**2))


MEMBERSHIPS = {
    "N": (lambda x: mu_negative(x), zmf),
    "Z": (lambda x: mu_zero(x, SIGMA), gauss),
    "P": (lambda x: mu_positive(x), smf),
}

GRID = np.concatenate([np.linspace(-3.0, 3.0, 6001), np.array(KNOTS),
                       np.array([-1e300, -1e6, -1e-300, 0.0, 1e-300, 1e6, 1e300])])


@pytest.mark.parametrize("name", list(MEMBERSHIPS))
def test_membership_matches_closed_form(name):
    kernel, closed = MEMBERSHIPS[name]
    # numpy scalars: (x + 1) ** 2 at |x| = 1e300 is inf, as compiled; a Python float would raise
    # OverflowError when the kernels run as plain Python (NUMBA_DISABLE_JIT=1, tools/mutate.py)
    got = np.array([kernel(x) for x in GRID])
    np.testing.assert_allclose(got, closed(GRID), rtol=0, atol=1e-15)


def test_membership_spot_values():
    # hand-computed points, one in each quadratic piece
    assert mu_negative(-0.75) == pytest.approx(1.0 - 2.0 * 0.0625, abs=1e-15)  # 0.875
    assert mu_negative(-0.25) == pytest.approx(0.125, abs=1e-15)
    assert mu_positive(0.25) == pytest.approx(0.125, abs=1e-15)
    assert mu_positive(0.75) == pytest.approx(0.875, abs=1e-15)
    assert mu_negative(-0.5) == pytest.approx(0.5, abs=1e-15)
    assert mu_positive(0.5) == pytest.approx(0.5, abs=1e-15)
    assert mu_zero(0.5, SIGMA) == pytest.approx(math.exp(-0.5), abs=1e-15)
    assert mu_zero(0.0, SIGMA) == 1.0
    # the paper's printed typo 1 - 2(x - 1)^2 for mu_N would give -3.5 at x = -0.5
    assert 0.0 <= mu_negative(-0.5) <= 1.0


@pytest.mark.parametrize("name", list(MEMBERSHIPS))
@pytest.mark.parametrize("knot", KNOTS)
def test_membership_continuous_at_knots(name, knot):
    kernel, _ = MEMBERSHIPS[name]
    at = kernel(knot)
    for eps in (1e-9, 1e-12, 0.0):
        left = kernel(np.nextafter(knot - eps, -np.inf))
        right = kernel(np.nextafter(knot + eps, np.inf))
        assert abs(left - at) <= 1e-8 if eps else abs(left - at) <= 1e-12
        assert abs(right - at) <= 1e-8 if eps else abs(right - at) <= 1e-12


@pytest.mark.parametrize("name", ["N", "P"])
def test_membership_monotone_and_bounded(name):
    kernel, _ = MEMBERSHIPS[name]
    values = np.array([kernel(float(x)) for x in np.linspace(-2, 2, 4001)])
    assert values.min() >= 0.0 and values.max() <= 1.0
    steps = np.diff(values)
    assert (steps <= 1e-15).all() if name == "N" else (steps >= -1e-15).all()


def _xi(e, de):
    xi = np.empty(N_RULES)
    firing_strengths(e, de, SIGMA, xi)
    return xi


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(e=finite, de=finite)
@example(e=1e300, de=1e300)
@example(e=-1e300, de=1e300)
@example(e=1e300, de=-1e300)
@example(e=-1e300, de=-1e300)
@example(e=5e-324, de=-5e-324)
@example(e=0.0, de=0.0)
@example(e=-1.0, de=1.0)
@example(e=1.7976931348623157e308, de=-1.7976931348623157e308)
def test_firing_strengths_normalized(e, de):
    xi = _xi(e, de)
    assert np.isfinite(xi).all()
    assert (xi >= 0.0).all() and (xi <= 1.0).all()
    assert abs(xi.sum() - 1.0) <= 1e-12


@settings(max_examples=200, deadline=None)
@given(e=st.floats(-3, 3), de=st.floats(-3, 3))
def test_firing_strengths_are_normalized_products(e, de):
    """xi_l = mu_A(e) mu_B(de) / sum, A = l // 3 on e, B = l % 3 on de (product inference)."""
    ma = np.array([zmf(e), gauss(e), smf(e)], dtype=float)
    mb = np.array([zmf(de), gauss(de), smf(de)], dtype=float)
    w = np.outer(ma, mb).ravel()
    np.testing.assert_allclose(_xi(e, de), w / w.sum(), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("ia", range(3))
@pytest.mark.parametrize("ib", range(3))
def test_rule_index_is_3_iA_plus_iB(ia, ib):
    # far from zero the Gaussian underflows: the input is purely N (-50), Z (0) or P (+50)
    pure = (-50.0, 0.0, 50.0)
    xi = _xi(pure[ia], pure[ib])
    expected = np.zeros(N_RULES)
    expected[3 * ia + ib] = 1.0
    np.testing.assert_array_equal(xi, expected)
    assert RULE_LABELS[3 * ia + ib] == "NZP"[ia] + "NZP"[ib]


def test_rule_mapping_is_not_transposed():
    # e negative and de positive must fire rule NP (l = 2), not PN (l = 6)
    xi = _xi(-0.8, 0.8)
    assert xi[2] > xi[6] + 0.1
    assert xi[RULE_LABELS.index("NP")] == xi[2]
