"""Fuzzy system of the inner loop (docs/model.md §3): membership functions and firing strengths.

Three membership functions per input (N, Z, P), the same for e and de/dt; nine rules
l = 3*iA + iB for A (on e) and B (on de/dt) in (N, Z, P); product inference,
singleton fuzzifier, center-average defuzzifier.
"""

from __future__ import annotations

import math

import numpy as np

from plant_emulator.numba_cache import cached_njit

N_RULES = 9
RULE_LABELS = tuple(f"{a}{b}" for a in "NZP" for b in "NZP")


@cached_njit(inline="always")
def mu_negative(x: float) -> float:
    """zmf(x; -1, 0): 1 for x <= -1, 1 - 2(x+1)^2 on [-1, -0.5], 2x^2 on [-0.5, 0], 0 for x >= 0."""
    if x <= -1.0:
        return 1.0
    if x <= -0.5:
        return 1.0 - 2.0 * (x + 1.0) ** 2
    if x <= 0.0:
        return 2.0 * x * x
    return 0.0


@cached_njit(inline="always")
def mu_zero(x: float, sigma: float) -> float:
    """Gaussian exp(-x^2 / (2 sigma^2)); > 0 everywhere in float64 for |x| < ~19 sigma."""
    return math.exp(-x * x / (2.0 * sigma * sigma))


@cached_njit(inline="always")
def mu_positive(x: float) -> float:
    """smf(x; 0, 1): 0 for x <= 0, 2x^2 on [0, 0.5], 1 - 2(x-1)^2 on [0.5, 1], 1 for x >= 1."""
    if x <= 0.0:
        return 0.0
    if x <= 0.5:
        return 2.0 * x * x
    if x <= 1.0:
        return 1.0 - 2.0 * (x - 1.0) ** 2
    return 1.0


@cached_njit
def firing_strengths(e: float, de: float, sigma: float, xi: np.ndarray) -> None:
    """Normalized firing strengths xi (9,) of the rules for inputs e and de/dt, in place.

    The Gaussian underflows to 0 far from zero, but then mu_N or mu_P of the same input is 1,
    so the sum of the weights is >= the product of the two dominant memberships > 0.
    """
    ma0 = mu_negative(e)
    ma1 = mu_zero(e, sigma)
    ma2 = mu_positive(e)
    mb0 = mu_negative(de)
    mb1 = mu_zero(de, sigma)
    mb2 = mu_positive(de)
    total = 0.0
    for a in range(3):
        ma = ma0 if a == 0 else (ma1 if a == 1 else ma2)
        for b in range(3):
            mb = mb0 if b == 0 else (mb1 if b == 1 else mb2)
            w = ma * mb
            xi[3 * a + b] = w
            total += w
    for k in range(N_RULES):
        xi[k] /= total
