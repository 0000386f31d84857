"""The afc_ff controller (ours, beyond the paper): its law, its bounds, and lock-step HIL
equal to fjr-sim bit for bit."""

from __future__ import annotations


import numpy as np
import pytest

from fjr_rt.config import ConfigError, load_config
from fjr_rt.controller import (
    C_GEAR_NOM, C_KD, C_KI, C_KP, KIND_AFC, KIND_AFC_FF, S_INTEGRAL, S_THETA, controller_step,
    initial_state,
)
from fjr_rt.sim import pack_controller, simulate

from hil_helpers import TS, Procs, bus_overlay, hil_bus, procs, scaled  # noqa: F401

AFC_FF = {"controller": {"kind": "afc_ff", "gains": {"kp": 1.0, "kd": 0.3, "ki": 2.0},
                         "gamma1": 20.0, "derivative_cutoff_hz": 200.0,
                         "inner_derivative_cutoff_hz": 10.0, "leakage": 0.1, "theta_box": 30.0,
                         "slew_rate": 20000.0}}


def _cfg(tmp_path, overlay=AFC_FF, duration=None):
    import yaml

    path = tmp_path / "afc_ff.yaml"
    data = dict(overlay)
    if duration is not None:
        data = {**data, "simulation": {"duration": duration}}
    path.write_text(yaml.safe_dump(data))
    return path, load_config(path, case=2)


def test_outer_loop_is_reference_feed_forward_through_the_gear(tmp_path):
    _, cfg = _cfg(tmp_path)
    cp = pack_controller(cfg)
    st = initial_state()
    theta = np.array([0.1, -0.2])
    theta_d = np.array([0.3, 0.1])
    _, new, diag = controller_step(KIND_AFC_FF, st, theta, np.zeros(2), np.zeros(2), theta_d, cp)
    err = theta_d - theta
    expected = (theta_d + cp[C_KP] * err + cp[C_KI] * cfg.controller.ts * err) / cp[C_GEAR_NOM]
    np.testing.assert_allclose(diag[:, 3], expected, rtol=1e-14)  # dE = 0 at the first step
    assert cp[C_KD] == 0.3
    # the paper's AFC on the same input has no feed-forward and no 1/r
    _, _, d2 = controller_step(KIND_AFC, st, theta, np.zeros(2), np.zeros(2), theta_d, cp)
    assert not np.allclose(d2[:, 3], expected)


def test_projection_bounds_theta_and_anti_windup_freezes_integrator(tmp_path):
    _, cfg = _cfg(tmp_path)
    cp = pack_controller(cfg)
    st = initial_state()
    zero = np.zeros(2)
    # a huge rotor error for many periods: Theta would grow without bound and u saturates
    for _ in range(2000):
        u, st, _ = controller_step(KIND_AFC_FF, st, zero, np.full(2, -500.0), zero, np.full(2, 0.5), cp)
    assert np.all(np.abs(st[:, S_THETA:S_THETA + 9]) <= 30.0)
    assert np.all(u == 40.0)
    # the integrator only moved in the first period (afterwards the command sat at +u_max)
    np.testing.assert_allclose(st[:, S_INTEGRAL], cfg.controller.ts * 0.5, rtol=1e-12)


def test_new_keys_are_validated(tmp_path):
    import yaml

    for bad, key in (({"controller": {"theta_box": -1.0}}, "controller.theta_box"),
                     ({"controller": {"gear_nominal": 0.0}}, "controller.gear_nominal"),
                     ({"simulation": {"command_delay": 2}}, "simulation.command_delay"),
                     ({"controller": {"kind": "afc_fff"}}, "controller.kind")):
        p = tmp_path / "bad.yaml"
        p.write_text(yaml.safe_dump(bad))
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            load_config(p)


@pytest.mark.parametrize("kind", [KIND_AFC, KIND_AFC_FF])
def test_command_delay_sends_each_command_one_period_later(kind, tmp_path):
    from fjr_rt.controller import C_DELAY

    _, cfg = _cfg(tmp_path)
    cp = pack_controller(cfg)
    cpd = cp.copy()
    cpd[C_DELAY] = 1.0
    rng = np.random.default_rng(3)
    st, std = initial_state(), initial_state()
    prev = np.zeros(2)
    for _ in range(50):
        args = (rng.normal(size=2), rng.normal(size=2) * 50, rng.normal(size=2), rng.normal(size=2))
        u, st, _ = controller_step(kind, st, *args, cp)
        ud, std, _ = controller_step(kind, std, *args, cpd)
        assert np.array_equal(ud, prev)
        prev = u


def test_lockstep_afc_ff_equals_offline_bit_for_bit(procs, hil_bus, tmp_path):
    duration = 2.0
    overlay, cfg = _cfg(tmp_path, duration=duration)
    bus = bus_overlay(tmp_path / "bus.yaml", lockstep_timeout=scaled(10.0), startup_timeout=scaled(60.0))
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "lockstep", 2, configs=[overlay, bus])
    emu.wait_event("state", new="operational", timeout=60)
    ctl = procs.start("controller", hil_bus, tmp_path / "controller", "lockstep", 2,
                      configs=[overlay, bus], duration=duration)
    assert ctl.wait(timeout=120 + 20 * duration) == 0, ctl.stderr()
    emu.signal(15)
    assert emu.wait(timeout=30) == 0, emu.stderr()
    tr = simulate(cfg)
    steps = int(round(duration / TS))
    assert len(tr.data) == steps + 1
    cols, c = ctl.trace()
    ecols, e = emu.trace()
    cyc = c[:, cols.index("cycle")].astype(int)
    assert cyc.tolist() == list(range(steps + 1))
    est = e[:, ecols.index("step")].astype(int)
    u = c[:, [cols.index("u1"), cols.index("u2")]]
    th = e[:, [ecols.index("theta1"), ecols.index("theta2")]]
    Th = c[:, [cols.index("Theta_norm1"), cols.index("Theta_norm2")]]
    assert np.array_equal(u, tr.pair("u")[cyc])
    assert np.array_equal(Th, tr.pair("Theta_norm")[cyc])
    assert np.array_equal(th, tr.pair("theta")[est])
    assert np.abs(u).max() > 1.0  # the run did something
