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
from .trig import sin_cos


@cached_njit(inline="always")
def pulse_of(t: float, amp: float, delay: float, period: float, width: float) -> float:
    """Periodic pulse disturbance at time t (s), V: amp while (t - delay) mod period < width*period."""
    if amp == 0.0 or t < delay:
        return 0.0
    phase = (t - delay) % period
    if phase < width * period:
        return amp
    return 0.0


@cached_njit
def voltage_pulse(t: float, p: np.ndarray) -> float:
    """:func:`pulse_of` with the packed plant parameters ``p``."""
    return pulse_of(t, p[P_PULSE_AMP], p[P_PULSE_DELAY], p[P_PULSE_PERIOD], p[P_PULSE_WIDTH])


@cached_njit
def motor_voltage(t: float, u_cmd: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Voltage at the motor terminals: drive saturation of the command plus the pulse disturbance."""
    _motor_voltage_lanes(t, u_cmd.reshape((2, 1)), p.reshape((p.size, 1)), out.reshape((2, 1)), 1)


@cached_njit(inline="always")
def _drive(u: float, umax: float, d: float) -> float:
    """The drive's output u clamped to +-umax, plus the pulse d (V)."""
    u = umax if u > umax else u
    u = -umax if u < -umax else u
    return u + d


@cached_njit(inline="always")
def _motor_voltage_lanes(t, u_cmd, p, out, lanes):
    """:func:`motor_voltage` of each lane l (column l of u_cmd (2, L), p (N_PLANT, L), out (2, L)).

    When every lane has the same pulse (the usual case: the Monte Carlo does not draw it),
    the pulse is computed once and the loop over lanes vectorizes; else one pulse per lane
    (its ``%`` is a libm fmod call, which keeps that loop scalar). Same numbers either way.
    """
    same = True
    for lane in range(lanes):
        same = same & (p[P_PULSE_AMP, lane] == p[P_PULSE_AMP, 0]) \
            & (p[P_PULSE_DELAY, lane] == p[P_PULSE_DELAY, 0]) \
            & (p[P_PULSE_PERIOD, lane] == p[P_PULSE_PERIOD, 0]) \
            & (p[P_PULSE_WIDTH, lane] == p[P_PULSE_WIDTH, 0])
    if same:
        d = pulse_of(t, p[P_PULSE_AMP, 0], p[P_PULSE_DELAY, 0], p[P_PULSE_PERIOD, 0], p[P_PULSE_WIDTH, 0])
        for i in range(2):
            for lane in range(lanes):
                out[i, lane] = _drive(u_cmd[i, lane], p[P_UMAX, lane], d)
    else:
        for lane in range(lanes):
            d = pulse_of(t, p[P_PULSE_AMP, lane], p[P_PULSE_DELAY, lane], p[P_PULSE_PERIOD, lane],
                         p[P_PULSE_WIDTH, lane])
            for i in range(2):
                out[i, lane] = _drive(u_cmd[i, lane], p[P_UMAX, lane], d)


@cached_njit(inline="always")
def derivatives_lane(t, x, u_motor, p, dx, lane) -> None:
    """The plant's state derivative of simulation lane ``lane``: dx[:, lane] = f(t, x[:, lane], ...).

    x, dx (N_STATES, L), u_motor (2, L) volts at the terminals, p (N_PLANT_PARAMS, L): lanes
    in the innermost dimension, so a loop over lanes vectorizes (straight-line float64
    arithmetic, no branch, :func:`plant_emulator.trig.sin_cos`). The one definition of the
    dynamics: :func:`derivatives` is its 1-lane case.
    """
    th1 = x[0, lane]
    th2 = x[1, lane]
    w1 = x[2, lane]
    w2 = x[3, lane]
    l1 = p[P_L1, lane]
    l2 = p[P_L2, lane]
    m1 = p[P_M1, lane]
    m2 = p[P_M2, lane]
    grav = p[P_G, lane]
    s1, c1 = sin_cos(th1)
    s2, c2 = sin_cos(th2)
    c12 = c1 * c2 - s1 * s2  # cos(th1 + th2)
    d11 = m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c2)
    d12 = m2 * l2 * l2 + m2 * l1 * l2 * c2
    d22 = m2 * l2 * l2
    h = m2 * l1 * l2 * s2
    # C(theta, dtheta) dtheta with C = [[-h w2, -h (w1 + w2)], [h w1, 0]]
    cw1 = -h * w2 * w1 - h * (w1 + w2) * w2
    cw2 = h * w1 * w1
    g1 = m2 * l2 * grav * c12 + (m1 + m2) * l1 * grav * c1
    g2 = m2 * l2 * grav * c12
    # joint torque disturbance a cos(omega t) + b sin(omega t) (zero when a = b = 0)
    sin_om, cos_om = sin_cos(p[P_TAU_OMEGA, lane] * t)
    td1 = p[P_TAU_COS, lane] * cos_om + p[P_TAU_SIN, lane] * sin_om
    td2 = p[P_TAU_COS + 1, lane] * cos_om + p[P_TAU_SIN + 1, lane] * sin_om
    # spring torques K (r theta_m - theta)
    k1 = p[P_K, lane]
    k2 = p[P_K + 1, lane]
    r1 = p[P_GEAR, lane]
    r2 = p[P_GEAR + 1, lane]
    sp1 = k1 * (r1 * x[4, lane] - th1)
    sp2 = k2 * (r2 * x[5, lane] - th2)
    rhs1 = sp1 - cw1 - g1 - td1
    rhs2 = sp2 - cw2 - g2 - td2
    det = d11 * d22 - d12 * d12
    dx[0, lane] = w1
    dx[1, lane] = w2
    dx[2, lane] = (d22 * rhs1 - d12 * rhs2) / det
    dx[3, lane] = (d11 * rhs2 - d12 * rhs1) / det
    dx[4, lane] = x[6, lane]
    dx[5, lane] = x[7, lane]
    dx[6, lane] = (p[P_KM, lane] * x[8, lane] - p[P_B, lane] * x[6, lane] - r1 * sp1) / p[P_J, lane]
    dx[7, lane] = (p[P_KM + 1, lane] * x[9, lane] - p[P_B + 1, lane] * x[7, lane] - r2 * sp2) / p[P_J + 1, lane]
    dx[8, lane] = (u_motor[0, lane] - p[P_R, lane] * x[8, lane] - p[P_KB, lane] * x[6, lane]) / p[P_L, lane]
    dx[9, lane] = (u_motor[1, lane] - p[P_R + 1, lane] * x[9, lane] - p[P_KB + 1, lane] * x[7, lane]) / p[P_L + 1, lane]


@cached_njit
def derivatives(t: float, x: np.ndarray, u_motor: np.ndarray, p: np.ndarray, dx: np.ndarray) -> None:
    """State derivative dx = f(t, x, u_motor) (u_motor: voltage at the terminals, V)."""
    derivatives_lane(t, np.ascontiguousarray(x).reshape((N_STATES, 1)),
                     np.ascontiguousarray(u_motor).reshape((2, 1)),
                     np.ascontiguousarray(p).reshape((p.size, 1)), dx.reshape((N_STATES, 1)), 0)


@cached_njit(inline="always")
def rk4_lanes(x, u_cmd, t0, ts, substeps, p, work, lanes) -> None:
    """Advance every lane of ``x`` (N_STATES, L) by one control period, u_cmd (2, L) held.

    ``work`` (6, N_STATES, L) is caller-owned scratch; p (N_PLANT_PARAMS, L). Each stage is a
    loop over lanes of :func:`derivatives_lane` (vectorized by LLVM); :func:`rk4_period_work`
    is the 1-lane case, so a lane computes exactly what the scalar kernel computes.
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
        _motor_voltage_lanes(t + 0.5 * h, u_cmd, p, um, lanes)
        for lane in range(lanes):
            derivatives_lane(t, x, um, p, k1, lane)
        for i in range(N_STATES):
            for lane in range(lanes):
                xs[i, lane] = x[i, lane] + 0.5 * h * k1[i, lane]
        for lane in range(lanes):
            derivatives_lane(t + 0.5 * h, xs, um, p, k2, lane)
        for i in range(N_STATES):
            for lane in range(lanes):
                xs[i, lane] = x[i, lane] + 0.5 * h * k2[i, lane]
        for lane in range(lanes):
            derivatives_lane(t + 0.5 * h, xs, um, p, k3, lane)
        for i in range(N_STATES):
            for lane in range(lanes):
                xs[i, lane] = x[i, lane] + h * k3[i, lane]
        for lane in range(lanes):
            derivatives_lane(t + h, xs, um, p, k4, lane)
        for i in range(N_STATES):
            for lane in range(lanes):
                x[i, lane] += h / 6.0 * (k1[i, lane] + 2.0 * k2[i, lane] + 2.0 * k3[i, lane] + k4[i, lane])


@cached_njit
def rk4_period_work(x: np.ndarray, u_cmd: np.ndarray, t0: float, ts: float, substeps: int,
                    p: np.ndarray, work: np.ndarray) -> None:
    """:func:`rk4_period` with caller-owned scratch ``work`` (6, N_STATES): no allocation.

    (The six scratch vectors cost ~25 % of the plant's time when allocated per period.)
    The 1-lane case of :func:`rk4_lanes`.
    """
    rk4_lanes(x.reshape((N_STATES, 1)), np.ascontiguousarray(u_cmd).reshape((2, 1)), t0, ts,
              substeps, p.reshape((p.size, 1)), work.reshape((6, N_STATES, 1)), 1)


@cached_njit
def rk4_period(x: np.ndarray, u_cmd: np.ndarray, t0: float, ts: float, substeps: int, p: np.ndarray) -> None:
    """Advance ``x`` in place by one control period ``ts`` (s) with ``substeps`` RK4 steps, u_cmd held."""
    rk4_period_work(x, u_cmd, t0, ts, substeps, p, np.empty((6, N_STATES)))


@cached_njit(inline="always")
def inside_envelope_lane(x, p, lane) -> bool:
    """True when every state of lane ``lane`` (x (N_STATES, L), p (N_PLANT_PARAMS, L)) is finite and
    within the configured envelope (no early exit: vectorizable)."""
    ok = True
    for i in range(N_STATES):
        v = x[i, lane]
        ok = ok & (v - v == 0.0)  # false for NaN and +-inf
    for j in range(2):
        ok = ok & (abs(x[j, lane]) <= p[P_ENV_THETA, lane])
        ok = ok & (abs(x[4 + j, lane]) <= p[P_ENV_THETA_M, lane])
        ok = ok & (abs(x[8 + j, lane]) <= p[P_ENV_CURRENT, lane])
    return ok


@cached_njit
def inside_envelope(x: np.ndarray, p: np.ndarray) -> bool:
    """True when every state is finite and within the configured envelope."""
    return inside_envelope_lane(np.ascontiguousarray(x).reshape((N_STATES, 1)),
                                np.ascontiguousarray(p).reshape((p.size, 1)), 0)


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
