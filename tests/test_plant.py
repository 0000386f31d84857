"""Plant of docs/model.md §1: the compiled fixed-step kernel against the independent scipy
reference (open loop, Radau rtol 1e-10), energy conservation, static equilibrium, and the
structure of the Coriolis matrix."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fjr_rt.config import SimulationConfig, load_config
from plant_emulator.dynamics import derivatives, motor_voltage, rk4_period, total_energy
from plant_emulator.params import (
    N_STATES, X_IA, X_THETA, PlantParams, equilibrium_voltage, pack_plant, static_equilibrium,
)
from plant_emulator.reference import integrate_period, make_rhs, matrices

TS = 1e-3  # control period of the default config, s
SUBSTEPS = SimulationConfig().substeps


def run_open_loop(params: PlantParams, profile, segment: float, duration: float):
    """Drive kernel and reference with the same piecewise-constant command.

    ``profile(t)`` gives the command (2,) held over [t, t + segment). The kernel steps at the
    control period (RK4, default substeps), the reference restarts Radau at each segment (and at
    each voltage-pulse edge). Returns the max |dtheta| and max |dIa| over the segment ends.
    """
    p = pack_plant(params)
    x = params.x0().copy()
    xr = x.copy()
    per_segment = int(round(segment / TS))
    n_segments = int(round(duration / segment))
    d_theta = d_ia = 0.0
    for k in range(n_segments):
        t_seg = k * segment
        u = np.asarray(profile(t_seg), dtype=float)
        for i in range(per_segment):
            rk4_period(x, u, t_seg + i * TS, TS, SUBSTEPS, p)
        xr = integrate_period(params, xr, u, t_seg, segment, method="Radau", rtol=1e-10, atol=1e-12)
        d_theta = max(d_theta, np.abs(x[X_THETA:X_THETA + 2] - xr[X_THETA:X_THETA + 2]).max())
        d_ia = max(d_ia, np.abs(x[X_IA:X_IA + 2] - xr[X_IA:X_IA + 2]).max())
    assert np.isfinite(x).all()
    return d_theta, d_ia, x


def steps_and_sine(t: float) -> np.ndarray:
    """Voltage steps on motor 1 (one beyond the 40 V drive limit), a sinusoid on motor 2."""
    step = 8.0 if t < 5.0 else (-4.0 if t < 10.0 else (45.0 if t < 11.0 else 3.0))
    return np.array([step, 6.0 * np.sin(2.0 * np.pi * t / 8.0) + 2.0])


def test_open_loop_matches_radau_20s(nominal_plant):
    """Issue 2: max |dtheta| <= 1e-6 rad, |dIa| <= 1e-5 A over 20 s (20 solver restarts).

    Measured: 3e-11 rad, 6e-10 A (docs/verification.md). Segments of 1 s keep the reference
    at ~15 s; with 50 ms segments it takes minutes and agrees just as well."""
    d_theta, d_ia, x = run_open_loop(nominal_plant, steps_and_sine, segment=1.0, duration=20.0)
    assert d_theta <= 1e-6, d_theta
    assert d_ia <= 1e-5, d_ia
    assert np.ptp(x[:2]) > 0 or np.abs(x[:2]).max() > 0.1  # the arm actually moved


def test_open_loop_case3_plant_pulse_and_disturbance():
    """Case 3 plant: 80 % parameters, 4 V pulse (edges at 0.7, 1.3, 2.7, 3.3 s) and tau_d."""
    params = load_config(case=3).plant
    assert params.effective().motor.R[0] == pytest.approx(0.8 * 1.26)
    assert params.voltage_pulse.amplitude == 4.0
    d_theta, d_ia, _ = run_open_loop(
        params, lambda t: np.array([10.0 - 2.0 * t, 6.0 * np.cos(t)]), segment=0.5, duration=4.0)
    assert d_theta <= 1e-6, d_theta
    assert d_ia <= 1e-5, d_ia


def test_kernel_rhs_equals_reference_rhs(nominal_plant):
    """The kernel's derivatives and the matrix formulation agree pointwise (random states)."""
    rng = np.random.default_rng(1)
    params = replace(nominal_plant, tau_d=replace(nominal_plant.tau_d, cos_amplitude=(-3.0, 0.5),
                                                  sin_amplitude=(0.2, 3.0)))
    p = pack_plant(params)
    dx = np.empty(N_STATES)
    um = np.empty(2)
    for _ in range(200):
        x = rng.normal(size=N_STATES) * np.array([2, 2, 3, 3, 200, 200, 300, 300, 20, 20])
        u = rng.uniform(-60, 60, size=2)
        t = rng.uniform(0, 20)
        motor_voltage(t, u, p, um)
        derivatives(t, x, um, p, dx)
        ref = make_rhs(params, lambda _t, _u=np.clip(u, -40, 40): _u)(t, x)
        np.testing.assert_allclose(dx, ref, rtol=1e-10, atol=1e-9 * np.abs(ref).max())


def _energy_drift(params: PlantParams, substeps: int, seconds: float = 5.0) -> float:
    """Max relative change of total energy over ``seconds`` from a loaded, moving state, u = 0."""
    p = pack_plant(params)
    x = np.array([0.4, -0.7, 0.5, -0.3, 0.4 / 0.01 + 3.0, -0.7 / 0.01 - 2.0, 5.0, -8.0, 2.0, -1.5])
    e0 = total_energy(x, p)
    assert abs(e0) > 1.0
    u = np.zeros(2)
    worst = 0.0
    for k in range(int(round(seconds / TS))):
        rk4_period(x, u, k * TS, TS, substeps, p)
        if k % 50 == 49:
            worst = max(worst, abs(total_energy(x, p) - e0) / abs(e0))
    return worst


@pytest.mark.parametrize("gravity", [9.8, 0.0])
def test_energy_conserved_without_losses(nominal_plant, gravity):
    """R = B = 0, u = 0, tau_d = 0 (and Km = Kb): total energy constant to 1e-6 relative over 5 s.

    With g = 0 the energy is only kinetic, spring and magnetic (~3 J), so the
    electro-mechanical power exchange (Km Ia w = Kb w Ia) is checked without gravity dominating.
    Without R the ~600 rad/s rotor/inductance mode is undamped and RK4 at the default 0.5 ms
    step dissipates it slightly (drift 1.7e-5 with gravity, 2.5e-4 without, over 5 s): that is
    integrator error, not model error, so the conservation check runs at 8 substeps, and the
    h^5 convergence between 4 and 8 substeps shows the remaining drift is the integrator's.
    """
    lossless = replace(
        nominal_plant,
        motor=replace(nominal_plant.motor, R=(0.0, 0.0), B=(0.0, 0.0)),
        links=replace(nominal_plant.links, g=gravity),
    )
    drift8 = _energy_drift(lossless, 8)
    assert drift8 <= 1e-6, drift8
    drift4 = _energy_drift(lossless, 4)
    assert 16.0 < drift4 / drift8 < 64.0  # RK4: global error ~ h^4, energy drift ~ h^5 here
    # with the nominal losses the same start does dissipate: the check can see a change
    lossy = replace(nominal_plant, links=replace(nominal_plant.links, g=gravity))
    assert _energy_drift(lossy, SUBSTEPS, seconds=0.5) > 1e-3


@pytest.mark.parametrize("theta", [(0.0, 0.0), (-0.5, -0.3), (0.3, 0.4)])
def test_static_equilibrium_stays_put(nominal_plant, theta):
    x_eq = static_equilibrium(nominal_plant, theta)
    u = equilibrium_voltage(nominal_plant, x_eq)
    p = pack_plant(nominal_plant)
    # r theta_m = theta + K^-1 g(theta) (docs/model.md §1)
    _, _, g = matrices(nominal_plant, np.array(theta), np.zeros(2))
    np.testing.assert_allclose(0.01 * x_eq[4:6], np.array(theta) + g / 500.0, rtol=1e-14, atol=1e-15)
    dx = np.empty(N_STATES)
    um = np.empty(2)
    motor_voltage(0.0, u, p, um)
    derivatives(0.0, x_eq, um, p, dx)
    assert np.abs(dx).max() < 1e-9
    x = x_eq.copy()
    for k in range(3000):
        rk4_period(x, u, k * TS, TS, SUBSTEPS, p)
    assert np.abs(x - x_eq).max() < 1e-9, np.abs(x - x_eq).max()


def test_equilibrium_initial_state_option(nominal_plant):
    params = replace(nominal_plant, initial_state="equilibrium")
    np.testing.assert_array_equal(params.x0(), static_equilibrium(nominal_plant, (0.0, 0.0)))


def _d_dot(params, theta, dtheta, eps=1e-6):
    d_plus, _, _ = matrices(params, theta + eps * dtheta, dtheta)
    d_minus, _, _ = matrices(params, theta - eps * dtheta, dtheta)
    return (d_plus - d_minus) / (2 * eps)


def test_coriolis_skew_symmetry_and_lagrange_form(nominal_plant):
    """D' - 2C is skew-symmetric, and C dtheta = D' dtheta - 1/2 d/dtheta (dtheta^T D dtheta)."""
    rng = np.random.default_rng(7)
    for _ in range(100):
        theta = rng.uniform(-np.pi, np.pi, 2)
        dtheta = rng.normal(scale=3.0, size=2)
        D, C, _ = matrices(nominal_plant, theta, dtheta)
        d_dot = _d_dot(nominal_plant, theta, dtheta)
        n = d_dot - 2.0 * C
        scale = np.abs(d_dot).max() + np.abs(C).max()
        assert np.abs(n + n.T).max() <= 1e-7 * scale
        grad = np.empty(2)
        for k in range(2):
            step = np.zeros(2)
            step[k] = 1e-6
            dp, _, _ = matrices(nominal_plant, theta + step, dtheta)
            dm, _, _ = matrices(nominal_plant, theta - step, dtheta)
            grad[k] = dtheta @ (dp - dm) @ dtheta / 2e-6
        np.testing.assert_allclose(C @ dtheta, d_dot @ dtheta - 0.5 * grad, rtol=1e-6,
                                   atol=1e-6 * scale * np.abs(dtheta).max())


def test_kernel_voltage_saturation_and_pulse():
    p = pack_plant(load_config(case=3).plant)
    out = np.empty(2)
    motor_voltage(0.5, np.array([100.0, -100.0]), p, out)  # before the pulse delay
    np.testing.assert_array_equal(out, [40.0, -40.0])
    motor_voltage(1.0, np.array([1.0, -1.0]), p, out)  # inside the first pulse (0.7 .. 1.3 s)
    np.testing.assert_array_equal(out, [5.0, 3.0])
    motor_voltage(1.5, np.array([1.0, -1.0]), p, out)  # between pulses
    np.testing.assert_array_equal(out, [1.0, -1.0])


def test_kernel_voltage_lanes_with_their_own_pulse_equal_one_lane():
    """The drive of a block of lanes: one pulse for all when the lanes share it, one per lane
    when any of its four parameters differs in any lane (here in the second or the last lane),
    each lane equal to motor_voltage on its own parameters, bit for bit."""
    from plant_emulator.dynamics import _motor_voltage_lanes
    from plant_emulator.params import P_PULSE_AMP, P_PULSE_DELAY, P_PULSE_PERIOD, P_PULSE_WIDTH

    base = pack_plant(load_config(case=3).plant)  # a pulse: 0.7 s delay, 1 s period
    lanes = 5
    u = np.ascontiguousarray(np.linspace(-60.0, 60.0, 2 * lanes).reshape(2, lanes))
    layouts = [{}]
    for index, delta in ((P_PULSE_AMP, 2.0), (P_PULSE_DELAY, 0.25), (P_PULSE_PERIOD, 0.5), (P_PULSE_WIDTH, -0.3)):
        layouts += [{(index, 1): delta}, {(index, lanes - 1): delta}]
    for layout in layouts:
        p = np.repeat(base[:, None], lanes, axis=1)
        for (index, lane), delta in layout.items():
            p[index, lane] += delta
        p = np.ascontiguousarray(p)
        for t in (0.5, 0.8, 1.0, 1.2, 1.45, 1.6, 2.05):
            out = np.empty((2, lanes))
            _motor_voltage_lanes(t, u, p, out, lanes)
            for lane in range(lanes):
                want = np.empty(2)
                motor_voltage(t, u[:, lane].copy(), p[:, lane].copy(), want)
                assert np.array_equal(out[:, lane], want), (layout, t, lane)


@pytest.mark.parametrize("amplitude", [1.0, -2.5])
def test_kernel_voltage_pulse_edges(amplitude):
    """High on [delay + k period, delay + k period + width period): at the rising edge, not at
    the falling one, never before the first delay (also when the phase before it would fall in
    a pulse), and a unit amplitude is a pulse like any other."""
    from plant_emulator.dynamics import voltage_pulse
    from plant_emulator.params import PlantParams, VoltagePulse

    p = pack_plant(PlantParams(voltage_pulse=VoltagePulse(amplitude=amplitude, period=1.0, delay=1.0, width=0.5)))
    for t, want in ((0.0, 0.0), (0.2, 0.0), (0.99, 0.0), (1.0, amplitude), (1.25, amplitude), (1.5, 0.0),
                    (1.75, 0.0), (2.0, amplitude), (3.49, amplitude), (3.5, 0.0)):
        assert voltage_pulse(t, p) == want, t


@pytest.mark.parametrize("links, cos_amp, sin_amp", [
    (dict(l1=0.8, l2=1.3, m1=0.7, m2=1.6), (0.0, 0.5), (0.2, 0.0)),  # one zero amplitude each
    (dict(l1=1.2, l2=0.6, m1=1.1, m2=0.9), (0.0, 0.0), (0.0, 2.0)),
    (dict(l1=0.9, l2=1.1, m1=1.3, m2=0.8), (0.0, 0.0), (0.0, 0.0)),  # no disturbance: the skip
    # one unit amplitude alone, in each of the four places the shortcut tests
    *[(dict(l1=0.9, l2=1.1, m1=1.3, m2=0.8), (float(i == 0), float(i == 1)), (float(i == 2), float(i == 3)))
      for i in range(4)],
])
def test_kernel_rhs_equals_reference_rhs_other_plants(nominal_plant, links, cos_amp, sin_amp):
    """As above on arms with other link lengths and masses (not 1 m, not 1 kg: a product that
    would only be right for unit values shows), motors that differ per joint (a joint-1 value
    read for joint 2 shows) and disturbances with zero amplitudes (the kernel skips the trig
    calls only when all four are zero)."""
    rng = np.random.default_rng(2)
    m = nominal_plant.motor
    motor = replace(m, **{n: (getattr(m, n)[0], getattr(m, n)[1] * f) for n, f in
                          (("R", 1.3), ("Kb", 0.8), ("L", 1.5), ("J", 0.7), ("B", 2.0), ("r", 1.2),
                           ("K", 0.6), ("Km", 1.1))})
    params = replace(nominal_plant, motor=motor, links=replace(nominal_plant.links, **links),
                     tau_d=replace(nominal_plant.tau_d, cos_amplitude=cos_amp, sin_amplitude=sin_amp))
    p = pack_plant(params)
    dx = np.empty(N_STATES)
    um = np.empty(2)
    for _ in range(100):
        x = rng.normal(size=N_STATES) * np.array([2, 2, 3, 3, 200, 200, 300, 300, 20, 20])
        u = rng.uniform(-30, 30, size=2)
        t = rng.uniform(0.1, 20)
        motor_voltage(t, u, p, um)
        derivatives(t, x, um, p, dx)
        ref = make_rhs(params, lambda _t, _u=u: _u)(t, x)
        np.testing.assert_allclose(dx, ref, rtol=1e-10, atol=1e-9 * np.abs(ref).max())
