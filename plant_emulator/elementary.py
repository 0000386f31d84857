"""A branch-free exponential for the compiled kernels (one definition for every caller).

Why not ``math.exp``: as for sine and cosine (:mod:`plant_emulator.trig`), LLVM can only
vectorize a libm call inside a loop over simulation lanes through Intel SVML, which the
llvmlite wheels from the package index do not support, so each lane kept a scalar libm
call (the fuzzy controller's Gaussians: ~75 ns per period and lane, the largest piece of
the batch kernel after the plant). :func:`exp` is float64 arithmetic, selects, one integer
shift and two bit casts, all of which LLVM vectorizes (AVX2: 4 lanes per instruction), and
the scalar kernels call the same code, so the scalar and the batch closed loops, the
real-time controller and the tuner compute identical numbers.

Method (fdlibm's ``e_exp.c``): k = round(x / ln 2), r = x - k ln 2 with ln 2 split in two
parts (k ln2_hi exact for |k| < 2^11), exp(r) from fdlibm's rational approximation on
|r| <= ln2 / 2, then the result times 2^k built from its bits. 2^k is applied as
2^k1 2^k2 (k1 = floor(k / 2)) so that every factor is a normal number: exact except in the
subnormal range (|x| > 708), where the last product rounds once. Error <= 1 ulp of libm's
result for normal results (tests/test_elementary.py); exp(0) = 1 exactly; x > 709.78 gives
+inf, x < -745.13 gives 0, NaN gives NaN, as libm.
"""

from __future__ import annotations

import struct

import numba
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from .numba_cache import cached_njit

_INV_LN2 = 1.44269504088896338700e+00
_LN2_HI = 6.93147180369123816490e-01  # trailing zero bits: k * _LN2_HI exact for |k| < 2^11
_LN2_LO = 1.90821492927058770002e-10
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (y + _ROUND) - _ROUND rounds y to an integer
_TWO52 = 4503599627370496.0  # 2^52: for an integer 0 <= v < 2^52, the bits of v + 2^52 end in v
# fdlibm's coefficients of R(r^2) on [-ln2/2, ln2/2]
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08
_OVERFLOW = 7.09782712893383973096e+02  # above: +inf
_UNDERFLOW = -7.45133219101941108420e+02  # below: 0


@intrinsic
def _bits_of(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64 (an LLVM bitcast)."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _float_of(typingctx, bits):
    """The float64 whose IEEE-754 bits are the int64 ``bits`` (an LLVM bitcast)."""
    if bits != types.int64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


if getattr(numba.config, "DISABLE_JIT", False):  # NUMBA_DISABLE_JIT=1 (tools/mutate.py): plain Python
    def _bits_of(x):  # type: ignore[no-redef, misc]
        return struct.unpack("<q", struct.pack("<d", x))[0]

    def _float_of(bits):  # type: ignore[no-redef, misc]
        return struct.unpack("<d", struct.pack("<Q", bits & 0xFFFFFFFFFFFFFFFF))[0]


@cached_njit(inline="always")
def _pow2(k: float) -> float:
    """2^k for an integral float k in [-1022, 1023], from its exponent bits."""
    # (intrinsics: called with their value arguments only; numba passes the typing context)
    return _float_of(_bits_of((k + 1023.0) + _TWO52) << 52)  # type: ignore[call-arg]


@cached_njit(inline="always")
def exp(x: float) -> float:
    """e^x (float64), branch-free."""
    ok = x >= _UNDERFLOW and x <= _OVERFLOW  # False for NaN
    xc = x if ok else 0.0
    k = (xc * _INV_LN2 + _ROUND) - _ROUND
    hi = xc - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    k1 = ((k * 0.5 - 0.25) + _ROUND) - _ROUND  # floor(k / 2): k / 2 is integral or half-integral
    e = (y * _pow2(k1)) * _pow2(k - k1)
    e = e if ok else (float("inf") if x > _OVERFLOW else 0.0)
    return e if x == x else x
