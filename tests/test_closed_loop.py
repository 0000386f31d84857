"""Controller step (docs/model.md §3) by hand, and the closed loop of the compiled kernel against
the same loop with a stiff solver per control period (fjr_rt.verify)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_rt.config import Config, load_config
from fjr_rt.controller import (
    C_KD, C_KI, C_KP, KIND_AFC, N_STATE_COLS, S_THETA, controller_step, initial_state,
)
from fjr_rt.fuzzy import N_RULES, firing_strengths
from fjr_rt.sim import pack_controller, simulate
from fjr_rt.verify import compare_closed_loop, reference_closed_loop, with_duration
from plant_emulator.dynamics import rk4_period
from plant_emulator.params import pack_plant

TS = 1e-3
KB = 0.26
GAMMA1 = 200.0


def _cp(kp=20.0, kd=2.0, ki=10.0):
    cp = pack_controller(Config())
    cp[C_KP], cp[C_KD], cp[C_KI] = kp, kd, ki
    return cp


def _xi(e, de):
    xi = np.empty(N_RULES)
    firing_strengths(e, de, 0.5, xi)
    return xi


def _step(state, theta, theta_m, theta_d, cp, ia=(0.0, 0.0)):
    return controller_step(KIND_AFC, state, np.asarray(theta, float), np.asarray(theta_m, float),
                           np.asarray(ia, float), np.asarray(theta_d, float), cp)


# ---- controller step --------------------------------------------------------------------------
def test_controller_step_is_pure():
    state = initial_state()
    state[:, S_THETA:S_THETA + N_RULES] = np.arange(2 * N_RULES).reshape(2, N_RULES) * 0.1
    before = state.copy()
    _, new_state, _ = _step(state, (0.1, -0.2), (3.0, -4.0), (0.5, 0.5), _cp())
    np.testing.assert_array_equal(state, before)
    assert new_state is not state and not np.array_equal(new_state, state)
    # same inputs, same outputs (no hidden state)
    u1, s1, d1 = _step(state, (0.1, -0.2), (3.0, -4.0), (0.5, 0.5), _cp())
    u2, s2, d2 = _step(state, (0.1, -0.2), (3.0, -4.0), (0.5, 0.5), _cp())
    np.testing.assert_array_equal(u1, u2)
    np.testing.assert_array_equal(s1, s2)
    assert state.shape == (2, N_STATE_COLS)


def test_first_step_uses_zero_differences_and_hand_computed_update():
    """Step 1: dE = de = 0, so theta_md = kp E + ki Ts E; u = Kb e (Theta(0) = 0);
    Theta_1 = Ts gamma1 e xi(e, 0) / Kb (forward Euler)."""
    kp, kd, ki = 20.0, 2.0, 10.0
    theta, theta_m, theta_d = (0.01, -0.02), (0.05, 0.3), (0.03, 0.0)
    u, st, diag = _step(initial_state(), theta, theta_m, theta_d, _cp(kp, kd, ki))
    for j in range(2):
        E = theta_d[j] - theta[j]
        theta_md = kp * E + ki * TS * E  # kd * 0
        e = theta_md - theta_m[j]
        assert diag[j, 0] == pytest.approx(E, abs=1e-15)
        assert diag[j, 1] == pytest.approx(e, abs=1e-14)
        assert diag[j, 2] == 0.0  # de at the first step
        assert diag[j, 3] == pytest.approx(theta_md, abs=1e-14)
        assert u[j] == pytest.approx(KB * e, abs=1e-14)
        np.testing.assert_allclose(st[j, S_THETA:S_THETA + N_RULES], TS * GAMMA1 * e * _xi(e, 0.0) / KB,
                                   rtol=1e-13, atol=1e-16)


def test_second_step_differences_and_adaptive_output():
    kp, kd, ki = 20.0, 2.0, 10.0
    cp = _cp(kp, kd, ki)
    _, st1, d1 = _step(initial_state(), (0.0, 0.0), (0.0, 0.0), (0.01, 0.02), cp)
    u2, st2, d2 = _step(st1, (0.001, 0.0), (0.05, 0.1), (0.012, 0.021), cp)
    for j, (th, thm, thd) in enumerate(((0.001, 0.05, 0.012), (0.0, 0.1, 0.021))):
        E1, E2 = (0.01, 0.02)[j], thd - th
        dE = (E2 - E1) / TS
        integral = TS * (E1 + E2)
        theta_md = kp * E2 + kd * dE + ki * integral
        e2 = theta_md - thm
        de = (e2 - d1[j, 1]) / TS
        assert d2[j, 2] == pytest.approx(de, rel=1e-9)
        xi = _xi(e2, de)
        u_expected = max(-40.0, min(40.0, st1[j, S_THETA:S_THETA + N_RULES] @ xi + KB * e2))
        assert u2[j] == pytest.approx(u_expected, rel=1e-12, abs=1e-12)
        theta1 = st1[j, S_THETA:S_THETA + N_RULES]
        np.testing.assert_allclose(st2[j, S_THETA:S_THETA + N_RULES], theta1 + TS * GAMMA1 * e2 * xi / KB,
                                   rtol=1e-12, atol=1e-15)


def test_zero_gains_give_back_emf_law():
    """kp = kd = ki = 0, zero state: theta_md = 0, e = -theta_m, u = Kb e."""
    theta_m = (1.5, -7.0)
    u, _, diag = _step(initial_state(), (0.3, 0.4), theta_m, (1.0, 1.0), _cp(0.0, 0.0, 0.0))
    np.testing.assert_allclose(diag[:, 1], -np.array(theta_m), rtol=0, atol=0)
    np.testing.assert_allclose(u, KB * -np.array(theta_m), rtol=1e-15)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_saturation_at_u_max(sign):
    u, st, _ = _step(initial_state(), (0.0, 0.0), (-sign * 1000.0, -sign * 200.0), (0.0, 0.0),
                     _cp(0.0, 0.0, 0.0))
    np.testing.assert_array_equal(u, [sign * 40.0, sign * 40.0])
    # the adaptation still integrates the unsaturated error (the law has no anti-windup)
    assert np.sign(st[0, S_THETA:S_THETA + N_RULES].sum()) == sign
    # a large adaptive term saturates too
    state = initial_state()
    state[:, S_THETA:S_THETA + N_RULES] = sign * 1e3
    u, _, _ = _step(state, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), _cp(0.0, 0.0, 0.0))
    np.testing.assert_array_equal(u, [sign * 40.0, sign * 40.0])


def test_python_loop_with_kernel_plant_reproduces_simulate():
    """fjr_rt.verify's loop (controller_step, measure, command_on_bus, ZOH) with the kernel's RK4
    as the plant step gives simulate() bit for bit: the reference comparison differs only in the
    integrator."""
    cfg = with_duration(load_config(case=1), 0.3)
    p = pack_plant(cfg.plant)
    substeps = cfg.simulation.substeps

    def kernel_step(x, u, t, dt):
        x = x.copy()
        rk4_period(x, u, t, dt, substeps, p)
        return x

    ref = reference_closed_loop(cfg, advance=kernel_step)
    tr = simulate(cfg)
    np.testing.assert_array_equal(ref.theta, tr.pair("theta"))
    np.testing.assert_array_equal(ref.u, tr.pair("u"))
    assert ref.cost == tr.cost
    # the cost is the rectangle rule of docs/model.md §5 on the recorded errors
    E = tr.pair("E")[:-1]
    assert tr.cost == pytest.approx((E**2).sum() * TS / 0.3, rel=1e-12)


# ---- kernel vs stiff reference, closed loop ---------------------------------------------------
def test_closed_loop_case2_matches_stiff_reference():
    """Case 2 (paper gains, saturated most of the time): the quantized commands are identical
    sample for sample, so the two runs differ only by integration error (measured 6e-10 rad
    over 0.5 s, rel dCF 2e-10; over 20 s see docs/verification.md)."""
    a = compare_closed_loop(with_duration(load_config(case=2), 0.4), case=2, method="LSODA",
                            rtol=1e-9, atol=1e-12)
    assert a.max_du == 0.0
    assert a.max_dtheta <= 1e-7, a.max_dtheta
    assert a.rel_dcf <= 1e-7, a.rel_dcf


def test_closed_loop_case1_matches_stiff_reference():
    """Case 1: the inner loop switches between rules with the sign of the raw de (a difference of
    quantized angles, kd = 2), and the adaptive parameters of the rules differ by volts. One
    encoder count of difference flips a rule, and the command jumps by several volts (max |du|
    ~ 14-19 V). Before the first such flip (~50 ms) the runs agree to integration error; after it
    they stay close because the loop is stable: |dtheta| is bounded by ~1e-3 rad, and the
    kernel run at 2 vs 16 substeps differs by the same amount, so this is the loop's sensitivity,
    not an integration error. Tolerances: 5e-3 rad and 1e-3 relative CF (measured 4e-4, 2e-4)."""
    cfg = with_duration(load_config(case=1), 0.4)
    a = compare_closed_loop(cfg, case=1, method="LSODA", rtol=1e-9, atol=1e-12)
    assert a.max_dtheta <= 5e-3, a.max_dtheta
    assert a.rel_dcf <= 1e-3, a.rel_dcf
    assert a.first_diverging_t >= 0.02  # early samples: same commands to the microvolt
    # before the first command difference the trajectories agree to integration error
    early = compare_closed_loop(with_duration(cfg, 0.02), case=1)
    assert early.max_du <= 1e-6 and early.max_dtheta <= 1e-8, (early.max_du, early.max_dtheta)
    assert math.isfinite(a.cf_reference) and a.cf_reference > 0
