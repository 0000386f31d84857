"""Independent reference for the plant: the §1 equations written as matrices, solved by scipy.

Used only to verify the compiled kernel (tests, benchmarks). The right-hand side is a
second, plain-numpy formulation (D, C, g as matrices, ``np.linalg.solve``), not a
wrapper around the kernel, so a slip in either shows up as a disagreement.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.integrate import solve_ivp

from .params import PlantParams


def matrices(params: PlantParams, theta: np.ndarray, dtheta: np.ndarray):
    """D(theta), C(theta, dtheta), g(theta) of docs/model.md §1."""
    lk = params.links
    l1, l2, m1, m2, grav = lk.l1, lk.l2, lk.m1, lk.m2, lk.g
    c1, c2, s2 = math.cos(theta[0]), math.cos(theta[1]), math.sin(theta[1])
    c12 = math.cos(theta[0] + theta[1])
    h = m2 * l1 * l2 * s2
    D = np.array([
        [m1 * l1**2 + m2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2), m2 * l2**2 + m2 * l1 * l2 * c2],
        [m2 * l2**2 + m2 * l1 * l2 * c2, m2 * l2**2],
    ])
    C = np.array([[-h * dtheta[1], -h * (dtheta[0] + dtheta[1])], [h * dtheta[0], 0.0]])
    g = np.array([m2 * l2 * grav * c12 + (m1 + m2) * l1 * grav * c1, m2 * l2 * grav * c12])
    return D, C, g


def make_rhs(params: PlantParams, voltage: Callable[[float], np.ndarray]):
    """f(t, x) for solve_ivp; ``voltage(t)`` gives the voltage at the motor terminals (V)."""
    eff = params.effective()
    m = eff.motor
    R, Kb, L, J, B, r, K, Km = (np.array(getattr(m, n)) for n in ("R", "Kb", "L", "J", "B", "r", "K", "Km"))
    td = eff.tau_d
    a_cos, a_sin = np.array(td.cos_amplitude), np.array(td.sin_amplitude)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        theta, dtheta, theta_m, dtheta_m, ia = x[0:2], x[2:4], x[4:6], x[6:8], x[8:10]
        D, C, g = matrices(eff, theta, dtheta)
        tau_d = a_cos * math.cos(td.omega * t) + a_sin * math.sin(td.omega * t)
        spring = K * (r * theta_m - theta)
        ddtheta = np.linalg.solve(D, spring - C @ dtheta - g - tau_d)
        ddtheta_m = (Km * ia - B * dtheta_m - r * spring) / J
        dia = (voltage(t) - R * ia - Kb * dtheta_m) / L
        return np.concatenate([dtheta, ddtheta, dtheta_m, ddtheta_m, dia])

    return rhs


def pulse_value(params: PlantParams, t: float) -> float:
    vp = params.voltage_pulse
    if vp.amplitude == 0.0 or t < vp.delay:
        return 0.0
    return vp.amplitude if ((t - vp.delay) % vp.period) < vp.width * vp.period else 0.0


def pulse_edges(params: PlantParams, t0: float, t1: float) -> list[float]:
    """Times in (t0, t1) where the voltage pulse switches."""
    vp = params.voltage_pulse
    if vp.amplitude == 0.0:
        return []
    edges = []
    k = max(0, math.floor((t0 - vp.delay) / vp.period))
    while True:
        start = vp.delay + k * vp.period
        for e in (start, start + vp.width * vp.period):
            if t0 < e < t1:
                edges.append(e)
        if start > t1:
            break
        k += 1
    return sorted(edges)


def integrate_period(params: PlantParams, x: np.ndarray, u_cmd: np.ndarray, t0: float, ts: float,
                     method: str = "Radau", rtol: float = 1e-10, atol: float = 1e-12) -> np.ndarray:
    """Advance x over [t0, t0 + ts] with the command held (drive saturation and pulse applied),
    restarting the solver at each pulse edge so no discontinuity lies inside a solver step."""
    u_sat = np.clip(u_cmd, -params.u_max, params.u_max)
    bounds = [t0] + pulse_edges(params, t0, t0 + ts) + [t0 + ts]
    for a, b in zip(bounds[:-1], bounds[1:]):
        d = pulse_value(params, 0.5 * (a + b))
        rhs = make_rhs(params, lambda t, _u=u_sat + d: _u)  # type: ignore[misc]
        sol = solve_ivp(rhs, (a, b), x, method=method, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"reference solver failed at t={a}: {sol.message}")
        x = sol.y[:, -1]
    return x
