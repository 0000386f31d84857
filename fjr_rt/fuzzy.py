"""Fuzzy system of the inner loop (docs/model.md §3): membership functions and firing strengths.

Three membership functions per input (N, Z, P), the same for e and de/dt; nine rules
l = 3*iA + iB for A (on e) and B (on de/dt) in (N, Z, P); product inference,
singleton fuzzifier, center-average defuzzifier.
"""

from __future__ import annotations

import numpy as np

from plant_emulator.elementary import exp
from plant_emulator.numba_cache import cached_njit

N_RULES = 9
RULE_LABELS = tuple(f"{a}{b}" for a in "NZP" for b in "NZP")


@cached_njit(inline="always")
def mu_negative(x: float) -> float:
    """zmf(x; -1, 0): 1 for x <= -1, 1 - 2(x+1)^2 on [-1, -0.5], 2x^2 on [-0.5, 0], 0 for x >= 0.

    Branch-free (selects), so a loop over simulation lanes vectorizes; NaN gives 0.
    """
    r = 2.0 * x * x if x <= 0.0 else 0.0
    r = 1.0 - 2.0 * (x + 1.0) ** 2 if x <= -0.5 else r
    return 1.0 if x <= -1.0 else r


@cached_njit(inline="always")
def mu_zero(x: float, sigma: float) -> float:
    """Gaussian exp(-x^2 / (2 sigma^2)); > 0 everywhere in float64 for |x| < ~19 sigma.

    :func:`plant_emulator.elementary.exp` (vectorizes in a loop over lanes; <= 1 ulp of libm)."""
    return exp(-x * x / (2.0 * sigma * sigma))


@cached_njit(inline="always")
def mu_positive(x: float) -> float:
    """smf(x; 0, 1): 0 for x <= 0, 2x^2 on [0, 0.5], 1 - 2(x-1)^2 on [0.5, 1], 1 for x >= 1.

    Branch-free (selects); NaN gives 0.
    """
    r = 1.0 - 2.0 * (x - 1.0) ** 2 if x <= 1.0 else 1.0
    r = 2.0 * x * x if x <= 0.5 else r
    return 0.0 if (x <= 0.0 or x != x) else r


@cached_njit(inline="always")
def firing_strengths_of(e: float, de: float, sigma: float) -> tuple:
    """The normalized firing strengths (xi_0, ..., xi_8) of the rules for inputs e and de/dt.

    The Gaussian underflows to 0 far from zero, but then mu_N or mu_P of the same input is 1,
    so the sum of the weights is >= the product of the two dominant memberships > 0.
    A pure function of scalars: the caller stores the tuple. (Written into an array passed
    in, the same code kept the caller's loop over lanes from vectorizing.) The one
    definition: :func:`firing_strengths` stores it into a (9,) array.
    """
    ma0 = mu_negative(e)
    ma1 = mu_zero(e, sigma)
    ma2 = mu_positive(e)
    mb0 = mu_negative(de)
    mb1 = mu_zero(de, sigma)
    mb2 = mu_positive(de)
    w0 = ma0 * mb0
    w1 = ma0 * mb1
    w2 = ma0 * mb2
    w3 = ma1 * mb0
    w4 = ma1 * mb1
    w5 = ma1 * mb2
    w6 = ma2 * mb0
    w7 = ma2 * mb1
    w8 = ma2 * mb2
    total = w0 + w1 + w2 + w3 + w4 + w5 + w6 + w7 + w8  # in rule order, like a running sum
    return (w0 / total, w1 / total, w2 / total, w3 / total, w4 / total, w5 / total, w6 / total,
            w7 / total, w8 / total)


@cached_njit
def firing_strengths(e: float, de: float, sigma: float, xi: np.ndarray) -> None:
    """Normalized firing strengths xi (9,) of the rules for inputs e and de/dt, in place."""
    s = firing_strengths_of(e, de, sigma)
    for k in range(N_RULES):
        xi[k] = s[k]
