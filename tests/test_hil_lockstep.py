"""Lock-step HIL across two real processes equals fjr-sim bit for bit; fjr-hil end to end."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hil_helpers import (  # noqa: F401
    REPO, TS, Procs, auth_overlay, bus_overlay, hil_bus, offline, procs, scaled,
)

DURATION = 2.0


def _run_lockstep(procs: Procs, bus, tmp_path, case: int, duration: float, auth: bool = False):
    # a loaded machine may stall a process for longer than the default 0.5 s lock-step timeout;
    # this test is about the trajectory, not the timeout
    cfgs = [bus_overlay(tmp_path / "bus.yaml", lockstep_timeout=scaled(10.0), startup_timeout=scaled(60.0))]
    if auth:
        cfgs.append(auth_overlay(tmp_path / "auth.yaml")[0])
    emu = procs.start("emulator", bus, tmp_path / "emulator", "lockstep", case, configs=cfgs)
    emu.wait_event("state", new="operational", timeout=60)
    ctl = procs.start("controller", bus, tmp_path / "controller", "lockstep", case, configs=cfgs,
                      duration=duration)
    status = ctl.wait(timeout=120 + 20 * duration)
    assert status == 0, ctl.stderr()
    emu.signal(15)
    assert emu.wait(timeout=30) == 0, emu.stderr()
    return ctl, emu


@pytest.mark.parametrize("case,auth", [(1, False), (3, False), (1, True)])
def test_lockstep_two_processes_equal_offline_bit_for_bit(case, auth, procs, hil_bus, tmp_path):
    """With and without frame authentication (bus.auth_key_file)."""
    ctl, emu = _run_lockstep(procs, hil_bus, tmp_path, case, DURATION, auth)
    steps = int(round(DURATION / TS))
    tr = offline(case, DURATION)
    assert len(tr.data) == steps + 1

    cols, c = ctl.trace()
    ecols, e = emu.trace()
    cyc = c[:, cols.index("cycle")].astype(int)
    assert cyc.tolist() == list(range(steps + 1)), "every control cycle recorded once, in order"
    # the emulator answers SYNC(0) (possibly retried at start-up) and SYNC(1..steps) once each
    est = e[:, ecols.index("step")].astype(int)
    assert sorted(set(est.tolist())) == list(range(steps + 1))
    assert (np.diff(est) >= 0).all()

    u = c[:, [cols.index("u1"), cols.index("u2")]]
    Th = c[:, [cols.index("Theta_norm1"), cols.index("Theta_norm2")]]
    th = e[:, [ecols.index("theta1"), ecols.index("theta2")]]
    # exact equality: max |delta| = 0 (floats are recorded as their shortest round-trip repr)
    assert np.max(np.abs(u - tr.pair("u")[cyc])) == 0.0
    assert np.max(np.abs(Th - tr.pair("Theta_norm")[cyc])) == 0.0
    assert np.max(np.abs(th - tr.pair("theta")[est])) == 0.0
    assert np.array_equal(u, tr.pair("u")[cyc]) and np.array_equal(th, tr.pair("theta")[est])

    s = ctl.summary()
    assert s["cycles_recorded"] == steps + 1 == len(c)
    assert s["state"] == "stopped" and s["fault_reason"] is None
    es = emu.summary()
    assert es["latches"] == 0 and es["stop_signal"] == "SIGTERM"
    for d in (s, es):  # each cycle's time inside bus.send is measured, and is part of its compute
        t = d["timing"]
        assert 0.0 < t["compute_sending"]["median_us"] < t["compute"]["median_us"], t
        assert 0.0 < t["compute_own"]["median_us"] < t["compute"]["median_us"], t
    for d in (s, es):  # nothing rejected on a clean lock-step run
        counts = d["frames_received"]["counts"]
        assert counts["ERROR"] == counts["WRONG_SEQUENCE"] == counts["REPEATED"] == 0, counts
        assert (d["auth"] is not None) == auth and (not auth or d["auth"]["failures"] == 0), d["auth"]


def test_fjr_hil_end_to_end(tmp_path):
    cmd = [sys.executable, "-m", "fjr_rt.cli.hil", "--case", "1", "--duration", "1",
           "--out", str(tmp_path / "hil")]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=scaled(300))
    assert p.returncode == 0, p.stdout + p.stderr
    out = p.stdout
    for needle in ("max |E|", "controller", "emulator", "lock-step (no deadlines)", "compute", "round trip",
                   "frames sent", "bit for bit"):
        assert needle in out, out
    assert "lock-step vs fjr-sim over 1001 cycles" in out, out
    both = p.stdout + p.stderr  # each process's timing once (fjr-hil prints them; --quiet children)
    assert both.count("controller cycles") == 1 and both.count("emulator   cycles") == 1, both
    assert "state stopped" in out and "received nothing" not in out
    assert "authenticated (ephemeral key)" in out, out  # fjr-hil's default
    for role in ("controller", "emulator"):
        for f in ("frames.log", "trace.csv", "events.jsonl", "summary.json"):
            assert (tmp_path / "hil" / role / f).is_file()
