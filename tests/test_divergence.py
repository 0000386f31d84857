"""A diverged run: the arm leaves its operating envelope (plant.envelope).

Offline, the closed loop stops at the first state outside the envelope and costs
DIVERGED_COST in every entry point (simulate, the batch kernels, the tuner's metrics); in a
lock-step HIL run the emulator stops at the same step with ``envelope_exceeded``, latches the
drive and faults, and the controller fails safe."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fjr_rt.batch import M_CF, M_DIVERGED, cost_of_params, effort_cost, evaluate_rows, sequential_metrics
from fjr_rt.config import load_config
from fjr_rt.sim import DIVERGED_COST, cost_of_gains, pack_controller, simulate
from hil_helpers import bus_overlay, hil_bus, procs, scaled  # noqa: F401 (fixtures)
from plant_emulator.params import Envelope

LIMIT = 0.02  # rad: the case-1 arm passes it after 67 ms
DURATION = 4.0


def _cfg(limit: float | None = LIMIT):
    cfg = load_config(case=1)
    plant = cfg.plant if limit is None else dataclasses.replace(
        cfg.plant, envelope=Envelope(theta_abs_max=limit))
    return dataclasses.replace(cfg, plant=plant,
                               simulation=dataclasses.replace(cfg.simulation, duration=DURATION))


@pytest.fixture(scope="module")
def runs():
    return simulate(_cfg(None)), simulate(_cfg())


def test_offline_run_stops_at_the_first_state_outside_the_envelope(runs):
    free, div = runs
    assert not free.diverged and free.cost < 1.0
    theta = np.abs(free.pair("theta"))
    k_out = int(np.argmax((theta > LIMIT).any(axis=1)))  # first sample outside
    assert 20 < k_out < len(free.data) - 1
    assert div.diverged and div.cost == DIVERGED_COST
    # every sample up to the last one inside is recorded, bit for bit the free run's
    assert len(div.data) == k_out
    np.testing.assert_array_equal(div.data, free.data[:k_out])


def test_every_cost_entry_point_returns_the_penalty():
    cfg = _cfg()
    g = cfg.controller.gains
    gains = np.array([[g.kp, g.kd, g.ki]])
    assert cost_of_gains(cfg, gains).tolist() == [DIVERGED_COST]
    assert cost_of_gains(_cfg(None), gains)[0] < 1.0
    assert cost_of_params(cfg, ("kp", "kd", "ki"), gains).tolist() == [DIVERGED_COST]
    assert cost_of_params(cfg, ("kp",), [[g.kp]], cost="effort").tolist() == [DIVERGED_COST]
    m = sequential_metrics(cfg)
    assert m[M_DIVERGED] == 1.0 and m[M_CF] == DIVERGED_COST
    rows = evaluate_rows(cfg, np.stack([pack_controller(cfg)] * 2))
    assert rows[:, M_DIVERGED].tolist() == [1.0, 1.0] and rows[:, M_CF].tolist() == [DIVERGED_COST] * 2
    assert effort_cost(rows).tolist() == [DIVERGED_COST] * 2
    free = sequential_metrics(_cfg(None))
    assert free[M_DIVERGED] == 0.0 and free[M_CF] < 1.0


def test_lockstep_emulator_stops_at_the_same_step(procs, hil_bus, tmp_path, runs):
    """The emulator integrates the same steps as fjr-sim, leaves the envelope at the same step,
    records ``envelope_exceeded``, latches the drive and exits in FAULT; the controller, left
    without feedback, fails safe (feedback_timeout, zero commands)."""
    _free, div = runs
    cfg = tmp_path / "envelope.yaml"
    cfg.write_text(f"plant:\n  envelope:\n    theta_abs_max: {LIMIT}\n"
                   + "bus: " + json.dumps({"lockstep_timeout": scaled(2.0)}) + "\n")
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "lockstep", 1, configs=[cfg])
    emu.wait_event("state", new="operational", timeout=60)
    ctl = procs.start("controller", hil_bus, tmp_path / "controller", "lockstep", 1, configs=[cfg],
                      duration=DURATION)
    assert emu.wait(120) == 3, emu.stderr()
    assert ctl.wait(60) == 3, ctl.stderr()
    k_out = len(div.data)  # first step whose end state is outside
    ev = emu.event("envelope_exceeded")
    assert ev is not None and ev["t_sim"] == pytest.approx(k_out * 0.001, abs=1e-9)
    s = emu.summary()
    assert s["state"] == "fault" and s["fault_reason"] == "envelope_exceeded" and s["latched"] is True
    assert emu.event("drive_latched", reason="envelope_exceeded") is not None
    cols, tr = emu.trace()
    steps = tr[:, cols.index("step")].astype(int)
    assert steps[-1] == k_out  # the step that left the envelope is recorded, nothing after
    theta = tr[:, [cols.index("theta1"), cols.index("theta2")]]
    np.testing.assert_array_equal(theta[steps < k_out], div.pair("theta")[steps[steps < k_out]])
    assert np.abs(theta[-1]).max() > LIMIT
    c = ctl.summary()
    assert c["state"] == "fault" and c["fault_reason"] == "feedback_timeout"
