"""Hostile input, one table across all six CLIs (fjr-sim, fjr-tune, fjr-controller,
fjr-emulator, fjr-hil, fjr-compare): every row asserts the exit status, exactly one stderr
line naming the key or flag (and the limit), no traceback, and that no run directory was
left behind. Rows run in-process (fast); the rows whose point is process behaviour (YAML
bombs that used to hang, a console script's exit status) run as subprocesses with a hang
guard. Divergence, internal errors and SIGTERM follow the table."""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

BUS = ["--interface", "virtual", "--channel", "hostile-input"]
MODULES = {"fjr-sim": "fjr_rt.cli.sim", "fjr-tune": "fjr_rt.cli.tune",
           "fjr-controller": "fjr_rt.cli.controller", "fjr-emulator": "fjr_rt.cli.emulator",
           "fjr-hil": "fjr_rt.cli.hil", "fjr-compare": "fjr_rt.cli.compare"}
#: options every CLI needs to do the least work once its input is valid
QUICK = {"fjr-sim": ["--no-figures"], "fjr-tune": ["--quiet"], "fjr-controller": BUS,
         "fjr-emulator": BUS, "fjr-hil": [], "fjr-compare": ["--no-figures"]}


def _alias_bomb() -> str:
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 10):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


FILES = {  # name -> content (str or bytes)
    "ts_tiny": "controller: {ts: 1.0e-12}\n",
    "ts_huge": "controller: {ts: 1.0e9}\n",
    "duration_huge": "simulation: {duration: 1.0e12}\n",
    "substeps_huge": "simulation: {substeps: 1000000000000}\n",
    "budget": "controller: {ts: 1.0e-5}\nsimulation: {duration: 1.0e5}\n",
    "gains_huge": "controller:\n  gains: {kp: 1.0e308, kd: 1.0e308, ki: 1.0e308}\n",
    "gamma_inf": "controller: {gamma1: .inf}\n",
    "pulse_width": "plant:\n  voltage_pulse: {width: 2}\n",
    "scale_zero": "plant:\n  scale: {m1: 0}\n",
    "bus_step": "bus: {emulator_step: 1.0e-9}\n",
    "bus_prio": "bus: {rt_priority: 1000}\n",
    "bus_hb": "bus: {heartbeat_period: 0}\n",
    "tune_particles": "tuning:\n  pso: {particles: 100000}\n",
    "tune_horizon": "tuning: {horizon: .nan}\n",
    "tune_bound": "tuning:\n  bounds: {kp: [0, 1.0e300]}\n",
    "compare_spread": "compare:\n  montecarlo: {spread: 1.0}\n",
    "compare_draws": "compare:\n  montecarlo: {draws: 0}\n",
    "compare_weight": "compare:\n  weights: {w_u2: -1}\n",
    "binary": bytes(range(256)) * 4,
    "deep": "a: " + "[" * 5000 + "]" * 5000 + "\n",
    "deep_block": "".join(" " * i + f"k{i}:\n" for i in range(200)) + " " * 200 + "v: 1\n",
    "bomb": _alias_bomb(),
    "big": "# padding\n" + ("#" + "y" * 1023 + "\n") * 1100,  # 1.1 MiB
    "ts_small": "controller: {ts: 1.0e-5}\n",
}

# (id, cli, argv (with {file:NAME} / {tmp} placeholders), exit status, text the line must name)
TABLE = [
    # --out: an existing file, a path under a file, a pseudo file system, in every CLI
    *[(f"{c}-out-file", c, ["--out", "{tmp}/afile"], 2, "--out") for c in MODULES],
    *[(f"{c}-out-under-file", c, ["--out", "{tmp}/afile/run"], 2, "--out") for c in MODULES],
    *[(f"{c}-out-proc", c, ["--out", "/proc/fjr-x"], 2, "--out") for c in MODULES],
    # flags: non-finite, out of range, not a number
    ("sim-case", "fjr-sim", ["--case", "7"], 2, "--case"),
    ("controller-duration-inf", "fjr-controller", ["--duration", "inf"], 2, "--duration"),
    ("controller-duration-nan", "fjr-controller", ["--duration", "nan"], 2, "--duration"),
    ("controller-duration-1e300", "fjr-controller", ["--duration", "1e300"], 2, "--duration"),
    ("controller-duration-budget", "fjr-controller", ["--duration", "99999", "--config", "{file:ts_small}"],
     2, "--duration"),
    ("emulator-duration-negative", "fjr-emulator", ["--duration", "-1"], 2, "--duration"),
    ("emulator-cpu", "fjr-emulator", ["--cpu", "100000"], 2, "--cpu"),
    ("hil-duration-negative", "fjr-hil", ["--duration", "-1"], 2, "--duration"),
    ("hil-duration-nan", "fjr-hil", ["--duration", "nan"], 2, "--duration"),
    ("hil-cpus-missing", "fjr-hil", ["--cpus", "99999,0"], 2, "--cpus"),
    ("hil-cpus-one", "fjr-hil", ["--cpus", "0"], 2, "--cpus"),
    ("hil-cpus-text", "fjr-hil", ["--cpus", "a,b"], 2, "--cpus"),
    ("hil-duration-budget", "fjr-hil", ["--duration", "99999", "--config", "{file:ts_small}"], 2, "--duration"),
    ("tune-horizon-inf", "fjr-tune", ["--horizon", "inf"], 2, "--horizon"),
    ("tune-particles-0", "fjr-tune", ["--particles", "0"], 2, "--particles"),
    ("tune-trials-float", "fjr-tune", ["--trials", "1e9"], 2, "--trials"),
    ("tune-seed-negative", "fjr-tune", ["--seed", "-1"], 2, "--seed"),
    ("tune-ga-particles-1", "fjr-tune", ["--algo", "ga", "--particles", "1"], 2, "--particles"),
    ("compare-draws-0", "fjr-compare", ["--draws", "0"], 2, "--draws"),
    ("compare-duration-nan", "fjr-compare", ["--duration", "nan"], 2, "--duration"),
    ("compare-particles-huge", "fjr-compare", ["--particles", "1000000000"], 2, "--particles"),
    # settings out of range / non-finite / over the memory budget
    ("sim-ts-tiny", "fjr-sim", ["--config", "{file:ts_tiny}"], 2, "controller.ts"),
    ("sim-ts-huge", "fjr-sim", ["--config", "{file:ts_huge}"], 2, "controller.ts"),
    ("sim-duration-huge", "fjr-sim", ["--config", "{file:duration_huge}"], 2, "simulation.duration"),
    ("sim-substeps-huge", "fjr-sim", ["--config", "{file:substeps_huge}"], 2, "simulation.substeps"),
    ("sim-memory-budget", "fjr-sim", ["--config", "{file:budget}"], 2, "simulation.duration"),
    ("sim-gains-huge", "fjr-sim", ["--gains", "{file:gains_huge}"], 2, "controller.gains.kp"),
    ("sim-gamma-inf", "fjr-sim", ["--config", "{file:gamma_inf}"], 2, "controller.gamma1"),
    ("sim-pulse-width", "fjr-sim", ["--config", "{file:pulse_width}"], 2, "plant.voltage_pulse.width"),
    ("sim-scale-zero", "fjr-sim", ["--config", "{file:scale_zero}"], 2, "plant.scale.m1"),
    ("emulator-substeps-huge", "fjr-emulator", ["--config", "{file:substeps_huge}"], 2, "simulation.substeps"),
    ("emulator-ts-huge", "fjr-emulator", ["--mode", "realtime", "--config", "{file:ts_huge}"], 2,
     "controller.ts"),
    ("emulator-step", "fjr-emulator", ["--config", "{file:bus_step}"], 2, "bus.emulator_step"),
    ("controller-rt-priority", "fjr-controller", ["--config", "{file:bus_prio}"], 2, "bus.rt_priority"),
    ("hil-heartbeat", "fjr-hil", ["--config", "{file:bus_hb}"], 2, "bus.heartbeat_period"),
    ("hil-duration-config", "fjr-hil", ["--config", "{file:duration_huge}"], 2, "simulation.duration"),
    ("tune-particles-config", "fjr-tune", ["--config", "{file:tune_particles}"], 2, "tuning.pso.particles"),
    ("tune-horizon-config", "fjr-tune", ["--config", "{file:tune_horizon}"], 2, "tuning.horizon"),
    ("tune-bound-config", "fjr-tune", ["--config", "{file:tune_bound}"], 2, "tuning.bounds.kp"),
    ("compare-spread", "fjr-compare", ["--config", "{file:compare_spread}"], 2, "compare.montecarlo.spread"),
    ("compare-draws", "fjr-compare", ["--config", "{file:compare_draws}"], 2, "compare.montecarlo.draws"),
    ("compare-weight", "fjr-compare", ["--config", "{file:compare_weight}"], 2, "compare.weights.w_u2"),
    # files that are not configuration files
    ("sim-binary-gains", "fjr-sim", ["--gains", "{file:binary}"], 2, "not UTF-8"),
    ("controller-binary-gains", "fjr-controller", ["--gains", "{file:binary}"], 2, "not UTF-8"),
    ("compare-binary", "fjr-compare", ["--config", "{file:binary}"], 2, "not UTF-8"),
    ("sim-deep-block", "fjr-sim", ["--config", "{file:deep_block}"], 2, "nested deeper"),
    ("sim-missing", "fjr-sim", ["--config", "{tmp}/missing.yaml"], 2, "cannot read"),
    ("tune-directory", "fjr-tune", ["--config", "{tmp}"], 2, "cannot read"),
    # a bus that cannot be opened: one line with what to do instead
    ("controller-no-socketcan", "fjr-controller", ["-i", "socketcan", "-c", "fjrnone0"], 2,
     "-i udp_multicast -c"),
    ("controller-bitrate", "fjr-controller", ["-b", "0"], 2, "--bitrate"),
    ("emulator-port", "fjr-emulator", ["-i", "udp_multicast", "-c", "239.255.0.1", "--bus-kwargs",
                                       "port=70000"], 2, "--bus-kwargs port"),
    ("emulator-no-socketcan", "fjr-emulator", ["-i", "socketcan", "-c", "fjrnone0"], 2, "fjr-hil"),
]

# rows that used to hang or flood stderr, run as real processes under a hang guard
PROCESS_TABLE = [
    ("sim-alias-bomb", "fjr-sim", ["--config", "{file:bomb}"], 2, "alias"),
    ("emulator-alias-bomb", "fjr-emulator", ["--config", "{file:bomb}"], 2, "alias"),
    ("tune-deep-flow", "fjr-tune", ["--config", "{file:deep}"], 2, "nested deeper"),
    ("hil-big-file", "fjr-hil", ["--config", "{file:big}"], 2, "MiB limit"),
    ("hil-binary", "fjr-hil", ["--gains", "{file:binary}"], 2, "not UTF-8"),
    ("controller-duration-inf-process", "fjr-controller", ["--duration", "inf"], 2, "--duration"),
]


@pytest.fixture()
def workdir(tmp_path):
    for name, content in FILES.items():
        path = tmp_path / f"{name}.yaml"
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    (tmp_path / "afile").write_text("not a directory\n")
    return tmp_path


def _argv(argv: list[str], tmp: Path) -> list[str]:
    out = []
    for a in argv:
        if a.startswith("{file:"):
            a = str(tmp / f"{a[6:-1]}.yaml")
        out.append(a.replace("{tmp}", str(tmp)))
    return out


def _snapshot(tmp: Path) -> set[str]:
    return {str(p.relative_to(tmp)) for p in tmp.rglob("*")}


def _check(status: int, stderr: str, expect_status: int, names: str, before: set[str], tmp: Path,
           row_id: str) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert status == expect_status, (row_id, status, stderr[-2000:])
    assert len(lines) == 1, (row_id, lines[:5])
    assert "Traceback" not in stderr, row_id
    assert names in lines[0], (row_id, lines[0])
    assert _snapshot(tmp) == before, (row_id, "left files behind", _snapshot(tmp) - before)


def _default_out(cli: str, argv: list[str], tmp: Path) -> list[str]:
    return argv if "--out" in argv else [*argv, "--out", str(tmp / "run")]


def _main(cli: str):
    import importlib

    return importlib.import_module(MODULES[cli]).main


def test_the_table_has_at_least_40_rows_and_covers_every_cli():
    rows = TABLE + PROCESS_TABLE
    assert len(rows) >= 40
    assert {r[1] for r in rows} == set(MODULES)
    assert len({r[0] for r in rows}) == len(rows)


@pytest.mark.parametrize("row_id, cli, argv, status, names", TABLE, ids=[r[0] for r in TABLE])
def test_hostile_input_in_process(row_id, cli, argv, status, names, workdir, capsys, monkeypatch):
    monkeypatch.chdir(workdir)  # a CLI's default output directory lands in tmp, never in the repo
    args = _default_out(cli, [*QUICK[cli], *_argv(argv, workdir)], workdir)
    before = _snapshot(workdir)
    try:
        got = _main(cli)(args)
    except SystemExit as exc:  # argparse usage errors
        got = exc.code
    _check(got, capsys.readouterr().err, status, names, before, workdir, row_id)


@pytest.mark.parametrize("row_id, cli, argv, status, names", PROCESS_TABLE, ids=[r[0] for r in PROCESS_TABLE])
def test_hostile_input_as_a_process(row_id, cli, argv, status, names, workdir, console_script,
                                    subprocess_env):
    args = _default_out(cli, [*QUICK[cli], *_argv(argv, workdir)], workdir)
    before = _snapshot(workdir)
    # the hang guard is far above the expected fraction of a second: these inputs used to
    # run until killed (alias bomb) or for minutes (a deep file's RecursionError, a big file)
    p = subprocess.run([console_script(cli), *args], capture_output=True, text=True, timeout=60,
                       env=subprocess_env, cwd=workdir)
    _check(p.returncode, p.stderr, status, names, before, workdir, row_id)


# ---- beyond the table -------------------------------------------------------------------------
def test_yaml_limits_are_refused_before_the_document_is_built(tmp_path):
    """The loader itself: bomb, depth, size and encoding, each one ConfigError line."""
    from fjr_rt.config import MAX_YAML_BYTES, ConfigError, read_yaml

    cases = {"bomb": (_alias_bomb(), "alias"), "deep": ("a: " + "[" * 100 + "]" * 100, "nested deeper"),
             "big": ("#" * (MAX_YAML_BYTES + 1), "MiB limit"), "binary": (b"\xff\xfe\x00a: 1", "not UTF-8")}
    for name, (content, words) in cases.items():
        path = tmp_path / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        with pytest.raises(ConfigError) as info:
            read_yaml(path)
        assert words in str(info.value) and "\n" not in str(info.value), name
    ok = tmp_path / "ok.yaml"  # shared anchors within the limit still load
    ok.write_text("a: &x [1, 2]\nb: *x\n")
    assert read_yaml(ok) == {"a": [1, 2], "b": [1, 2]}


def test_tune_pso_alone_ignores_the_ga_settings(tmp_path, capsys):
    """--particles 2 leaves tuning.ga.elite (2) >= population: only a GA run is refused."""
    from fjr_rt.cli.tune import main

    status = main(["--algo", "pso", "--particles", "2", "--iterations", "1", "--trials", "1",
                   "--horizon", "0.01", "--quiet", "--out", str(tmp_path / "pso")])
    assert status == 0, capsys.readouterr().err
    assert (tmp_path / "pso" / "results.json").exists()
    capsys.readouterr()
    status = main(["--algo", "ga", "--particles", "2", "--iterations", "1", "--trials", "1",
                   "--horizon", "0.01", "--quiet", "--out", str(tmp_path / "ga")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "tuning.ga.elite" in err[0]
    assert not (tmp_path / "ga").exists()


def test_non_finite_controller_output_is_divergence():
    """Gains beyond float range (bypassing the config ranges) make the controller state NaN
    from step 2: the kernel reports divergence with the penalty cost, not 20 s of 0 V."""
    import numpy as np

    from fjr_rt.config import Config
    from fjr_rt.controller import C_KD, C_KI, C_KP
    from fjr_rt.sim import DIVERGED_COST, N_TRACE, closed_loop_kernel, kernel_args

    args = list(kernel_args(Config()))
    cp = args[2].copy()
    cp[C_KP] = cp[C_KD] = cp[C_KI] = 1e308
    args[2] = cp
    steps = args[4]
    trace = np.full((steps + 1, N_TRACE), np.nan)
    cost, done, diverged = closed_loop_kernel(*args, trace)
    assert diverged and cost == DIVERGED_COST and done < 10


def test_sim_cli_exits_non_zero_on_divergence(tmp_path, capsys, monkeypatch):
    from fjr_rt import sim
    from fjr_rt.cli.sim import EXIT_DIVERGED, main

    real = sim.pack_controller

    def huge(cfg):
        cp = real(cfg)
        from fjr_rt.controller import C_KP

        cp[C_KP] = 1e308
        return cp

    monkeypatch.setattr(sim, "pack_controller", huge)
    out = tmp_path / "run"
    status = main(["--no-figures", "--out", str(out)])
    cap = capsys.readouterr()
    assert status == EXIT_DIVERGED
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] is True and summary["cost"] == sim.DIVERGED_COST
    assert "diverged" in cap.err and len(cap.err.strip().splitlines()) == 1


def test_internal_error_is_one_line_with_the_traceback_in_the_run_directory(tmp_path, capsys,
                                                                             monkeypatch):
    from fjr_rt import sim
    from fjr_rt.cli.sim import main

    def broken(cfg):
        raise ZeroDivisionError("simulated bug")

    monkeypatch.setattr(sim, "simulate", broken)
    out = tmp_path / "run"
    status = main(["--no-figures", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1 and len(err) == 1
    assert "internal error" in err[0] and "ZeroDivisionError" in err[0]
    tb = out / "traceback.txt"
    assert str(tb) in err[0] and "Traceback" in tb.read_text() and "simulated bug" in tb.read_text()


def test_startup_timeout_says_why_on_the_console(tmp_path, capsys):
    """A controller alone: FAULT startup_timeout, with the reason and a hint on stderr (not
    only in events.jsonl); the summary's state is fault, exit 3."""
    from fjr_rt.cli.controller import main

    cfg = tmp_path / "short.yaml"
    cfg.write_text("bus: {startup_timeout: 0.2}\n")
    status = main([*BUS, "--config", str(cfg), "--out", str(tmp_path / "ctl")])
    err = capsys.readouterr().err
    assert status == 3
    line = [ln for ln in err.splitlines() if "FAULT" in ln]
    assert len(line) == 1 and "startup_timeout (no emulator heartbeat within bus.startup_timeout" in line[0]
    assert "same bus" in line[0]
    assert "received nothing" in err  # not an empty 'received ' counter list


def test_pump_never_waits_longer_than_poll_max():
    """A stop request is seen within POLL_MAX whatever the control period: every receive in
    pump() waits at most POLL_MAX, and pump() returns at once when a stop was requested."""
    from fjr_rt.runtime.node import POLL_MAX, BusNode

    class Bus:
        def __init__(self):
            self.timeouts = []

        def recv(self, timeout=None):
            self.timeouts.append(timeout)
            if len(self.timeouts) == 3:
                node.stop_requested = "SIGTERM"
            return None

    node = BusNode.__new__(BusNode)
    node.bus = Bus()
    node.stop_requested = None
    node.rx_empty = True
    node._drop_own = False
    t0 = time.monotonic()
    node.pump(t0 + 1000.0)  # a period of 1000 s
    assert node.bus.timeouts and max(node.bus.timeouts) <= POLL_MAX
    assert len(node.bus.timeouts) == 3


@pytest.mark.parametrize("role", ["emulator", "controller"])
def test_sigterm_stops_a_realtime_process_with_a_long_period(role, tmp_path, console_script,
                                                             subprocess_env):
    """controller.ts = 1 s (the largest allowed) in real-time mode: SIGTERM still stops the
    process promptly and cleanly (exit 0 or FAULT 3, summary written). The time is printed,
    not asserted (a loaded host delays it); the pump test above is the bound."""
    cfg = tmp_path / "slow.yaml"
    cfg.write_text("controller: {ts: 1.0}\nbus: {startup_timeout: 3600}\n")
    out = tmp_path / role
    port = 20000 + os.getpid() % 20000
    bus = ["-i", "udp_multicast", "-c", f"239.255.{os.getpid() % 250 + 1}.9", "--bus-kwargs", f"port={port}"]
    p = subprocess.Popen([console_script(f"fjr-{role}"), *bus, "--mode", "realtime", "--no-rt",
                          "--config", str(cfg), "--out", str(out)],
                         stderr=subprocess.PIPE, text=True, env=subprocess_env)
    deadline = time.monotonic() + 120
    while not (out / "events.jsonl").exists() or "start" not in (out / "events.jsonl").read_text():
        assert p.poll() is None and time.monotonic() < deadline, p.stderr.read() if p.poll() is not None else ""
        time.sleep(0.05)
    time.sleep(0.3)
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    status = p.wait(timeout=30)
    took = time.monotonic() - t0
    print(f"fjr-{role} real-time, Ts = 1 s: exit {status} {took * 1e3:.0f} ms after SIGTERM "
          f"(load average {os.getloadavg()[0]:.1f})")
    assert status in (0, 3), p.stderr.read()
    assert (out / "summary.json").exists()


def test_sigterm_stops_fjr_tune_during_an_evaluation(tmp_path, console_script, subprocess_env):
    """A signal is handled between bytecodes, i.e. after the evaluation batch in progress: the
    watcher thread ends the process promptly instead, with every finished trial kept in
    results.json (valid JSON) and one line saying so. Time printed, not asserted."""
    import json

    out = tmp_path / "tune"
    p = subprocess.Popen([console_script("fjr-tune"), "--algo", "pso", "--trials", "50", "--iterations", "5",
                          "--horizon", "20", "--quiet", "--out", str(out)],
                         stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=subprocess_env)
    started = p.stderr.readline()
    assert started.startswith("fjr-tune: PSO x 50 trials"), started
    time.sleep(8.0)  # kernels compiled or loaded, a trial under way
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    status = p.wait(timeout=120)
    took = time.monotonic() - t0
    rest = [ln for ln in p.stderr.read().splitlines() if ln.strip()]
    print(f"fjr-tune: exit {status} {took * 1e3:.0f} ms after SIGTERM (load average {os.getloadavg()[0]:.1f}): {rest}")
    assert status == 130 and len(rest) == 1, rest
    assert "SIGTERM during an evaluation: stopped" in rest[0] or "interrupted" in rest[0], rest
    if (out / "results.json").exists():
        json.loads((out / "results.json").read_text())
