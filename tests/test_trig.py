"""plant_emulator.trig.sin_cos (the plant's branch-free sine/cosine) against libm."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant_emulator.numba_cache import cached_njit
from plant_emulator.trig import sin_cos


@cached_njit
def _eval(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.size):
        s[i], c[i] = sin_cos(x[i])
    return s, c


def _ulps(got, ref):
    return np.abs(got - ref) / np.spacing(np.abs(ref))


@pytest.mark.parametrize("limit, max_ulp", [(1.0, 1), (10.0, 1), (1e3, 1), (1e5, 2)])
def test_within_an_ulp_or_two_of_libm(limit, max_ulp):
    x = np.random.default_rng(int(limit)).uniform(-limit, limit, 200_000)
    s, c = _eval(x)
    assert _ulps(s, np.sin(x)).max() <= max_ulp
    assert _ulps(c, np.cos(x)).max() <= max_ulp


def test_octant_edges_absolute_error():
    # near k pi the result is tiny and its ulp tinier: the reduction's absolute error counts
    x = np.arange(-64, 65) * (math.pi / 4)
    s, c = _eval(x)
    assert np.abs(s - np.sin(x)).max() <= 1e-28 + 2.3e-16 * np.abs(np.sin(x)).max()
    assert np.abs(c - np.cos(x)).max() <= 1e-28 + 2.3e-16 * np.abs(np.cos(x)).max()


def test_special_values():
    s, c = _eval(np.array([np.nan, np.inf, -np.inf, 0.0, 1e-300]))
    assert np.isnan(s[:3]).all() and np.isnan(c[:3]).all()
    assert s[3] == 0.0 and c[3] == 1.0
    assert s[4] == 1e-300 and c[4] == 1.0
