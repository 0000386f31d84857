"""plant_emulator.elementary.exp (the fuzzy controller's branch-free exponential) against libm."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant_emulator.elementary import exp
from plant_emulator.numba_cache import cached_njit

TINY = 2.2250738585072014e-308  # smallest normal float64


@cached_njit
def _eval(x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = exp(x[i])
    return out


def _libm(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore", under="ignore"):
        return np.exp(x)


@pytest.mark.parametrize("lo, hi", [(-1.0, 1.0), (-40.0, 0.0), (-708.0, 709.0), (-1e-9, 1e-9)])
def test_within_an_ulp_of_libm(lo, hi):
    x = np.random.default_rng(int(abs(lo) * 7 + hi)).uniform(lo, hi, 200_000)
    ref = _libm(x)
    got = _eval(x)
    ulps = np.abs(got - ref) / np.spacing(ref)
    assert ulps.max() <= 1.0, x[np.argmax(ulps)]


def test_the_fuzzy_controllers_arguments():
    # mu_zero's argument -x^2 / (2 sigma^2) over the inputs it meets: exact at 0, 1 ulp elsewhere
    x = -np.square(np.random.default_rng(3).uniform(0.0, 30.0, 100_000)) / (2 * 0.5 ** 2)
    ref = _libm(x)
    got = _eval(x)
    normal = ref >= TINY
    assert (np.abs(got - ref)[normal] <= np.spacing(ref[normal])).all()
    # the subnormal range: one rounding of the last product (libm rounds once too)
    assert (np.abs(got - ref)[~normal] <= 5e-324).all()


def test_special_values_as_libm():
    x = np.array([0.0, -0.0, math.inf, -math.inf, math.nan, 709.78, 709.79, 710.0, 1e300,
                  -745.13, -745.14, -746.0, -1e300])
    got = _eval(x)
    assert got[0] == 1.0 and got[1] == 1.0
    assert got[2] == math.inf and got[3] == 0.0 and math.isnan(got[4])
    assert math.isfinite(got[5]) and abs(got[5] - math.exp(709.78)) <= math.ulp(math.exp(709.78))
    assert (got[6:9] == math.inf).all()
    assert got[9] > 0.0 and abs(got[9] - math.exp(-745.13)) <= 5e-324
    assert (got[10:] == 0.0).all()


def test_the_exact_edges_of_the_finite_range():
    # libm at the thresholds themselves: exp(709.782712893384) is finite (1.797693134862273e308),
    # exp(-745.1332191019411) the smallest subnormal; one ulp beyond either, +inf and 0
    from plant_emulator.elementary import _OVERFLOW, _UNDERFLOW

    x = np.array([_OVERFLOW, _UNDERFLOW, np.nextafter(_OVERFLOW, np.inf), np.nextafter(_UNDERFLOW, -np.inf)])
    got = _eval(x)
    assert got[0] == math.exp(_OVERFLOW) and math.isfinite(got[0]) and got[0] > 1.797e308
    assert got[1] == math.exp(_UNDERFLOW) == 5e-324
    assert got[2] == math.inf and got[3] == 0.0


def test_powers_of_e_at_integers_are_monotone():
    # the 2^k scaling: every integer k from the underflow to the overflow edge
    x = np.arange(-745.0, 710.0)
    got = _eval(x)
    assert (np.diff(got) > 0).all()
    ref = _libm(x)
    normal = ref >= TINY
    assert (np.abs(got - ref)[normal] <= np.spacing(ref[normal])).all()


def test_plain_python_with_the_jit_off_gives_the_same_numbers():
    # tools/mutate.py runs the kernels with NUMBA_DISABLE_JIT=1: the bit casts then fall back
    # to struct, and exp must give what the compiled code gives
    import os
    import subprocess
    import sys

    xs = [-1.5, 0.0, 3.25, -700.0, -745.0, 709.5, -30.125]
    code = ("from plant_emulator.elementary import exp\n"
            f"print(' '.join(repr(exp(x)) for x in {xs!r}))")
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert [float(v) for v in out] == _eval(np.array(xs)).tolist()
