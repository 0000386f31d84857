"""The cheap reliability cases as tests: real fjr-controller / fjr-emulator processes on a private
udp_multicast group and port per test, faults seeded (fjr_rt.faults). No assertion on timing:
under load a real-time run may fail safe, and the tests accept that, but never a silent resume.
The full table with figures: ``python -m fjr_rt.reliability`` (docs/reliability.md)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from fjr_rt.hil import compare_with_offline, read_trace, run_hil
from fjr_rt.pair import private_bus
from fjr_rt.runtime.recorder import read_events


def overlay(path: Path, **bus) -> list[str]:
    path.write_text("bus:\n" + "".join(f"  {k}: {v}\n" for k, v in bus.items()))
    return ["--config", str(path)]


def events(d: Path) -> list[dict]:
    return read_events(d / "events.jsonl")


@pytest.fixture(scope="module")
def offline_case1():
    from fjr_rt.config import load_config
    from fjr_rt.sim import simulate

    return simulate(load_config(case=1))


def test_duplicates_never_applied_lockstep(tmp_path, offline_case1):
    """5 % duplicated frames both ways: every duplicate is REPEATED and the lock-step trajectory
    stays bit-for-bit the offline one (a duplicate SYNC or CMD applied would change it)."""
    res = run_hil(1, "lockstep", tmp_path / "run", 0.3, bus=private_bus(), quiet=True,
                  controller_args=["--fault", "dup=0.05,seed=4"])
    assert res.ok, (res.controller_status, res.emulator_status)
    f = res.controller["faults"]
    assert f["tx"]["duplicated"] > 0 and f["rx"]["duplicated"] > 0
    assert res.emulator["frames_received"]["counts"]["REPEATED"] == f["tx"]["duplicated"]
    # a duplicate made while the start-up backlog was being discarded is never classified
    backlog = sum(e.get("frames", 0) for e in events(res.out / "controller") if e["event"] == "rx_backlog_discarded")
    rep = res.controller["frames_received"]["counts"]["REPEATED"]
    assert f["rx"]["duplicated"] - backlog <= rep <= f["rx"]["duplicated"], (rep, f["rx"], backlog)
    classified = sum(res.controller["frames_received"]["counts"].values())
    assert classified == f["rx"]["frames"] + f["rx"]["duplicated"] - backlog  # every other frame counted
    n, dth, du, dTh = compare_with_offline(res.out, offline_case1)
    assert n >= 300 and dth == du == dTh == 0.0


def test_corrupted_frames_all_rejected_and_counted_lockstep(tmp_path, offline_case1):
    """One 2-bit-corrupted copy per frame mixed into both directions: the CRC-8 (0x1D, Hamming
    distance 3 at this length) rejects every one, each counted as ERROR crc; trajectory unchanged."""
    res = run_hil(1, "lockstep", tmp_path / "run", 0.3, bus=private_bus(), quiet=True,
                  controller_args=["--fault", "extra=1,bits=2,seed=9"])
    assert res.ok, (res.controller_status, res.emulator_status)
    f = res.controller["faults"]
    for d, side, name in (("tx", res.emulator, "emulator"), ("rx", res.controller, "controller")):
        rx = side["frames_received"]
        c = rx["counts"]
        # frames queued before a node ran are logged and discarded unclassified (node.discard_backlog)
        backlog = sum(e.get("frames", 0) for e in events(res.out / name) if e["event"] == "rx_backlog_discarded")
        assert f[d]["extra_corrupted"] == f[d]["frames"] > 0
        # every rejection is the CRC's: a corrupted session frame whose bits happen to give a
        # valid unbound CRC (about 1 in 256) is told apart as foreign_session
        errs = rx["errors"]
        assert c["ERROR"] == errs.get("crc", 0) + errs.get("foreign_session", 0), errs
        assert errs.get("foreign_session", 0) <= max(5, errs.get("crc", 0) // 50), errs
        assert c["REPEATED"] == c["WRONG_SEQUENCE"] == c["OK_SOME_LOST"] == 0
        # all that reached the receiver was classified; at most the last pulled frame is unread
        assert 2 * f[d]["frames"] - 1 <= c["OK"] + c["ERROR"] + backlog <= 2 * f[d]["frames"]
        assert abs(c["OK"] - c["ERROR"]) <= backlog + 1
    n, dth, du, dTh = compare_with_offline(res.out, offline_case1)
    assert n >= 300 and dth == du == dTh == 0.0


def test_loss_5pct_realtime_completes_or_fails_safe(tmp_path):
    """5 % loss both ways, real time, 50-period watchdogs: the run completes, or (load, bursts)
    fails safe: FAULT with a watchdog reason, zero volts at the drive; the log is complete."""
    out = tmp_path / "run"
    cfg = overlay(tmp_path / "bus.yaml", watchdog_periods=50)
    res = run_hil(1, "realtime", out, 1.5, bus=private_bus(), quiet=True, extra_args=cfg,
                  controller_args=["--fault", "drop=0.05,seed=2"])
    ctl = res.controller
    assert res.controller_status in (0, 3) and res.emulator_status == 0
    assert ctl["state"] in ("stopped", "fault")
    if ctl["state"] == "fault":
        assert ctl["fault_reason"] in ("feedback_timeout", "invalid_data")
    f = ctl["faults"]
    assert f["tx"]["dropped"] + f["rx"]["dropped"] > 0
    cols, data = read_trace(out / "controller" / "trace.csv")
    assert len(data) == ctl["cycles_recorded"]  # every control cycle run is in the trace
    ecols, e = read_trace(out / "emulator" / "trace.csv")
    assert e[-1, ecols.index("u1")] == 0.0 and e[-1, ecols.index("u2")] == 0.0  # safe at the end


def test_silence_latches_then_recovers_only_by_explicit_reenable(tmp_path):
    """200 ms of silence at the controller: the emulator (10-period watchdog) latches 0 V; enabled
    commands after the silence do not release it; the controller's reenable policy sends a
    disabled command, then enabled ones, and only then the drive runs again."""
    out = tmp_path / "run"
    ctl_cfg = overlay(tmp_path / "ctl.yaml", watchdog_periods=1000, on_drive_fault="reenable")
    emu_cfg = overlay(tmp_path / "emu.yaml", watchdog_periods=10)
    res = run_hil(1, "realtime", out, 3.0, bus=private_bus(), quiet=True,
                  controller_args=[*ctl_cfg, "--fault", "silence=1.2:0.2"], emulator_args=emu_cfg)
    assert res.controller_status == 0, res.controller.get("fault_reason")
    sil = res.controller["faults"]["silence"]
    start, end = sil["start_wall"], sil["end_wall"]
    assert res.controller["faults"]["tx"]["silenced"] > 0 and res.controller["faults"]["rx"]["silenced"] > 0
    ev = events(out / "emulator")
    latch = [e for e in ev if e["event"] == "drive_latched" and start <= e["t"] <= end + 0.05]
    assert latch, "the emulator did not latch during the silence"
    assert latch[0]["reason"] == "command_timeout"
    reen = [e for e in ev if e["event"] == "drive_reenabled" and e["t"] > latch[0]["t"]]
    assert reen, "no explicit re-enable after the silence"
    # while latched: 0 V applied, although enabled commands were arriving after the silence
    cols, e = read_trace(out / "emulator" / "trace.csv")
    w = e[:, cols.index("wall")]
    held = (w > latch[0]["t"] + 0.003) & (w < reen[0]["t"] - 0.003)
    assert np.all(e[held, cols.index("u1")] == 0) and np.all(e[held, cols.index("u2")] == 0)
    assert np.all(e[held, cols.index("latched")] == 1)
    # the re-enable followed a disabled command (the controller's explicit re-enable sequence)
    import can

    from fjr_rt.protocol import CMD, Protocol
    from fjr_rt.protocol.e2e import session_crc_seed

    proto = Protocol()
    codec = proto.codecs[CMD]
    nc, ne = (int(n, 16) for n in res.emulator["session"])  # CMD is protected for the session
    fid, dec = codec.frame_id, codec.with_seed(session_crc_seed(codec.data_id, nc, ne))[1]
    i_en = proto.signal_names(CMD).index("enable1")
    with can.LogReader(str(out / "emulator" / "frames.log")) as r:
        cmds = [(m.timestamp, dec(bytes(m.data))) for m in r if m.arbitration_id == fid]
    between = [v[2][i_en] for t, v in cmds if latch[0]["t"] < t <= reen[0]["t"] and v[0] == 0]
    assert 0 in between, "re-enabled without a disabled command first"
    assert any(ev_["event"] == "drive_fault" for ev_ in events(out / "controller"))


# -- unprivileged --------------------------------------------------------------------------
def _as_nobody() -> tuple[list[str], dict, str] | str:
    """(command prefix, env, interpreter) to run as nobody, or the reason why not."""
    if os.geteuid() != 0:
        return [], dict(os.environ), sys.executable  # already unprivileged
    tool = shutil.which("setpriv")
    if tool:
        prefix = [tool, "--reuid=nobody", "--regid=nogroup", "--clear-groups"]
    elif shutil.which("runuser"):
        prefix = [shutil.which("runuser"), "-u", "nobody", "--"]
    else:
        return "neither setpriv nor runuser is installed"
    env = dict(os.environ)
    for python in (sys.executable, f"/usr/bin/python{sys.version_info.major}.{sys.version_info.minor}"):
        # probed from a shell running as nobody: the HIL launcher execs the interpreter again as
        # nobody, and that exec can fail where setpriv's own exec of it succeeds
        probe = subprocess.run([*prefix, "/bin/sh", "-c", f"exec '{python}' -c 'import sys; print(sys.version_info[:2])'"],
                               capture_output=True, text=True, env=env, timeout=60)
        if probe.returncode == 0 and probe.stdout.strip() == str(tuple(sys.version_info[:2])):
            if python != sys.executable:  # the venv's interpreter is unreachable (e.g. under /root)
                import site

                env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parent.parent),
                                                     *site.getsitepackages()])
            return prefix, env, python
    return (f"no Python {sys.version_info.major}.{sys.version_info.minor} that user nobody can run "
            f"({sys.executable} is not reachable for nobody)")


def _seed_numba_cache(cache: Path) -> None:
    """Copy this process's numba cache where nobody can write (else nobody compiles it all anew)."""
    from plant_emulator import numba_cache

    versioned = numba_cache.cache_dir()  # <root>/<source digest> layout
    if os.path.isdir(versioned):
        shutil.copytree(versioned, cache / os.path.basename(versioned), dirs_exist_ok=True)


def test_lockstep_pair_runs_unprivileged(tmp_path_factory):
    how = _as_nobody()
    if isinstance(how, str):
        print(f"\n!!! SKIPPING the unprivileged HIL test: {how} !!!", file=sys.stderr)
        pytest.skip(f"LOUD: cannot run the HIL pair unprivileged: {how}")
    prefix, env, python = how
    base = Path("/tmp") / f"fjr-nobody-{uuid.uuid4().hex[:8]}"
    base.mkdir(mode=0o777)
    os.chmod(base, 0o1777)
    try:
        cache = base / "numba"
        _seed_numba_cache(cache)
        subprocess.run(["chmod", "-R", "a+rwX", str(cache)], check=True)
        env.update(NUMBA_CACHE_DIR=str(cache), HOME=str(base))
        b = private_bus()
        code = (f"import json, sys; sys.executable = {python!r}; from fjr_rt.hil import run_hil; "
                "from fjr_rt.pair import PairBus; "
                f"r = run_hil(1, 'lockstep', {str(base / 'run')!r}, 0.2, "
                f"bus=PairBus({b.interface!r}, {b.channel!r}, {b.port!r}), quiet=True, timeout=600); "
                "print(json.dumps([r.controller_status, r.emulator_status, r.controller.get('state'), "
                "r.controller.get('cycles_recorded')]))")
        p = subprocess.run([*prefix, python, "-c", code], capture_output=True, text=True, env=env,
                           timeout=900, cwd=str(base))
        assert p.returncode == 0, p.stderr[-2000:]
        c_status, e_status, state, cycles = json.loads(p.stdout.strip().splitlines()[-1])
        assert (c_status, e_status, state) == (0, 0, "stopped") and cycles == 201
        owner = os.stat(base / "run" / "controller" / "trace.csv").st_uid
        if os.geteuid() == 0:
            import pwd

            assert owner == pwd.getpwnam("nobody").pw_uid  # the processes really ran as nobody
    finally:
        shutil.rmtree(base, ignore_errors=True)
