"""Controllers, one step per control period (docs/model.md §3), compiled.

The offline loop, the tuner and the real-time process all call :func:`controller_step`.
It is a pure function: it takes the controller state, the measurements and the
desired trajectory, and returns the motor voltages and the new state (the input state is
not modified).

Adaptive fuzzy controller ("afc"), per joint, decentralized:
    E = theta_d - theta,  dE = (E_k - E_{k-1}) / Ts (optionally low-pass filtered)
    I_k = I_{k-1} + Ts E_k                                   (backward rectangle)
    theta_md = kp E + kd dE + ki I                           (rotor radians)
    e = theta_md - theta_m,  de = (e_k - e_{k-1}) / Ts  (optionally filtered)
    u = sat(Theta . xi(e, de) + Kb_nom e, +-u_max)
    Theta_{k+1} = Theta_k + Ts gamma1 e_k xi_k / Kb_nom      (forward Euler)
At the first step there is no previous sample: the differences are taken as zero.
"""

from __future__ import annotations

import math

import numpy as np
from plant_emulator.numba_cache import cached_njit

from .fuzzy import N_RULES, firing_strengths
# the kinds and the parameter vector layout are defined once, in fjr_rt.kinds (re-exported here:
# the kernels read them as compile-time globals)
from .kinds import (  # noqa: F401
    C_ALPHA_INNER, C_ALPHA_OUTER, C_FBL_ALPHA, C_GAMMA1, C_INNER_KD, C_INNER_KP, C_KB, C_KD, C_KI,
    C_KP, C_L_NOM, C_R_NOM, C_SIGMA, C_TS, C_UMAX, CONTROLLER_KINDS, KIND_AFC, KIND_CASCADE_PD,
    KIND_FBL, N_CONTROLLER_PARAMS,
)

# ---- state layout, per joint row -----------------------------------------------------
S_E_PREV, S_SMALL_E_PREV, S_INTEGRAL, S_DE_FILT, S_SMALL_DE_FILT, S_STARTED = range(6)
S_IA_PREV, S_THETA_MD_PREV = 6, 7
S_THETA = 8  # nine adaptive parameters
N_STATE_COLS = S_THETA + N_RULES

# ---- diagnostics layout, per joint row: E, e, de, theta_md, xi[9] ----------------------
D_E, D_SMALL_E, D_SMALL_DE, D_THETA_MD, D_XI = range(5)
N_DIAG = D_XI + N_RULES


def initial_state() -> np.ndarray:
    """Zero controller state: Theta(0) = 0, integrator empty, no previous sample."""
    return np.zeros((2, N_STATE_COLS))


@cached_njit
def _saturate(u: float, umax: float) -> float:
    if u > umax:
        return umax
    if u < -umax:
        return -umax
    return u


@cached_njit
def _outer_pid(j: int, theta_d: float, theta: float, cp: np.ndarray, st: np.ndarray) -> float:
    """PID outer loop on the link angle: desired rotor angle theta_md (rotor rad). Updates st."""
    ts = cp[C_TS]
    err = theta_d - theta
    if st[j, S_STARTED] == 0.0:
        d_raw = 0.0
    else:
        d_raw = (err - st[j, S_E_PREV]) / ts
    a = cp[C_ALPHA_OUTER]
    d_err = a * st[j, S_DE_FILT] + (1.0 - a) * d_raw
    st[j, S_DE_FILT] = d_err
    st[j, S_E_PREV] = err
    st[j, S_INTEGRAL] += ts * err
    return cp[C_KP] * err + cp[C_KD] * d_err + cp[C_KI] * st[j, S_INTEGRAL]


@cached_njit
def _inner_error(j: int, theta_md: float, theta_m: float, cp: np.ndarray, st: np.ndarray):
    """Rotor-angle error e and its filtered difference de. Updates st."""
    e = theta_md - theta_m
    if st[j, S_STARTED] == 0.0:
        de_raw = 0.0
    else:
        de_raw = (e - st[j, S_SMALL_E_PREV]) / cp[C_TS]
    a = cp[C_ALPHA_INNER]
    de = a * st[j, S_SMALL_DE_FILT] + (1.0 - a) * de_raw
    st[j, S_SMALL_DE_FILT] = de
    st[j, S_SMALL_E_PREV] = e
    return e, de


@cached_njit
def controller_step_inplace(
    kind: int,
    st: np.ndarray,
    theta: np.ndarray,
    theta_m: np.ndarray,
    ia: np.ndarray,
    theta_d: np.ndarray,
    cp: np.ndarray,
    u_out: np.ndarray,
    diag: np.ndarray,
) -> None:
    """Allocation-free core of :func:`controller_step`: updates the state ``st`` in place.

    diag (2, N_DIAG) receives per joint: E, e, de, theta_md, then the nine firing
    strengths xi used this period (AFC only).
    """
    ts = cp[C_TS]
    kb = cp[C_KB]
    umax = cp[C_UMAX]
    for j in range(2):
        started = st[j, S_STARTED]
        theta_md_prev = st[j, S_THETA_MD_PREV]
        theta_md = _outer_pid(j, theta_d[j], theta[j], cp, st)
        e, de = _inner_error(j, theta_md, theta_m[j], cp, st)
        if kind == KIND_AFC:
            xi = diag[j, D_XI:]
            firing_strengths(e, de, cp[C_SIGMA], xi)
            u_d = 0.0
            for k in range(N_RULES):
                u_d += st[j, S_THETA + k] * xi[k]
            u = _saturate(u_d + kb * e, umax)
            gain = ts * cp[C_GAMMA1] * e / kb
            for k in range(N_RULES):
                st[j, S_THETA + k] += gain * xi[k]
        elif kind == KIND_CASCADE_PD:
            u = _saturate(cp[C_INNER_KP] * e + cp[C_INNER_KD] * de, umax)
        else:  # KIND_FBL: law (12) with the nominal motor model
            if started == 0.0:
                d_ia = 0.0
                d_theta_md = 0.0
            else:
                d_ia = (ia[j] - st[j, S_IA_PREV]) / ts
                d_theta_md = (theta_md - theta_md_prev) / ts
            u = _saturate(
                cp[C_R_NOM] * ia[j] + cp[C_L_NOM] * d_ia + kb * (d_theta_md + cp[C_FBL_ALPHA] * e),
                umax,
            )
        st[j, S_IA_PREV] = ia[j]
        st[j, S_THETA_MD_PREV] = theta_md
        st[j, S_STARTED] = 1.0
        u_out[j] = u
        diag[j, D_E] = theta_d[j] - theta[j]
        diag[j, D_SMALL_E] = e
        diag[j, D_SMALL_DE] = de
        diag[j, D_THETA_MD] = theta_md


@cached_njit
def controller_step(kind: int, state: np.ndarray, theta: np.ndarray, theta_m: np.ndarray,
                    ia: np.ndarray, theta_d: np.ndarray, cp: np.ndarray):
    """One control period: returns (u (2,) volts, new_state, diag (2, N_DIAG)). ``state`` is not modified."""
    new_state = state.copy()
    u = np.empty(2)
    diag = np.zeros((2, N_DIAG))
    controller_step_inplace(kind, new_state, theta, theta_m, ia, theta_d, cp, u, diag)
    return u, new_state, diag


@cached_njit
def theta_norm(st: np.ndarray, j: int) -> float:
    """Euclidean norm of joint j's adaptive parameters (summed in rule order)."""
    s = 0.0
    for r in range(N_RULES):
        s += st[j, S_THETA + r] ** 2
    return math.sqrt(s)


def lowpass_coefficient(cutoff_hz: float | None, ts: float) -> float:
    """First-order low-pass coefficient a = exp(-2 pi fc Ts); 0 (no filter) when fc is None or 0."""
    if not cutoff_hz:
        return 0.0
    return math.exp(-2.0 * math.pi * cutoff_hz * ts)


@cached_njit
def trajectory(t: float, amplitude: float, half_period: float) -> float:
    """The desired link angle theta_d(t) = A (1 - cos(pi t / T)), rad (config: simulation.trajectory).

    Not to be confused with the stiff reference solver (:mod:`plant_emulator.reference`)."""
    return amplitude * (1.0 - math.cos(math.pi * t / half_period))
