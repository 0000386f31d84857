"""Sensor and drive-command resolution: the one place that fixes what the bus carries.

Every measured or commanded quantity crosses the bus as a signed integer times a
power-of-two scale, so ``raw * scale`` is exact in float64 and the offline
simulation (which calls :func:`quantize`) and a lock-step HIL run (which decodes
CAN frames) see bit-identical numbers. The CAN database (``fjr_rt/data/fjr.dbc``)
is generated from :data:`SIGNALS`; a test checks that the shipped file agrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .numba_cache import cached_njit


@dataclass(frozen=True)
class SignalResolution:
    """A quantized physical signal.

    name: signal name stem (joint/motor index is appended on the bus).
    unit: SI unit.
    scale: value of one raw count (a power of two), in ``unit``.
    bits: width of the signed raw integer on the bus.
    minimum, maximum: physical range the signal is clamped to, in ``unit``.
    """

    name: str
    unit: str
    scale: float
    bits: int
    minimum: float
    maximum: float

    @property
    def raw_min(self) -> int:
        return int(math.ceil(self.minimum / self.scale))

    @property
    def raw_max(self) -> int:
        return int(math.floor(self.maximum / self.scale))

    def __post_init__(self) -> None:
        exponent = math.log2(self.scale)
        if exponent != round(exponent):
            raise ValueError(f"{self.name}: scale {self.scale} is not a power of two")
        limit = 2 ** (self.bits - 1)
        if not (-limit <= self.raw_min and self.raw_max <= limit - 1):
            raise ValueError(f"{self.name}: range does not fit in {self.bits} signed bits")


#: Joint (link-side) encoder: 2^-20 rad per count (~22.6 bit per turn), +-8 rad.
THETA = SignalResolution("theta", "rad", 2.0**-20, 24, -8.0, 8.0 - 2.0**-20)
#: Rotor (motor-side) encoder: 2^-16 rad per count (~18.6 bit per turn), +-2048 rad.
THETA_M = SignalResolution("theta_m", "rad", 2.0**-16, 28, -2048.0, 2048.0 - 2.0**-16)
#: Armature current sensor: 2^-9 A per count, +-64 A.
CURRENT = SignalResolution("current", "A", 2.0**-9, 16, -64.0, 64.0 - 2.0**-9)
#: Motor voltage command: 2^-9 V per count, clamped to the drive's +-40 V.
VOLTAGE = SignalResolution("voltage", "V", 2.0**-9, 16, -40.0, 40.0)

SIGNALS: dict[str, SignalResolution] = {s.name: s for s in (THETA, THETA_M, CURRENT, VOLTAGE)}


@cached_njit(inline="always")
def quantize(value: float, scale: float, minimum: float, maximum: float) -> float:
    """Round ``value`` to the nearest count (half away from zero) and clamp.

    NaN maps to 0 (a sensor that reads garbage reads zero, never NaN). Branch-free (selects),
    so a loop over simulation lanes vectorizes.
    """
    value = maximum if value > maximum else value
    value = minimum if value < minimum else value
    raw = value / scale
    mag = np.floor(abs(raw) + 0.5)
    raw = mag if raw >= 0.0 else -mag
    return 0.0 if value != value else raw * scale + 0.0  # + 0.0: -0.0 becomes 0.0, as the bus decodes


def quantization_table() -> np.ndarray:
    """(4, 3) array of (scale, minimum, maximum) for theta, theta_m, current, voltage."""
    return np.array(
        [[s.scale, s.minimum, s.maximum] for s in (THETA, THETA_M, CURRENT, VOLTAGE)],
        dtype=np.float64,
    )


#: Row indices into :func:`quantization_table`.
Q_THETA, Q_THETA_M, Q_CURRENT, Q_VOLTAGE = 0, 1, 2, 3


@cached_njit(inline="always")
def measure_lanes(x, q, quant, theta, theta_m, ia, lanes) -> None:
    """Sensor model of each lane: x (N_STATES, L) -> theta, theta_m, ia (2, L), quantized if ``quant``."""
    if quant:
        for j in range(2):
            for lane in range(lanes):
                theta[j, lane] = quantize(x[j, lane], q[Q_THETA, 0], q[Q_THETA, 1], q[Q_THETA, 2])
                theta_m[j, lane] = quantize(x[4 + j, lane], q[Q_THETA_M, 0], q[Q_THETA_M, 1], q[Q_THETA_M, 2])
                ia[j, lane] = quantize(x[8 + j, lane], q[Q_CURRENT, 0], q[Q_CURRENT, 1], q[Q_CURRENT, 2])
    else:
        for j in range(2):
            for lane in range(lanes):
                theta[j, lane] = x[j, lane]
                theta_m[j, lane] = x[4 + j, lane]
                ia[j, lane] = x[8 + j, lane]


@cached_njit
def measure(x: np.ndarray, q: np.ndarray, quant: bool, theta: np.ndarray, theta_m: np.ndarray,
            ia: np.ndarray) -> None:
    """Sensor model: the quantized joint encoder, rotor encoder and current of state x."""
    measure_lanes(np.ascontiguousarray(x).reshape((x.size, 1)), q, quant, theta.reshape((2, 1)),
                  theta_m.reshape((2, 1)), ia.reshape((2, 1)), 1)


@cached_njit(inline="always")
def command_on_bus_lanes(u, q, quant, out, lanes) -> None:
    """The voltage command of each lane (u, out: (2, L)) as the drive receives it."""
    for j in range(2):
        for lane in range(lanes):
            out[j, lane] = quantize(u[j, lane], q[Q_VOLTAGE, 0], q[Q_VOLTAGE, 1], q[Q_VOLTAGE, 2]) \
                if quant else u[j, lane]


@cached_njit
def command_on_bus(u: np.ndarray, q: np.ndarray, quant: bool, out: np.ndarray) -> None:
    """The voltage command as the drive receives it (quantized and clamped like the CAN signal)."""
    command_on_bus_lanes(np.ascontiguousarray(u).reshape((2, 1)), q, quant, out.reshape((2, 1)), 1)
