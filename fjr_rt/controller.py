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

Adaptive fuzzy controller with reference feed-forward ("afc_ff", ours, beyond the paper):
the same fuzzy inner loop, with
    I_k = I_{k-1} + Ts E_k, frozen while the previous command was saturated and E pushes
          further into that limit (conditional integration, anti-windup)
    theta_md = (theta_d + kp E + kd dE + ki I) / r_nom       (link-unit gains, rotor radians)
    Theta_{k+1} = P_box(Theta_k + Ts (gamma1 e_k xi_k / Kb_nom - leak Theta_k))
where leak (1/s) is the sigma-modification and P_box clips every entry to [-box, box] V
(box = 0: no projection). An optional slew-rate limit bounds |u_k - u_{k-1}| <= slew Ts.
Optional gravity feed-forward (nominal model): theta_md += g(theta_d) / (K r_nom), the static
spring deflection the reference needs (what the integrator would otherwise build up).

Every kind: with ``C_DELAY`` = 1 the command computed at period k is sent at k + 1 (one
extra period of transport latency, what the real-time loop adds; the robust cost uses it).
"""

from __future__ import annotations

import math

import numpy as np

from plant_emulator.numba_cache import cached_njit

from .fuzzy import N_RULES, firing_strengths_of
# the kinds and the parameter vector layout are defined once, in fjr_rt.kinds (re-exported here:
# the kernels read them as compile-time globals)
from .kinds import (  # noqa: F401
    C_ALPHA_INNER, C_ALPHA_OUTER, C_FBL_ALPHA, C_GAMMA1, C_INNER_KD, C_INNER_KP, C_KB, C_KD, C_KI,
    C_KP, C_L_NOM, C_R_NOM, C_SIGMA, C_TS, C_UMAX, CONTROLLER_KINDS, KIND_AFC, KIND_CASCADE_PD,
    KIND_FBL, N_CONTROLLER_PARAMS, KIND_AFC_FF, C_DELAY, C_GEAR_NOM, C_LEAK, C_THETA_BOX,
    C_SLEW, C_ANTI_WINDUP, C_GRAV_A, C_GRAV_B, C_K_NOM1, C_K_NOM2, C_GRAV_FF,
)

# ---- state layout, per joint row -----------------------------------------------------
S_E_PREV, S_SMALL_E_PREV, S_INTEGRAL, S_DE_FILT, S_SMALL_DE_FILT, S_STARTED = range(6)
S_IA_PREV, S_THETA_MD_PREV = 6, 7
S_THETA = 8  # nine adaptive parameters
S_U_PREV = S_THETA + N_RULES  # last command computed (slew limit), V
S_U_PEND = S_U_PREV + 1  # command waiting one period (C_DELAY = 1), V
S_SAT_DIR = S_U_PREV + 2  # -1 / 0 / +1: the last command sat at -u_max / inside / +u_max
N_STATE_COLS = S_SAT_DIR + 1

# ---- diagnostics layout, per joint row: E, e, de, theta_md, xi[9] ----------------------
D_E, D_SMALL_E, D_SMALL_DE, D_THETA_MD, D_XI = range(5)
N_DIAG = D_XI + N_RULES


def initial_state() -> np.ndarray:
    """Zero controller state: Theta(0) = 0, integrator empty, no previous sample."""
    return np.zeros((2, N_STATE_COLS))


@cached_njit(inline="always")
def _saturate(u: float, umax: float) -> float:
    """u clamped to +-umax (selects, no branch)."""
    u = umax if u > umax else u
    return -umax if u < -umax else u


@cached_njit(inline="always")
def _filtered_error_rate(j, err, cp, st, lane):
    """Low-passed backward difference of the outer-loop error E (rad/s; 0 at the first step).
    Updates the filter state and the previous error in st."""
    d_raw = (err - st[j, S_E_PREV, lane]) / cp[C_TS, lane]
    d_raw = 0.0 if st[j, S_STARTED, lane] == 0.0 else d_raw  # a select: the lane loop vectorizes (docs/performance.md)
    a = cp[C_ALPHA_OUTER, lane]
    d_err = a * st[j, S_DE_FILT, lane] + (1.0 - a) * d_raw
    st[j, S_DE_FILT, lane] = d_err
    st[j, S_E_PREV, lane] = err
    return d_err


@cached_njit(inline="always")
def _outer_pid(j, theta_d, theta, cp, st, lane):
    """PID outer loop on the link angle: desired rotor angle theta_md (rotor rad). Updates st."""
    ts = cp[C_TS, lane]
    err = theta_d - theta
    d_err = _filtered_error_rate(j, err, cp, st, lane)
    st[j, S_INTEGRAL, lane] += ts * err
    return cp[C_KP, lane] * err + cp[C_KD, lane] * d_err + cp[C_KI, lane] * st[j, S_INTEGRAL, lane]


@cached_njit(inline="always")
def _outer_ff(j, theta_d, theta, cp, st, lane):
    """afc_ff outer loop: theta_md = (theta_d + kp E + kd dE + ki I) / r_nom, anti-windup on I."""
    ts = cp[C_TS, lane]
    err = theta_d - theta
    d_err = _filtered_error_rate(j, err, cp, st, lane)
    sat = st[j, S_SAT_DIR, lane]
    # a positive E asks for more rotor angle, i.e. more positive voltage (a select, no branch)
    grow = (cp[C_ANTI_WINDUP, lane] == 0.0) | (sat == 0.0) | (sat * err < 0.0)
    integral = st[j, S_INTEGRAL, lane]
    st[j, S_INTEGRAL, lane] = integral + ts * err if grow else integral
    link = theta_d + cp[C_KP, lane] * err + cp[C_KD, lane] * d_err + cp[C_KI, lane] * st[j, S_INTEGRAL, lane]
    return link / cp[C_GEAR_NOM, lane]


@cached_njit(inline="always")
def _deflection_of(j, c12, c1, cp, lane):
    """Nominal static spring deflection of joint j (link rad) from c12 = cos(theta_d1 + theta_d2)
    and c1 = cos(theta_d1)."""
    if j == 0:
        return (cp[C_GRAV_A, lane] * c12 + cp[C_GRAV_B, lane] * c1) / cp[C_K_NOM1, lane]
    return cp[C_GRAV_A, lane] * c12 / cp[C_K_NOM2, lane]


@cached_njit(inline="always")
def gravity_deflection_lane(j, theta_d, cp, lane):
    """Nominal static spring deflection g_j(theta_d) / K_j of joint j (link rad)."""
    return _deflection_of(j, math.cos(theta_d[0, lane] + theta_d[1, lane]), math.cos(theta_d[0, lane]),
                          cp, lane)


@cached_njit(inline="always")
def _inner_error(j, theta_md, theta_m, cp, st, lane):
    """Rotor-angle error e and its filtered difference de. Updates st."""
    e = theta_md - theta_m
    de_raw = (e - st[j, S_SMALL_E_PREV, lane]) / cp[C_TS, lane]
    de_raw = 0.0 if st[j, S_STARTED, lane] == 0.0 else de_raw
    a = cp[C_ALPHA_INNER, lane]
    de = a * st[j, S_SMALL_DE_FILT, lane] + (1.0 - a) * de_raw
    st[j, S_SMALL_DE_FILT, lane] = de
    st[j, S_SMALL_E_PREV, lane] = e
    return e, de


@cached_njit(inline="always")
def _store_strengths(diag, j, lane, xi):
    """diag[j, D_XI + k, lane] = xi[k] (k = 0..8), by constant index: indexing a tuple with a
    loop variable compiles to a switch, which keeps the loop over lanes from vectorizing."""
    diag[j, D_XI + 0, lane] = xi[0]
    diag[j, D_XI + 1, lane] = xi[1]
    diag[j, D_XI + 2, lane] = xi[2]
    diag[j, D_XI + 3, lane] = xi[3]
    diag[j, D_XI + 4, lane] = xi[4]
    diag[j, D_XI + 5, lane] = xi[5]
    diag[j, D_XI + 6, lane] = xi[6]
    diag[j, D_XI + 7, lane] = xi[7]
    diag[j, D_XI + 8, lane] = xi[8]


@cached_njit(inline="always")
def _end_period(j, u, theta_md, e, de, theta_d, theta, ia, cp, st, u_out, diag, lane):
    """What every law does with its voltage u of joint j: the state for the next period, one
    period of command latency if C_DELAY, the command u_out and the diagnostics."""
    umax = cp[C_UMAX, lane]
    st[j, S_IA_PREV, lane] = ia[j, lane]
    st[j, S_THETA_MD_PREV, lane] = theta_md
    st[j, S_STARTED, lane] = 1.0
    st[j, S_U_PREV, lane] = u
    st[j, S_SAT_DIR, lane] = 1.0 if u >= umax else (-1.0 if u <= -umax else 0.0)
    # one period of command latency (C_DELAY = 1): send the pending command, keep u.
    # Selects into new names and an unconditional store: a conditional store here, and
    # reassigning the argument u, each gave lanes with the delay on the undelayed command
    # once LLVM vectorized the loop over lanes (tests/test_batch_kernel.py caught both)
    delayed = cp[C_DELAY, lane] > 0.0
    u_pend = st[j, S_U_PEND, lane]
    u_sent = u_pend if delayed else u
    st[j, S_U_PEND, lane] = u if delayed else u_pend
    u_out[j, lane] = u_sent
    diag[j, D_E, lane] = theta_d[j, lane] - theta[j, lane]
    diag[j, D_SMALL_E, lane] = e
    diag[j, D_SMALL_DE, lane] = de
    diag[j, D_THETA_MD, lane] = theta_md


# The laws. Each kind's period of joint j over all lanes (st (2, N_STATE_COLS, L), theta /
# theta_m / ia / theta_d / u_out (2, L), cp (N_CONTROLLER_PARAMS, L), diag (2, N_DIAG, L)).
# The joints are independent within a period (joint j reads the other joint's reference
# only), so the caller loops over them outside the loop over lanes, which is then the
# innermost loop. The law is written out inside that loop (not in a helper with loops of
# its own): LLVM vectorized the lane loop only in that shape (docs/performance.md).
@cached_njit(inline="always")
def _afc_lanes(j, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lanes):
    """The paper's direct adaptive fuzzy inner loop (AFC) under the PID outer loop."""
    for lane in range(lanes):
        ts = cp[C_TS, lane]
        kb = cp[C_KB, lane]
        theta_md = _outer_pid(j, theta_d[j, lane], theta[j, lane], cp, st, lane)
        e, de = _inner_error(j, theta_md, theta_m[j, lane], cp, st, lane)
        _store_strengths(diag, j, lane, firing_strengths_of(e, de, cp[C_SIGMA, lane]))
        u_d = 0.0
        for k in range(N_RULES):
            u_d += st[j, S_THETA + k, lane] * diag[j, D_XI + k, lane]
        u = _saturate(u_d + kb * e, cp[C_UMAX, lane])
        gain = ts * cp[C_GAMMA1, lane] * e / kb
        for k in range(N_RULES):
            st[j, S_THETA + k, lane] += gain * diag[j, D_XI + k, lane]
        _end_period(j, u, theta_md, e, de, theta_d, theta, ia, cp, st, u_out, diag, lane)


@cached_njit(inline="always")
def _afc_ff_lanes(j, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lanes):
    """afc_ff (ours): the fuzzy inner loop under a feed-forward outer loop with anti-windup,
    optional gravity feed-forward, slew limit, leakage and a box on Theta (selects only)."""
    # The gravity deflection first, into diag's theta_md slot (the law overwrites it with
    # theta_md): the cosines are libm calls, which would keep the law's loop scalar. A batch
    # block shares one reference: the cosines once for all lanes (that loop vectorizes).
    same = True
    for lane in range(lanes):
        same = same & (theta_d[0, lane] == theta_d[0, 0]) & (theta_d[1, lane] == theta_d[1, 0])
    if same:
        c12 = math.cos(theta_d[0, 0] + theta_d[1, 0])
        c1 = math.cos(theta_d[0, 0])
        for lane in range(lanes):
            diag[j, D_THETA_MD, lane] = _deflection_of(j, c12, c1, cp, lane)
    else:
        for lane in range(lanes):
            diag[j, D_THETA_MD, lane] = gravity_deflection_lane(j, theta_d, cp, lane)
    for lane in range(lanes):
        ts = cp[C_TS, lane]
        kb = cp[C_KB, lane]
        umax = cp[C_UMAX, lane]
        started = st[j, S_STARTED, lane]
        g = diag[j, D_THETA_MD, lane] / cp[C_GEAR_NOM, lane]
        theta_md = _outer_ff(j, theta_d[j, lane], theta[j, lane], cp, st, lane)
        theta_md = theta_md + g if cp[C_GRAV_FF, lane] != 0.0 else theta_md
        e, de = _inner_error(j, theta_md, theta_m[j, lane], cp, st, lane)
        _store_strengths(diag, j, lane, firing_strengths_of(e, de, cp[C_SIGMA, lane]))
        u_d = 0.0
        for k in range(N_RULES):
            u_d += st[j, S_THETA + k, lane] * diag[j, D_XI + k, lane]
        u_fuzzy = u_d + kb * e
        slew = cp[C_SLEW, lane]
        du_max = slew * ts
        u_prev = st[j, S_U_PREV, lane]
        hi = u_prev + du_max
        lo = u_prev - du_max
        u_limited = hi if u_fuzzy > hi else (lo if u_fuzzy < lo else u_fuzzy)
        u = _saturate(u_limited if (slew > 0.0) & (started != 0.0) else u_fuzzy, umax)
        gain = ts * cp[C_GAMMA1, lane] * e / kb
        leak = ts * cp[C_LEAK, lane]
        box = cp[C_THETA_BOX, lane]
        for k in range(N_RULES):
            th = st[j, S_THETA + k, lane] + gain * diag[j, D_XI + k, lane] - leak * st[j, S_THETA + k, lane]
            st[j, S_THETA + k, lane] = _saturate(th, box) if box > 0.0 else th
        _end_period(j, u, theta_md, e, de, theta_d, theta, ia, cp, st, u_out, diag, lane)


@cached_njit(inline="always")
def _cascade_pd_lanes(j, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lanes):
    """Cascade PD: a PD inner loop on the rotor angle under the PID outer loop."""
    for lane in range(lanes):
        theta_md = _outer_pid(j, theta_d[j, lane], theta[j, lane], cp, st, lane)
        e, de = _inner_error(j, theta_md, theta_m[j, lane], cp, st, lane)
        u = _saturate(cp[C_INNER_KP, lane] * e + cp[C_INNER_KD, lane] * de, cp[C_UMAX, lane])
        _end_period(j, u, theta_md, e, de, theta_d, theta, ia, cp, st, u_out, diag, lane)


@cached_njit(inline="always")
def _fbl_lane(j, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lane):
    """fbl: law (12) with the nominal motor model, one period of joint ``j`` of lane ``lane``."""
    ts = cp[C_TS, lane]
    kb = cp[C_KB, lane]
    started = st[j, S_STARTED, lane]
    theta_md_prev = st[j, S_THETA_MD_PREV, lane]
    theta_md = _outer_pid(j, theta_d[j, lane], theta[j, lane], cp, st, lane)
    e, de = _inner_error(j, theta_md, theta_m[j, lane], cp, st, lane)
    if started == 0.0:
        d_ia = 0.0
        d_theta_md = 0.0
    else:
        d_ia = (ia[j, lane] - st[j, S_IA_PREV, lane]) / ts
        d_theta_md = (theta_md - theta_md_prev) / ts
    u = _saturate(
        cp[C_R_NOM, lane] * ia[j, lane] + cp[C_L_NOM, lane] * d_ia + kb * (d_theta_md + cp[C_FBL_ALPHA, lane] * e),
        cp[C_UMAX, lane],
    )
    _end_period(j, u, theta_md, e, de, theta_d, theta, ia, cp, st, u_out, diag, lane)


@cached_njit(inline="always")
def controller_step_lanes(kind, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lanes) -> None:
    """One control period of ``lanes`` independent controllers of one ``kind`` (both joints).
    The kind is dispatched once, outside the loops over lanes, so each loop is branch-free
    over the kind; a new kind is a new branch here and a law (a ``*_lanes`` function).
    """
    for j in range(2):
        if kind == KIND_AFC:
            _afc_lanes(j, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lanes)
        elif kind == KIND_AFC_FF:
            _afc_ff_lanes(j, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lanes)
        elif kind == KIND_CASCADE_PD:
            _cascade_pd_lanes(j, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lanes)
        else:  # KIND_FBL (scalar: its started-branches stay branches)
            for lane in range(lanes):
                _fbl_lane(j, st, theta, theta_m, ia, theta_d, cp, u_out, diag, lane)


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
    strengths xi used this period (AFC kinds). The 1-lane case of :func:`controller_step_lanes`
    (what the real-time controller calls).
    """
    controller_step_lanes(
        kind, st.reshape((2, st.shape[1], 1)), np.ascontiguousarray(theta).reshape((2, 1)),
        np.ascontiguousarray(theta_m).reshape((2, 1)), np.ascontiguousarray(ia).reshape((2, 1)),
        np.ascontiguousarray(theta_d).reshape((2, 1)), np.ascontiguousarray(cp).reshape((cp.size, 1)),
        u_out.reshape((2, 1)), diag.reshape((2, diag.shape[1], 1)), 1)


@cached_njit
def gravity_deflection(j: int, theta_d: np.ndarray, cp: np.ndarray) -> float:
    """Nominal static spring deflection g_j(theta_d) / K_j of joint j (link rad)."""
    return gravity_deflection_lane(j, np.ascontiguousarray(theta_d).reshape((2, 1)),
                                   np.ascontiguousarray(cp).reshape((cp.size, 1)), 0)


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
