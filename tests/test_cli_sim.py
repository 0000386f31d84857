"""fjr-sim as a user runs it (console script, subprocess): bad input stops with one line and
exit status 2; a case-1 run prints the summary and writes the trace, summary and figures."""
from __future__ import annotations

import json
import re
import subprocess

import numpy as np
import pytest

BAD = {
    "unknown_key": ("plant:\n  motor:\n    Rx: 1.0\n", "plant.motor.Rx", "unknown key"),
    "wrong_type": ("plant:\n  links:\n    m1: heavy\n", "plant.links.m1", "expected a number"),
    "nan": ("plant:\n  links:\n    m1: .nan\n", "plant.links.m1", "finite"),
    "inf": ("controller:\n  gains:\n    kp: .inf\n", "controller.gains.kp", "finite"),
    "duplicate": ("controller:\n  ts: 0.001\n  ts: 0.002\n", "controller.ts", "duplicate key"),
    "python_tag": ("controller: !!python/object/apply:os.system [echo pwned]\n", "controller",
                   "unsupported YAML tag"),
    "negative_mass": ("plant:\n  links:\n    m2: -8.0\n", "plant.links.m2", "must be in (0, 1e4]"),
    "negative_inductance": ("plant:\n  motor:\n    L: [0.001, -0.001]\n", "plant.motor.L",
                            "must be in (0, 10]"),
}


def _run(args, env, cwd, timeout=120):
    return subprocess.run(args, capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)


@pytest.mark.parametrize("name", list(BAD))
def test_bad_config_one_line_exit_2(name, tmp_path, console_script, subprocess_env):
    text, key_path, problem = BAD[name]
    cfg = tmp_path / f"{name}.yaml"
    cfg.write_text(text)
    out = tmp_path / "out"
    proc = _run([console_script("fjr-sim"), "--config", str(cfg), "--out", str(out), "--no-figures"],
                subprocess_env, tmp_path)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert key_path + ":" in lines[0] and problem in lines[0], lines[0]
    assert lines[0].startswith("fjr-sim: config error:")
    assert "pwned" not in proc.stdout
    assert not out.exists()  # nothing was run or written


CSV_COLUMNS = (
    ["t"] + [f"{stem}{j}" for stem in ("theta_d", "theta", "theta_m", "ia", "u", "E", "e", "Theta_norm")
             for j in (1, 2)]
)


@pytest.fixture(scope="module")
def case1_run(tmp_path_factory, console_script):
    import os

    out = tmp_path_factory.mktemp("case1")
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = _run([console_script("fjr-sim"), "--case", "1", "--out", str(out)], env, out, timeout=300)
    return proc, out


def test_case1_end_to_end(case1_run):
    proc, out = case1_run
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    text = proc.stdout
    for label in ("max |E|", "CF", "max |u|", "saturated", "chattering"):
        assert re.search(rf"^\s+{re.escape(label)}\s", text, re.M), (label, text)
    assert (out / "trace.csv").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert {"max_abs_error", "cost", "max_abs_voltage", "saturation_fraction", "chattering"} <= set(summary)
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 3, pngs
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_case1_trace_columns_and_cost(case1_run):
    proc, out = case1_run
    assert proc.returncode == 0, proc.stderr
    header = (out / "trace.csv").read_text().split("\n", 1)[0].split(",")
    for col in CSV_COLUMNS:
        assert col in header, col
    data = np.loadtxt(out / "trace.csv", delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(header)}
    t = col["t"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(20.0) and len(t) == 20001
    np.testing.assert_allclose(col["E1"], col["theta_d1"] - col["theta1"], atol=1e-8)
    # CF of docs/model.md §5 recomputed from the E columns (rectangle rule on t_0 .. t_{N-1})
    ts = t[1] - t[0]
    cf = ((col["E1"][:-1] ** 2 + col["E2"][:-1] ** 2).sum() * ts) / (t[-1] - t[0])
    printed = float(re.search(r"^\s+CF\s+([0-9.]+)", proc.stdout, re.M).group(1))
    assert cf == pytest.approx(printed, abs=1e-5)
    summary = json.loads((out / "summary.json").read_text())
    assert cf == pytest.approx(summary["cost"], rel=1e-7)
    # the trapezoid integral agrees to the sampling error as well
    assert np.trapezoid(col["E1"] ** 2 + col["E2"] ** 2, t) / 20.0 == pytest.approx(cf, rel=1e-3)
    max_e = re.search(r"max \|E\|\s+joint 1\s+([0-9.]+) rad\s+joint 2\s+([0-9.]+)", proc.stdout)
    assert float(max_e.group(1)) == pytest.approx(np.abs(col["E1"]).max(), abs=1e-4)
    assert float(max_e.group(2)) == pytest.approx(np.abs(col["E2"]).max(), abs=1e-4)
    assert np.abs(np.c_[col["u1"], col["u2"]]).max() <= 40.0
