"""Branch-free sine and cosine for the compiled kernels (one definition for every caller).

Why not ``math.sin``/``math.cos``: inside a loop over simulation lanes LLVM can only
vectorize a call to libm's sin/cos through a vector math library (Intel SVML), and the
llvmlite wheels from the package index are not built with numba's SVML patch
(``numba -s``: "llvmlite Using SVML Patched LLVM: False", even with intel-cmplr-lib-rt
installed), so every libm call stays scalar. These functions are plain float64
arithmetic with selects, which LLVM vectorizes, and the scalar kernels call the same
code, so the scalar and the batch closed loops compute identical numbers.

Method (fdlibm's, the algorithm behind most libms): round x 2/pi to the nearest integer
n, reduce r = x - n pi/2 with pi/2 split in three parts (Cody-Waite; exact products for
|n| < 2^29, i.e. |x| < 8e8), then the fdlibm minimax kernels on |r| <= pi/4 and the
quadrant n mod 4 picks sign and function. Error <= 1 ulp for |x| <= 1e3, <= 2 ulp for
|x| <= 1e5 (checked against libm in tests/test_trig.py); NaN and +-inf give NaN.
"""

from __future__ import annotations

from .numba_cache import cached_njit

_TWO_OVER_PI = 6.36619772367581382433e-01
# pi/2 = _PIO2_1 + _PIO2_2 + _PIO2_3 (each with trailing zero bits: n * _PIO2_k exact)
_PIO2_1 = 1.57079625129699707031e+00
_PIO2_2 = 7.54978941586159635336e-08
_PIO2_3 = 5.39030285815811905290e-15
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (y + _ROUND) - _ROUND rounds y to an integer

# fdlibm __kernel_sin / __kernel_cos coefficients on [-pi/4, pi/4]
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@cached_njit(inline="always")
def sin_cos(x: float) -> tuple[float, float]:
    """(sin x, cos x) of x in radians, both from one argument reduction."""
    n = (x * _TWO_OVER_PI + _ROUND) - _ROUND
    r = ((x - n * _PIO2_1) - n * _PIO2_2) - n * _PIO2_3
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6))))))
    # quadrant n mod 4 (n integral; n / 4 is exact, its floor by rounding n/4 - 3/8)
    quarter = n * 0.25
    q = n - 4.0 * ((quarter - 0.375 + _ROUND) - _ROUND)
    sin_x = s if q == 0.0 else (c if q == 1.0 else (-s if q == 2.0 else -c))
    cos_x = c if q == 0.0 else (-s if q == 1.0 else (-c if q == 2.0 else s))
    if x != x or abs(x) == float("inf"):
        sin_x = x - x
        cos_x = x - x
    return sin_x, cos_x
