"""fjr-tune ends with its best gains on the bus: a lock-step HIL run equal to the offline run
bit for bit (robust cost, afc_ff), and the results do not depend on the number of workers."""

from __future__ import annotations

import json
import subprocess

from fjr_rt.config import CONFIG_DIR

TINY = ["--algo", "pso", "--trials", "1", "--particles", "3", "--iterations", "1", "--horizon", "0.5",
        "--seed", "5", "--quiet"]


def _tune(console_script, env, out, *extra):
    return subprocess.run([console_script("fjr-tune"), "--config", str(CONFIG_DIR / "tune_robust.yaml"),
                           *TINY, "--out", str(out), *extra], env=env, capture_output=True, text=True,
                          timeout=600)


def test_robust_tune_then_lockstep_bus_check_bit_for_bit(tmp_path, console_script, subprocess_env):
    p = _tune(console_script, subprocess_env, tmp_path / "a", "--workers", "2")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "cost robust (8 scenarios)" in p.stderr
    assert "bus check, lock-step HIL" in p.stdout and "bit for bit" in p.stdout, p.stdout
    assert (tmp_path / "a" / "hil-lockstep" / "controller" / "trace.csv").is_file()
    q = _tune(console_script, subprocess_env, tmp_path / "b", "--workers", "1", "--no-bus-check")
    assert q.returncode == 0, q.stderr
    assert "bus check" not in q.stdout
    a, b = (json.loads((tmp_path / d / "results.json").read_text())["trials"][0] for d in ("a", "b"))
    assert a["cost"] == b["cost"] == "robust"
    assert a["best_cf"] == b["best_cf"] and a["history_gains"] == b["history_gains"]
