"""Malformed-config matrix: every bad file is one line on stderr naming the key, exit status 2,
for fjr-sim, fjr-controller and fjr-emulator (in-process; one real subprocess per CLI)."""
from __future__ import annotations

import subprocess
import sys

import pytest

MATRIX = [
    ("unknown-key", "controller: {gainz: 1}\n", "controller.gainz"),
    ("wrong-type", "controller: {ts: fast}\n", "controller.ts"),
    ("nan", "controller: {ts: .nan}\n", "controller.ts"),
    ("inf", "plant: {u_max: .inf}\n", "plant.u_max"),
    ("duplicate-key", "controller:\n  ts: 0.001\n  ts: 0.002\n", "controller.ts"),
    ("yaml-tag", "controller:\n  ts: !!python/object/apply:os.system [\"true\"]\n", "controller.ts"),
    ("yaml-tag-object", "plant: !!python/object:collections.OrderedDict {}\n", "plant"),
    ("negative-physical", "plant:\n  motor: {R: [1.26, -1.26]}\n", "plant.motor.R"),
    ("negative-link", "plant:\n  links: {m1: -10}\n", "plant.links.m1"),
    ("bus-wrong-type", "bus: {watchdog_periods: two}\n", "bus.watchdog_periods"),
    ("bus-unknown-key", "bus: {watchdog: 3}\n", "bus.watchdog"),
    ("bus-out-of-range", "bus: {watchdog_periods: 0}\n", "bus.watchdog_periods"),
]

BUS = ["--interface", "virtual", "--channel", "config-matrix"]


def _main(cli: str):
    if cli == "fjr-sim":
        from fjr_rt.cli.sim import main
        return main, ["--no-figures"]
    if cli == "fjr-controller":
        from fjr_rt.cli.controller import main
        return main, BUS
    from fjr_rt.cli.emulator import main
    return main, BUS


@pytest.mark.parametrize("cli", ["fjr-sim", "fjr-controller", "fjr-emulator"])
@pytest.mark.parametrize("label, text, key", MATRIX, ids=[m[0] for m in MATRIX])
def test_bad_config_one_line_naming_key_exit_2(cli, label, text, key, tmp_path, capsys):
    path = tmp_path / f"{label}.yaml"
    path.write_text(text)
    main, extra = _main(cli)
    status = main([*extra, "--config", str(path), "--out", str(tmp_path / "out")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert status == 2
    assert len(err) == 1, err
    assert f"{key}:" in err[0] or f"{key} " in err[0], err[0]
    assert "Traceback" not in err[0]


@pytest.mark.parametrize("module, extra", [
    ("fjr_rt.cli.sim", ["--no-figures"]),
    ("fjr_rt.cli.controller", BUS),
    ("fjr_rt.cli.emulator", BUS),
])
def test_exit_status_2_as_a_process(module, extra, tmp_path, subprocess_env):
    path = tmp_path / "bad.yaml"
    path.write_text("controller:\n  ts: 0.001\n  ts: 0.002\n")
    p = subprocess.run([sys.executable, "-m", module, *extra, "--config", str(path), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=300, env=subprocess_env)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and "controller.ts" in lines[0], lines


def test_bad_fault_spec_is_a_config_error(tmp_path, capsys):
    from fjr_rt.cli.controller import main

    status = main([*BUS, "--fault", "drop=0.1,frobnicate=2", "--out", str(tmp_path / "o")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert status == 2 and len(err) == 1 and "frobnicate" in err[0]
