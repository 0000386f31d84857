"""Every control law (afc, cascade_pd, fbl, afc_ff) and both derivative low-pass filters against an
independent step-by-step implementation written from the docstrings of fjr_rt.controller
(docs/model.md §3, law (12), and afc_ff's feed-forward, anti-windup, leakage, projection, slew
limit and gravity feed-forward), over a random input sequence: a sign, a coefficient or a state
update changed anywhere in the compiled step makes u, e, de or theta_md differ."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fjr_rt.config import Config, ControllerConfig, Gains
from fjr_rt.controller import (
    D_E, D_SMALL_DE, D_SMALL_E, D_THETA_MD, D_XI, N_DIAG, S_INTEGRAL, S_SAT_DIR, S_THETA, controller_step,
    controller_step_lanes, initial_state,
    lowpass_coefficient, theta_norm,
)
from fjr_rt.fuzzy import N_RULES
from fjr_rt.kinds import kind_code
from fjr_rt.sim import pack_controller
from plant_emulator.params import gravity


#: the kinds written out independently here (afc_ff also has its own tests: tests/test_afc_ff.py)
LAWS = ("afc", "cascade_pd", "fbl", "afc_ff")


def _mu_n(x):
    return 1.0 if x <= -1 else (1 - 2 * (x + 1) ** 2 if x <= -0.5 else (2 * x * x if x <= 0 else 0.0))


def _mu_p(x):
    return 0.0 if x <= 0 else (2 * x * x if x <= 0.5 else (1 - 2 * (x - 1) ** 2 if x <= 1 else 1.0))


def _xi(e, de, sigma):
    ma = (_mu_n(e), math.exp(-e * e / (2 * sigma * sigma)), _mu_p(e))
    mb = (_mu_n(de), math.exp(-de * de / (2 * sigma * sigma)), _mu_p(de))
    w = np.array([ma[a] * mb[b] for a in range(3) for b in range(3)])
    return w / w.sum()


class Law:
    """One joint of the controller, plainly."""

    def __init__(self, c: ControllerConfig) -> None:
        self.c = c
        self.a_out = lowpass_coefficient(c.derivative_cutoff_hz, c.ts)
        self.a_in = lowpass_coefficient(c.inner_derivative_cutoff_hz, c.ts)
        self.first = True
        self.E_prev = self.e_prev = self.integral = self.dE_f = self.de_f = 0.0
        self.ia_prev = self.md_prev = self.u_prev = 0.0
        self.sat = 0  # afc_ff: -1 / 0 / +1, the last command at -u_max / inside / +u_max
        self.Theta = np.zeros(N_RULES)
        self.seen: set[str] = set()  # afc_ff branches taken (the tests check they were exercised)

    def step(self, theta_d, theta, theta_m, ia, deflection=0.0):
        """deflection: afc_ff's gravity feed-forward g_j(theta_d) / K_j (link rad)."""
        c, ts = self.c, self.c.ts
        E = theta_d - theta
        dE = self.a_out * self.dE_f + (1 - self.a_out) * (0.0 if self.first else (E - self.E_prev) / ts)
        self.dE_f, self.E_prev = dE, E
        if c.kind == "afc_ff" and c.anti_windup and self.sat != 0 and self.sat * E >= 0:
            self.seen.add("frozen")  # saturated and E pushes further into the limit
        else:
            if self.sat != 0:
                self.seen.add("integrating while saturated")
            self.integral += ts * E
        md = c.gains.kp * E + c.gains.kd * dE + c.gains.ki * self.integral
        if c.kind == "afc_ff":  # link-unit gains, reference feed-forward through the nominal gear
            md = (theta_d + md) / c.gear_nominal
            if c.gravity_feedforward:
                md += deflection / c.gear_nominal
        e = md - theta_m
        de = self.a_in * self.de_f + (1 - self.a_in) * (0.0 if self.first else (e - self.e_prev) / ts)
        self.de_f, self.e_prev = de, e
        if c.kind == "afc":
            xi = _xi(e, de, c.sigma)
            u = float(self.Theta @ xi) + c.kb_nominal * e
            self.Theta = self.Theta + ts * c.gamma1 * e * xi / c.kb_nominal
        elif c.kind == "afc_ff":
            xi = _xi(e, de, c.sigma)
            u = float(self.Theta @ xi) + c.kb_nominal * e
            if c.slew_rate > 0 and not self.first and abs(u - self.u_prev) > c.slew_rate * ts:
                self.seen.add("slew up" if u > self.u_prev else "slew down")
                u = self.u_prev + math.copysign(c.slew_rate * ts, u - self.u_prev)
            self.Theta = self.Theta + ts * (c.gamma1 * e * xi / c.kb_nominal - c.leakage * self.Theta)
            if c.theta_box > 0 and np.abs(self.Theta).max() > c.theta_box:
                self.seen.add("box")
                self.Theta = np.clip(self.Theta, -c.theta_box, c.theta_box)
        elif c.kind == "cascade_pd":
            u = c.inner_kp * e + c.inner_kd * de
        else:  # fbl, law (12): u = R ia + L dia/dt + Kb (d theta_md/dt + alpha e)
            dia = 0.0 if self.first else (ia - self.ia_prev) / ts
            dmd = 0.0 if self.first else (md - self.md_prev) / ts
            u = c.r_nominal * ia + c.l_nominal * dia + c.kb_nominal * (dmd + c.fbl_alpha * e)
        self.ia_prev, self.md_prev, self.first = ia, md, False
        u = max(-c.u_max, min(c.u_max, u))
        self.u_prev = u
        self.sat = 1 if u >= c.u_max else (-1 if u <= -c.u_max else 0)
        if self.sat:
            self.seen.add("saturated")
        return u, E, e, de, md


def _config(kind: str, **kw) -> ControllerConfig:
    base = dict(kind=kind, gains=Gains(kp=3.0, kd=0.7, ki=2.0), gamma1=150.0, sigma=0.4,
                inner_kp=2.5, inner_kd=0.03, r_nominal=1.1, l_nominal=0.002, fbl_alpha=40.0, u_max=1e3,
                gear_nominal=0.2)
    base.update(kw)
    return ControllerConfig(**base)


def _inputs(n: int, seed: int):
    """A smooth-ish random sequence of (theta_d, theta, theta_m, ia) per joint, (n, 4, 2)."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(scale=(0.002, 0.002, 0.02, 0.05), size=(n, 2, 4)).cumsum(axis=0)
    return np.transpose(steps + rng.normal(scale=0.3, size=(1, 2, 4)), (0, 2, 1))


def _compare(c: ControllerConfig, n: int = 40, seed: int = 1) -> list[Law]:
    cfg = dataclasses.replace(Config(), controller=c)
    cp = pack_controller(cfg)
    kind = kind_code(c.kind)
    st = initial_state()
    laws = [Law(c), Law(c)]
    for k, (theta_d, theta, theta_m, ia) in enumerate(_inputs(n, seed)):
        u, st, diag = controller_step(kind, st, theta, theta_m, ia, theta_d, cp)
        # the nominal plant's static spring deflection, from plant_emulator (not the controller)
        deflection = gravity(cfg.plant, theta_d) / np.array(cfg.plant.motor.K)
        for j in range(2):
            want_u, E, e, de, md = laws[j].step(theta_d[j], theta[j], theta_m[j], ia[j], deflection[j])
            got = (u[j], diag[j, D_E], diag[j, D_SMALL_E], diag[j, D_SMALL_DE], diag[j, D_THETA_MD])
            np.testing.assert_allclose(got, (want_u, E, e, de, md), rtol=1e-9, atol=1e-12,
                                       err_msg=f"{c.kind}, step {k}, joint {j}: u, E, e, de, theta_md")
            if c.kind in ("afc", "afc_ff"):
                np.testing.assert_allclose(diag[j, D_XI:], _xi(e, de, c.sigma), rtol=1e-12, atol=1e-15)
                assert theta_norm(st, j) == pytest.approx(float(np.linalg.norm(laws[j].Theta)), rel=1e-9)
                np.testing.assert_allclose(st[j, S_THETA:S_THETA + N_RULES], laws[j].Theta, rtol=1e-9, atol=1e-12)
    return laws


@pytest.mark.parametrize("kind", LAWS)
def test_law_matches_independent_step(kind):
    _compare(_config(kind))


@pytest.mark.parametrize("kind", LAWS)
def test_law_with_both_derivative_filters(kind):
    _compare(_config(kind, derivative_cutoff_hz=30.0, inner_derivative_cutoff_hz=80.0), seed=2)


@pytest.mark.parametrize("kind", LAWS)
def test_law_saturates(kind):
    _compare(_config(kind, u_max=0.05, gains=Gains(kp=30.0, kd=3.0, ki=5.0)), seed=3)


@pytest.mark.parametrize("leakage, box, slew", [(3.0, 2.0, 300.0), (0.0, 1.0, 1.0), (0.5, 0.3, 0.4)])
def test_afc_ff_leakage_projection_slew_and_gravity_feed_forward(leakage, box, slew):
    """afc_ff with every option on, each one active in the run: the projection binds, the slew
    limit binds both ways (also for a box and a slew rate of 1 and below: any positive value is on)."""
    c = _config("afc_ff", derivative_cutoff_hz=30.0, inner_derivative_cutoff_hz=80.0, leakage=leakage,
                theta_box=box, slew_rate=slew, gravity_feedforward=True)
    laws = _compare(c, n=60, seed=4)
    assert {"box", "slew up", "slew down"} <= laws[0].seen | laws[1].seen


@pytest.mark.parametrize("anti_windup", [True, False])
def test_afc_ff_anti_windup_against_independent_step(anti_windup):
    """Saturated commands: with anti-windup the integrator freezes while E pushes into the limit and
    runs again when E turns back; without, it always runs. Both happen in the run."""
    c = _config("afc_ff", u_max=0.3, gains=Gains(kp=30.0, kd=3.0, ki=50.0), anti_windup=anti_windup,
                gear_nominal=0.5)
    laws = _compare(c, n=80, seed=5)
    seen = laws[0].seen | laws[1].seen
    assert "integrating while saturated" in seen
    assert ("frozen" in seen) == anti_windup


def test_afc_ff_saturated_with_zero_error_keeps_the_integrator_quietly():
    """Quantized sensors make E exactly 0 common (theta = theta_d = 0 at t = 0): saturated
    with E = 0, the integrator stays put and no floating-point warning is raised."""
    import warnings

    c = _config("afc_ff", u_max=0.3, gains=Gains(kp=30.0, kd=0.0, ki=50.0))
    cp = pack_controller(dataclasses.replace(Config(), controller=c))
    kind, z = kind_code("afc_ff"), np.zeros(2)
    _, st, _ = controller_step(kind, initial_state(), z, np.full(2, -5.0), z, np.full(2, 0.1), cp)  # saturates
    assert np.all(st[:, S_SAT_DIR] == 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(3):
            _, st2, _ = controller_step(kind, st, np.full(2, 0.1), np.full(2, -5.0), z, np.full(2, 0.1), cp)
            np.testing.assert_array_equal(st2[:, S_INTEGRAL], st[:, S_INTEGRAL])
            st = st2


def test_gravity_deflection_is_the_nominal_static_spring_deflection():
    """controller.gravity_deflection(j, theta_d, cp) = g_j(theta_d) / K_j of the nominal plant
    (plant_emulator's g), per joint, with unequal stiffnesses."""
    from fjr_rt.controller import gravity_deflection

    cfg = Config()
    cfg = dataclasses.replace(cfg, plant=dataclasses.replace(
        cfg.plant, motor=dataclasses.replace(cfg.plant.motor, K=(300.0, 700.0))))
    cp = pack_controller(cfg)
    for theta_d in (np.array([0.3, -1.1]), np.array([2.0, 0.4]), np.zeros(2)):
        want = gravity(cfg.plant, theta_d) / np.array(cfg.plant.motor.K)
        got = [gravity_deflection(j, theta_d, cp) for j in range(2)]
        np.testing.assert_allclose(got, want, rtol=1e-12)
        assert want[0] != want[1]


def test_fbl_alpha_term_pushes_u_with_the_error():
    """Law (12): at the first step (no differences) u = R ia + Kb alpha e: more alpha, more u for e > 0."""
    out = []
    for alpha in (10.0, 20.0):
        c = _config("fbl", fbl_alpha=alpha, gains=Gains(kp=1.0, kd=0.0, ki=0.0))
        cp = pack_controller(dataclasses.replace(Config(), controller=c))
        theta_d, theta, theta_m, ia = np.array([0.5, -0.5]), np.zeros(2), np.zeros(2), np.array([0.1, 0.2])
        u, _, diag = controller_step(kind_code("fbl"), initial_state(), theta, theta_m, ia, theta_d, cp)
        np.testing.assert_allclose(u, c.r_nominal * ia + c.kb_nominal * alpha * diag[:, D_SMALL_E])
        out.append(u)
    assert out[1][0] > out[0][0] > 0 and out[1][1] < out[0][1] < 0


def test_cascade_kd_term_damps_with_de():
    """Second step: u = inner_kp e + inner_kd de; e grew, so de > 0 and inner_kd adds to u."""
    c = _config("cascade_pd", gains=Gains(kp=1.0, kd=0.0, ki=0.0))
    cp = pack_controller(dataclasses.replace(Config(), controller=c))
    z = np.zeros(2)
    _, st, _ = controller_step(kind_code("cascade_pd"), initial_state(), z, z, z, np.array([0.1, 0.1]), cp)
    u, _, diag = controller_step(kind_code("cascade_pd"), st, z, z, z, np.array([0.2, 0.2]), cp)
    de = diag[0, D_SMALL_DE]
    assert de == pytest.approx(0.1 / c.ts)
    assert u[0] == pytest.approx(c.inner_kp * 0.2 + c.inner_kd * de)
    assert u[0] > c.inner_kp * 0.2


@pytest.mark.parametrize("which", ["outer", "inner"])
def test_derivative_lowpass_step_response(which):
    """An error ramp of slope s: the raw difference is 0 at the first step, then s; the filtered
    one is s (1 - a^k) at step k (first-order low-pass, a = exp(-2 pi fc Ts))."""
    fc, slope = 50.0, 0.01 / 0.001
    kw = {"derivative_cutoff_hz": fc} if which == "outer" else {"inner_derivative_cutoff_hz": fc}
    # outer: theta_md = dE (kp = ki = 0, kd = 1); inner: de of e = theta_md - theta_m, theta_md = E
    gains = Gains(kp=0.0, kd=1.0, ki=0.0) if which == "outer" else Gains(kp=1.0, kd=0.0, ki=0.0)
    c = _config("cascade_pd", gains=gains, **kw)
    cp = pack_controller(dataclasses.replace(Config(), controller=c))
    a = math.exp(-2 * math.pi * fc * c.ts)
    st = initial_state()
    z = np.zeros(2)
    for k in range(30):
        theta_d = np.full(2, 0.01 * k)
        _, st, diag = controller_step(kind_code("cascade_pd"), st, z, z, z, theta_d, cp)
        got = diag[0, D_THETA_MD] if which == "outer" else diag[0, D_SMALL_DE]
        assert got == pytest.approx(slope * (1 - a ** k), rel=1e-9, abs=1e-12), k
    assert 0.3 < a < 0.9  # the filter is neither off nor frozen at this cut-off


@pytest.mark.parametrize("amplitude, half_period", [(1.0, 20.0), (0.7, 3.0)])
def test_trajectory(amplitude, half_period):
    """theta_d(t) = A (1 - cos(pi t / T)): 0 at t = 0, A/2 at T/3, A at T/2, 2A at T."""
    from fjr_rt.controller import trajectory

    T = half_period
    for t, want in ((0.0, 0.0), (T / 3, amplitude / 2), (T / 2, amplitude), (T, 2 * amplitude),
                    (0.1, amplitude * (1 - math.cos(math.pi * 0.1 / T)))):
        assert trajectory(t, amplitude, T) == pytest.approx(want, rel=1e-12, abs=1e-15), t


def _layouts(lanes: int, rng: np.random.Generator) -> list[np.ndarray]:
    """theta_d (2, lanes) layouts: every lane on one reference, except one joint of one lane
    (the second or the last lane), and every lane its own."""
    c = 0.37
    out = [np.full((2, lanes), c)]
    for j in range(2):
        for lane in (1, lanes - 1):
            t = np.full((2, lanes), c)
            t[j, lane] += 0.25
            out.append(t)
    out.append(rng.uniform(-1.0, 1.0, (2, lanes)))
    return out


@pytest.mark.parametrize("kind", LAWS)
def test_lanes_with_their_own_references_compute_what_one_lane_does(kind):
    """controller_step_lanes over 6 lanes = controller_step per lane, bit for bit, when the lanes
    share the reference and when one lane's reference differs in one joint (afc_ff shares the
    gravity feed-forward's cosines only when every lane has the same reference)."""
    c = _config(kind, gravity_feedforward=True) if kind == "afc_ff" else _config(kind)
    cp1 = pack_controller(dataclasses.replace(Config(), controller=c))
    code, lanes, rng = kind_code(kind), 6, np.random.default_rng(8)
    for theta_d in _layouts(lanes, rng):
        inputs = rng.normal(scale=0.3, size=(2, 3, 2, lanes))  # steps, (theta, theta_m, ia), joint, lane
        st = np.repeat(initial_state()[:, :, None], lanes, axis=2)
        cp = np.repeat(cp1[:, None], lanes, axis=1)
        u, diag = np.zeros((2, lanes)), np.zeros((2, N_DIAG, lanes))
        singles = [initial_state() for _ in range(lanes)]
        for step in range(2):  # the second step runs the started branches
            th, thm, ia = (np.ascontiguousarray(inputs[step, i]) for i in range(3))
            controller_step_lanes(code, st, th, thm, ia, np.ascontiguousarray(theta_d), cp, u, diag, lanes)
            for lane in range(lanes):
                u1, singles[lane], d1 = controller_step(code, singles[lane], th[:, lane].copy(), thm[:, lane].copy(),
                                                        ia[:, lane].copy(), theta_d[:, lane].copy(), cp1)
                assert np.array_equal(u[:, lane], u1), (kind, theta_d, lane, step)
                assert np.array_equal(diag[:, :, lane], d1), (kind, lane, step)
                assert np.array_equal(st[:, :, lane], singles[lane]), (kind, lane, step)
