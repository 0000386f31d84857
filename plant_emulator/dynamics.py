"""The plant: two-link flexible-joint arm driven by DC motors (docs/model.md §1), compiled.

One implementation serves the offline simulation, the tuner, the emulator process
and the scipy reference (which calls :func:`derivatives` through a thin wrapper).

Model (per joint i, vector form):
    D(theta) theta'' + C(theta, theta') theta' + g(theta) + tau_d = K (r theta_m - theta)
    J theta_m'' + B theta_m' + r K (r theta_m - theta) = Km Ia
    L Ia' + R Ia + Kb theta_m' = u_motor,   u_motor = sat(u_cmd, +-u_max) + pulse(t)

Integration: classical RK4 with ``substeps`` equal steps per control period, the
commanded voltage held constant over the period (zero-order hold).
"""

from __future__ import annotations

import math

import numpy as np

from .numba_cache import cached_njit
from .params import (
    P_B, P_G, P_GEAR, P_J, P_K, P_KB, P_KM, P_L, P_L1, P_L2, P_M1, P_M2,
    P_PULSE_AMP, P_PULSE_DELAY, P_PULSE_PERIOD, P_PULSE_WIDTH, P_R,
    P_TAU_COS, P_TAU_OMEGA, P_TAU_SIN, P_UMAX, P_ENV_THETA, P_ENV_THETA_M, P_ENV_CURRENT,
    N_STATES,
)


@cached_njit
def voltage_pulse(t: float, p: np.ndarray) -> float:
    """Periodic pulse disturbance at time t (s), V: amplitude while (t - delay) mod period < width*period."""
    amp = p[P_PULSE_AMP]
    if amp == 0.0 or t < p[P_PULSE_DELAY]:
        return 0.0
    period = p[P_PULSE_PERIOD]
    phase = (t - p[P_PULSE_DELAY]) % period
    if phase < p[P_PULSE_WIDTH] * period:
        return amp
    return 0.0


@cached_njit
def motor_voltage(t: float, u_cmd: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Voltage at the motor terminals: drive saturation of the command plus the pulse disturbance."""
    umax = p[P_UMAX]
    d = voltage_pulse(t, p)
    for i in range(2):
        u = u_cmd[i]
        if u > umax:
            u = umax
        elif u < -umax:
            u = -umax
        out[i] = u + d


@cached_njit
def derivatives(t: float, x: np.ndarray, u_motor: np.ndarray, p: np.ndarray, dx: np.ndarray) -> None:
    """State derivative dx = f(t, x, u_motor) (u_motor: voltage at the terminals, V)."""
    th1 = x[0]
    th2 = x[1]
    w1 = x[2]
    w2 = x[3]
    l1 = p[P_L1]
    l2 = p[P_L2]
    m1 = p[P_M1]
    m2 = p[P_M2]
    grav = p[P_G]
    c1 = math.cos(th1)
    c2 = math.cos(th2)
    s2 = math.sin(th2)
    c12 = math.cos(th1 + th2)
    d11 = m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c2)
    d12 = m2 * l2 * l2 + m2 * l1 * l2 * c2
    d22 = m2 * l2 * l2
    h = m2 * l1 * l2 * s2
    # C(theta, dtheta) dtheta with C = [[-h w2, -h (w1 + w2)], [h w1, 0]]
    cw1 = -h * w2 * w1 - h * (w1 + w2) * w2
    cw2 = h * w1 * w1
    g1 = m2 * l2 * grav * c12 + (m1 + m2) * l1 * grav * c1
    g2 = m2 * l2 * grav * c12
    if p[P_TAU_COS] == 0.0 and p[P_TAU_COS + 1] == 0.0 and p[P_TAU_SIN] == 0.0 and p[P_TAU_SIN + 1] == 0.0:
        td1 = 0.0  # no disturbance: skip the two trig calls (same result: 0 cos + 0 sin = 0)
        td2 = 0.0
    else:
        om = p[P_TAU_OMEGA] * t
        cos_om = math.cos(om)
        sin_om = math.sin(om)
        td1 = p[P_TAU_COS] * cos_om + p[P_TAU_SIN] * sin_om
        td2 = p[P_TAU_COS + 1] * cos_om + p[P_TAU_SIN + 1] * sin_om
    # spring torques K (r theta_m - theta)
    k1 = p[P_K]
    k2 = p[P_K + 1]
    r1 = p[P_GEAR]
    r2 = p[P_GEAR + 1]
    sp1 = k1 * (r1 * x[4] - th1)
    sp2 = k2 * (r2 * x[5] - th2)
    rhs1 = sp1 - cw1 - g1 - td1
    rhs2 = sp2 - cw2 - g2 - td2
    det = d11 * d22 - d12 * d12
    dx[0] = w1
    dx[1] = w2
    dx[2] = (d22 * rhs1 - d12 * rhs2) / det
    dx[3] = (d11 * rhs2 - d12 * rhs1) / det
    dx[4] = x[6]
    dx[5] = x[7]
    dx[6] = (p[P_KM] * x[8] - p[P_B] * x[6] - r1 * sp1) / p[P_J]
    dx[7] = (p[P_KM + 1] * x[9] - p[P_B + 1] * x[7] - r2 * sp2) / p[P_J + 1]
    dx[8] = (u_motor[0] - p[P_R] * x[8] - p[P_KB] * x[6]) / p[P_L]
    dx[9] = (u_motor[1] - p[P_R + 1] * x[9] - p[P_KB + 1] * x[7]) / p[P_L + 1]


@cached_njit
def rk4_period_work(x: np.ndarray, u_cmd: np.ndarray, t0: float, ts: float, substeps: int,
                    p: np.ndarray, work: np.ndarray) -> None:
    """:func:`rk4_period` with caller-owned scratch ``work`` (6, N_STATES): no allocation.

    (The six scratch vectors cost ~25 % of the plant's time when allocated per period.)
    """
    h = ts / substeps
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xs = work[4]
    um = work[5, :2]
    for s in range(substeps):
        t = t0 + s * h
        # the pulse is sampled at the substep midpoint: piecewise constant per substep,
        # exact when its edges fall on substep boundaries (they do for the defaults)
        motor_voltage(t + 0.5 * h, u_cmd, p, um)
        derivatives(t, x, um, p, k1)
        for i in range(N_STATES):
            xs[i] = x[i] + 0.5 * h * k1[i]
        derivatives(t + 0.5 * h, xs, um, p, k2)
        for i in range(N_STATES):
            xs[i] = x[i] + 0.5 * h * k2[i]
        derivatives(t + 0.5 * h, xs, um, p, k3)
        for i in range(N_STATES):
            xs[i] = x[i] + h * k3[i]
        derivatives(t + h, xs, um, p, k4)
        for i in range(N_STATES):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@cached_njit
def rk4_period(x: np.ndarray, u_cmd: np.ndarray, t0: float, ts: float, substeps: int, p: np.ndarray) -> None:
    """Advance ``x`` in place by one control period ``ts`` (s) with ``substeps`` RK4 steps, u_cmd held."""
    rk4_period_work(x, u_cmd, t0, ts, substeps, p, np.empty((6, N_STATES)))


@cached_njit
def inside_envelope(x: np.ndarray, p: np.ndarray) -> bool:
    """True when every state is finite and within the configured envelope."""
    for i in range(N_STATES):
        if not math.isfinite(x[i]):
            return False
    for j in range(2):
        if abs(x[j]) > p[P_ENV_THETA]:
            return False
        if abs(x[4 + j]) > p[P_ENV_THETA_M]:
            return False
        if abs(x[8 + j]) > p[P_ENV_CURRENT]:
            return False
    return True


def total_energy(x: np.ndarray, p: np.ndarray) -> float:
    """Total stored energy, J: link and rotor kinetic, spring, gravity, magnetic (1/2 L Ia^2).

    Conserved when R = B = 0, u = 0, tau_d = 0 and Km = Kb.
    """
    th1, th2, w1, w2 = x[0], x[1], x[2], x[3]
    l1, l2, m1, m2, grav = p[P_L1], p[P_L2], p[P_M1], p[P_M2], p[P_G]
    c2 = math.cos(th2)
    d11 = m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c2)
    d12 = m2 * l2 * l2 + m2 * l1 * l2 * c2
    d22 = m2 * l2 * l2
    kinetic_links = 0.5 * (d11 * w1 * w1 + 2.0 * d12 * w1 * w2 + d22 * w2 * w2)
    kinetic_rotors = 0.5 * (p[P_J] * x[6] ** 2 + p[P_J + 1] * x[7] ** 2)
    spring = 0.5 * (p[P_K] * (p[P_GEAR] * x[4] - th1) ** 2 + p[P_K + 1] * (p[P_GEAR + 1] * x[5] - th2) ** 2)
    gravity_pot = (m1 + m2) * l1 * grav * math.sin(th1) + m2 * l2 * grav * math.sin(th1 + th2)
    magnetic = 0.5 * (p[P_L] * x[8] ** 2 + p[P_L + 1] * x[9] ** 2)
    return kinetic_links + kinetic_rotors + spring + gravity_pot + magnetic
