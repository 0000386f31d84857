"""Nothing lost: run records are readable (python-can, cantools) and every cycle is accounted for.

Records after a SIGKILL are checked in test_hil_safety (kill tests, via
hil_helpers.check_record_after_kill) and here in lock-step."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fjr_rt.protocol import FB_DRIVE
from hil_helpers import REPO, bus_overlay, check_record_after_kill, decode, hil_bus, procs, scaled  # noqa: F401

DBC = REPO / "fjr_rt" / "data" / "fjr.dbc"


def _cantools_decode(path) -> str:
    with open(path) as f:
        p = subprocess.run([sys.executable, "-m", "cantools", "decode", str(DBC)], stdin=f,
                           capture_output=True, text=True, timeout=scaled(120))
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_realtime_clean_stop_every_cycle_accounted(procs, hil_bus, tmp_path):
    big = bus_overlay(tmp_path / "bus.yaml", watchdog_periods=1000, on_drive_fault="reenable",
                      startup_timeout=scaled(60.0))
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "realtime", 1, configs=[big])
    emu.wait_event("state", new="pre_operational", timeout=60)
    ctl = procs.start("controller", hil_bus, tmp_path / "controller", "realtime", 1, configs=[big],
                      duration=1.0)
    assert ctl.wait(120) == 0, ctl.stderr()
    emu.signal(signal.SIGTERM)
    assert emu.wait(30) == 0, emu.stderr()

    s = ctl.summary()
    cols, c = ctl.trace()
    cyc = c[:, cols.index("cycle")].astype(int)
    assert len(c) == s["cycles_recorded"] == s["timing"]["cycles"]
    assert (np.diff(cyc) >= 1).all() and cyc[0] == 0 and cyc[-1] <= s["steps"]
    # real time: every cycle recorded or counted as skipped (phase kept)
    assert s["cycles_recorded"] + s["timing"]["skipped_periods"] == s["steps"] + 1 == 1001
    assert int(np.sum(np.diff(cyc) - 1)) == s["timing"]["skipped_periods"] - (s["steps"] - cyc[-1])
    es = emu.summary()
    ecols, e = emu.trace()
    # one row per period, then the stop row: same step, 0 V, drive disabled (the state left)
    assert len(e) >= 2 and e[-1, ecols.index("step")] == e[-2, ecols.index("step")] == len(e) - 1
    last = e[-1]
    assert last[ecols.index("u1")] == last[ecols.index("u2")] == 0.0 and last[ecols.index("enabled")] == 0
    assert es["drive_at_stop"] == {"u": [0.0, 0.0], "enabled": False, "latched": es["latched"]}
    # each real-time cycle's row carries its timing, the same samples as the summary's; the
    # rows of caught-up periods and the stop row had no deadline of their own (NaN)
    comp, late = e[:, ecols.index("compute_us")], e[:, ecols.index("late_us")]
    assert np.isfinite(comp).sum() == np.isfinite(late).sum() == es["timing"]["cycles"] > 0
    assert np.isnan(comp[-1]) and (comp[np.isfinite(comp)] > 0).all()
    assert np.nanmax(comp) == pytest.approx(es["timing"]["compute"]["max_us"], rel=1e-9)
    assert np.nanmedian(comp) == pytest.approx(es["timing"]["compute"]["median_us"], rel=1e-9)
    for p, summ in ((ctl, s), (emu, es)):
        frames = p.frames()  # python-can CanutilsLogReader
        assert len(frames) == summ["frames_logged"] > 0
        text = (p.out / "frames.log").read_text()
        assert text.endswith("\n") and len(text.splitlines()) == len(frames)
        out = _cantools_decode(p.out / "frames.log")
        decoded = [ln for ln in out.splitlines() if ln.startswith("(") and "::" in ln]
        assert len(decoded) == len(frames), out[:2000]
        assert [e["event"] for e in p.events()][-1] == "stop"
    assert len(decode(emu.frames(), FB_DRIVE)) == es["frames_sent"][FB_DRIVE]


def test_lockstep_kill9_controller_record_up_to_last_flush(procs, hil_bus, tmp_path):
    cfg = bus_overlay(tmp_path / "bus.yaml", lockstep_timeout=scaled(10.0), startup_timeout=scaled(60.0))
    emu = procs.start("emulator", hil_bus, tmp_path / "emulator", "lockstep", 1, configs=[cfg])
    emu.wait_event("state", new="operational", timeout=60)
    ctl = procs.start("controller", hil_bus, tmp_path / "controller", "lockstep", 1, configs=[cfg])
    ctl.wait_event("state", new="operational", timeout=60)
    time.sleep(1.0)
    t_kill = ctl.signal(signal.SIGKILL)
    ctl.popen.wait()
    check_record_after_kill(ctl, t_kill)
    cols, c = ctl.trace()
    cyc = c[:, cols.index("cycle")].astype(int)
    assert cyc.tolist() == list(range(len(cyc))), "lock-step rows contiguous up to the last flush"
    out = _cantools_decode(ctl.out / "frames.log")
    assert "CMD(" in out and "FB_DRIVE(" in out
    time.sleep(0.3)
    t_kill = emu.signal(signal.SIGKILL)  # idle, waiting for SYNC: flushed all the same
    emu.popen.wait()
    ecols, e = emu.trace()
    assert e[-1, ecols.index("step")] >= cyc[-1]
    assert len(emu.frames()) > 0
