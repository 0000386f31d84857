"""Controllers, one step per control period (SYSTEM.md §3), compiled.

The offline loop, the tuner and the real-time process all call :func:`controller_step`.
It is a pure function: it takes the controller state, the measurements and the
reference, and returns the motor voltages and the new state (the input state is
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
from numba import njit

from .fuzzy import N_RULES, firing_strengths_lane

# ---- controller kinds ----------------------------------------------------------------
KIND_AFC = 0
KIND_CASCADE_PD = 1
KIND_FBL = 2
CONTROLLER_KINDS = {"afc": KIND_AFC, "cascade_pd": KIND_CASCADE_PD, "fbl": KIND_FBL}

# ---- parameter vector layout ---------------------------------------------------------
C_TS, C_KP, C_KD, C_KI, C_GAMMA1, C_KB, C_SIGMA, C_UMAX = range(8)
C_ALPHA_OUTER, C_ALPHA_INNER = 8, 9  # derivative low-pass coefficients exp(-2 pi fc Ts), 0 = raw
C_INNER_KP, C_INNER_KD = 10, 11  # cascade PD voltage loop gains, V/rad and V s/rad
C_R_NOM, C_L_NOM, C_FBL_ALPHA = 12, 13, 14  # feedback-linearizing law (12)
N_CONTROLLER_PARAMS = 16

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


@njit(cache=True, inline="always")
def _saturate(u: float, umax: float) -> float:
    """u clamped to +-umax (selects, no branch)."""
    u = umax if u > umax else u
    return -umax if u < -umax else u


@njit(cache=True, inline="always")
def _outer_pid(j, theta_d, theta, cp, st, lane):
    """PID outer loop on the link angle of joint j, lane ``lane``: desired rotor angle theta_md
    (rotor rad). Updates st[j, :, lane]."""
    ts = cp[C_TS, lane]
    err = theta_d - theta
    d_raw = 0.0 if st[j, S_STARTED, lane] == 0.0 else (err - st[j, S_E_PREV, lane]) / ts
    a = cp[C_ALPHA_OUTER, lane]
    d_err = a * st[j, S_DE_FILT, lane] + (1.0 - a) * d_raw
    st[j, S_DE_FILT, lane] = d_err
    st[j, S_E_PREV, lane] = err
    integral = st[j, S_INTEGRAL, lane] + ts * err
    st[j, S_INTEGRAL, lane] = integral
    return cp[C_KP, lane] * err + cp[C_KD, lane] * d_err + cp[C_KI, lane] * integral


@njit(cache=True, inline="always")
def _inner_error(j, theta_md, theta_m, cp, st, lane):
    """Rotor-angle error e and its filtered difference de. Updates st[j, :, lane]."""
    e = theta_md - theta_m
    de_raw = 0.0 if st[j, S_STARTED, lane] == 0.0 else (e - st[j, S_SMALL_E_PREV, lane]) / cp[C_TS, lane]
    a = cp[C_ALPHA_INNER, lane]
    de = a * st[j, S_SMALL_DE_FILT, lane] + (1.0 - a) * de_raw
    st[j, S_SMALL_DE_FILT, lane] = de
    st[j, S_SMALL_E_PREV, lane] = e
    return e, de


@njit(cache=True, inline="always")
def _step_lane(kind, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lane):
    """One control period of simulation lane ``lane`` (both joints): every law in one place.

    st (2, N_STATE_COLS, L), theta / theta_m / ia / theta_d / u_out (2, L), cp
    (N_CONTROLLER_PARAMS, L), diag (2, N_DIAG, L). ``kind`` is the same for every lane (a
    loop over lanes of one kind vectorizes; see :func:`controller_step_lanes`).
    """
    ts = cp[C_TS, lane]
    kb = cp[C_KB, lane]
    umax = cp[C_UMAX, lane]
    for j in range(2):
        started = st[j, S_STARTED, lane]
        theta_md_prev = st[j, S_THETA_MD_PREV, lane]
        theta_md = _outer_pid(j, theta_d[j, lane], theta[j, lane], cp, st, lane)
        e, de = _inner_error(j, theta_md, theta_m[j, lane], cp, st, lane)
        if kind == KIND_AFC:
            xi = diag[j, D_XI:]
            firing_strengths_lane(e, de, cp[C_SIGMA, lane], xi, lane)
            u_d = 0.0
            for k in range(N_RULES):
                u_d += st[j, S_THETA + k, lane] * xi[k, lane]
            u = _saturate(u_d + kb * e, umax)
            gain = ts * cp[C_GAMMA1, lane] * e / kb
            for k in range(N_RULES):
                st[j, S_THETA + k, lane] += gain * xi[k, lane]
        elif kind == KIND_CASCADE_PD:
            u = _saturate(cp[C_INNER_KP, lane] * e + cp[C_INNER_KD, lane] * de, umax)
        else:  # KIND_FBL: law (12) with the nominal motor model
            d_ia = 0.0 if started == 0.0 else (ia[j, lane] - st[j, S_IA_PREV, lane]) / ts
            d_theta_md = 0.0 if started == 0.0 else (theta_md - theta_md_prev) / ts
            u = _saturate(
                cp[C_R_NOM, lane] * ia[j, lane] + cp[C_L_NOM, lane] * d_ia
                + kb * (d_theta_md + cp[C_FBL_ALPHA, lane] * e),
                umax,
            )
        st[j, S_IA_PREV, lane] = ia[j, lane]
        st[j, S_THETA_MD_PREV, lane] = theta_md
        st[j, S_STARTED, lane] = 1.0
        u_out[j, lane] = u
        diag[j, D_E, lane] = theta_d[j, lane] - theta[j, lane]
        diag[j, D_SMALL_E, lane] = e
        diag[j, D_SMALL_DE, lane] = de
        diag[j, D_THETA_MD, lane] = theta_md


@njit(cache=True, inline="always")
def controller_step_lanes(kind, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lanes) -> None:
    """One control period of ``lanes`` independent controllers of one ``kind`` (lane layout of
    :func:`_step_lane`). The kind is dispatched once, outside the loop over lanes, so each
    loop is branch-free over lanes; a new kind is a new branch in :func:`_step_lane` only.
    """
    if kind == KIND_AFC:
        for lane in range(lanes):
            _step_lane(KIND_AFC, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lane)
    elif kind == KIND_CASCADE_PD:
        for lane in range(lanes):
            _step_lane(KIND_CASCADE_PD, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lane)
    else:
        for lane in range(lanes):
            _step_lane(kind, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lane)


@njit(cache=True)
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
    strengths xi used this period (AFC only). The 1-lane case of :func:`controller_step_lanes`
    (what the real-time controller calls).
    """
    controller_step_lanes(
        kind, st.reshape((2, st.shape[1], 1)), np.ascontiguousarray(theta).reshape((2, 1)),
        np.ascontiguousarray(theta_m).reshape((2, 1)), np.ascontiguousarray(ia).reshape((2, 1)),
        np.ascontiguousarray(theta_d).reshape((2, 1)), np.ascontiguousarray(cp).reshape((cp.size, 1)),
        u_out.reshape((2, 1)), diag.reshape((2, diag.shape[1], 1)), 1)


@njit(cache=True)
def controller_step(kind: int, state: np.ndarray, theta: np.ndarray, theta_m: np.ndarray,
                    ia: np.ndarray, theta_d: np.ndarray, cp: np.ndarray):
    """One control period: returns (u (2,) volts, new_state, diag (2, N_DIAG)). ``state`` is not modified."""
    new_state = state.copy()
    u = np.empty(2)
    diag = np.zeros((2, N_DIAG))
    controller_step_inplace(kind, new_state, theta, theta_m, ia, theta_d, cp, u, diag)
    return u, new_state, diag


@njit(cache=True)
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


@njit(cache=True)
def reference(t: float, amplitude: float, duration: float) -> float:
    """Desired link angle theta_d(t) = A (1 - cos(pi t / T)), rad."""
    return amplitude * (1.0 - math.cos(math.pi * t / duration))
