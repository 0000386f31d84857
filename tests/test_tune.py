"""fjr-tune: the tuning study end to end (CLI), determinism, resume, Ctrl-C, strict config.

The runs are tiny (5 particles x 4 iterations, 1 s horizon) so the file stays well
under a minute; the real study is documented in docs/tuning.md.
"""
from __future__ import annotations

import dataclasses
import io
import json
import math
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from fjr_rt.config import ConfigError, load_config, read_yaml

TINY = ["--particles", "5", "--iterations", "4", "--horizon", "1", "--seed", "7"]
VOLATILE = ("wall_time_s", "evals_per_s", "workers", "side_by_side")


def _run(console_script, env, *args, timeout=120, check=True):
    # the final HIL bus check has its own test (tests/test_tune_bus.py)
    proc = subprocess.run([console_script("fjr-tune"), *args, "--no-bus-check"], env=env, capture_output=True,
                          text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"fjr-tune {' '.join(args)} -> {proc.returncode}\n{proc.stderr}")
    return proc


def _trials(out: Path) -> dict:
    doc = json.loads((out / "results.json").read_text())
    return {(t["algo"], t["trial"]): {k: v for k, v in t.items() if k not in VOLATILE}
            for t in doc["trials"]}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, console_script):
    """A finished tiny study: both algorithms, 2 trials each, 2 workers."""
    import os

    env = dict(os.environ, MPLBACKEND="Agg")
    out = tmp_path_factory.mktemp("tune") / "run"
    proc = _run(console_script, env, "--algo", "both", "--trials", "2", "--workers", "2",
                "--out", str(out), *TINY)
    return out, proc


# ---- end to end ------------------------------------------------------------------------
def test_cli_writes_consistent_outputs(tiny_run):
    out, proc = tiny_run
    for name in ("results.json", "table2.md", "fig7_convergence.png", "fig8_gains.png",
                 "best_gains.yaml", "best_gains_pso.yaml", "best_gains_ga.yaml"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "fig7_convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads((out / "results.json").read_text())
    assert doc["horizon_s"] == 1.0
    trials = doc["trials"]
    assert sorted((t["algo"], t["trial"]) for t in trials) == [
        ("ga", 0), ("ga", 1), ("pso", 0), ("pso", 1)]
    for t in trials:
        assert t["nfev"] == 5 * (4 + 1) and t["nit"] == 4
        h = np.array(t["history_cf"])
        assert h.shape == (5,) and np.all(np.diff(h) <= 0) and h[-1] == t["best_cf"]
        assert t["history_gains"][-1] == [t["best_gains"][k] for k in ("kp", "kd", "ki")]
        g = np.array(t["history_gains"])
        assert np.all(g >= 0) and np.all(g <= [600, 600, 20])
        assert 0 < t["best_cf"] < 1e6 and t["wall_time_s"] > 0
    assert len({t["seed"] for t in trials}) == 4

    # Table 2 numbers are the statistics of results.json (computed independently here)
    table = (out / "table2.md").read_text()
    rows = {}
    for line in table.splitlines():  # the first table (the second one lists gains and times)
        label = line.split("|")[1].strip() if line.startswith("|") else None
        if label in ("GA", "PSO"):
            rows.setdefault(label, [c.strip() for c in line.split("|")[2:-1]])
    for algo, label, paper in (("ga", "GA", "0.4316"), ("pso", "PSO", "0.1594")):
        cf = np.array([t["best_cf"] for t in trials if t["algo"] == algo])
        row = rows[label]
        assert row[0] == "2"
        assert row[1:4] == [f"{cf.min():.4f}", f"{cf.mean():.4f}", f"{cf.max():.4f}"]
        assert row[4] == f"{cf.mean():.4f} ± {cf.std(ddof=1):.4f}"
        assert row[5] == "25" and row[6] == paper
        s = doc["summary"][algo]
        assert s["best"] == cf.min() and s["worst"] == cf.max()
        assert math.isclose(s["mean"], cf.mean(), rel_tol=1e-12)
    assert "Table 2" in proc.stdout and "| PSO |" in proc.stdout


def test_best_gains_yaml_reproduces_the_cf(tiny_run):
    from fjr_rt.sim import cost_of_gains

    out, _ = tiny_run
    doc = json.loads((out / "results.json").read_text())
    best_pso = min((t for t in doc["trials"] if t["algo"] == "pso"), key=lambda t: t["best_cf"])
    text = (out / "best_gains.yaml").read_text()
    assert "PSO" in text and str(best_pso["seed"]) in text and repr(best_pso["best_cf"]) in text
    cfg = load_config(out / "best_gains.yaml", case=2)  # as fjr-sim --case 2 --gains loads it
    g = cfg.controller.gains
    assert [g.kp, g.kd, g.ki] == [best_pso["best_gains"][k] for k in ("kp", "kd", "ki")]
    cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation,
                                                                  duration=doc["horizon_s"]))
    cf = float(cost_of_gains(cfg, np.array([[g.kp, g.kd, g.ki]]))[0])
    assert cf == best_pso["best_cf"]


def test_same_seed_same_results_with_one_worker(tiny_run, tmp_path, console_script,
                                                subprocess_env):
    ref, _ = tiny_run
    out = tmp_path / "serial"
    _run(console_script, subprocess_env, "--algo", "both", "--trials", "2", "--workers", "1",
         "--out", str(out), *TINY)
    assert _trials(out) == _trials(ref)
    assert (out / "best_gains.yaml").read_text().split("# Made by")[0] == \
        (ref / "best_gains.yaml").read_text().split("# Made by")[0]


def test_concurrent_trials_equal_sequential_trials(tiny_run, tmp_path, console_script,
                                                  subprocess_env):
    # the default runs the trials side by side (fjr_rt.tuning.pool); one after the other
    # must give the same records, bit for bit
    ref, _ = tiny_run
    out = tmp_path / "sequential"
    _run(console_script, subprocess_env, "--algo", "both", "--trials", "2", "--workers", "2",
         "--sequential", "--out", str(out), *TINY)
    assert _trials(out) == _trials(ref)
    doc = json.loads((ref / "results.json").read_text())
    assert doc["sessions"][-1]["backend"].endswith("(concurrent trials)")
    # each record holds its share of the shared wall time: the shares add up to the session's
    shares = sum(t["wall_time_s"] for t in doc["trials"])
    assert all(t["side_by_side"] == 4 for t in doc["trials"])
    assert shares <= doc["sessions"][-1]["wall_time_s"] * 1.0001


def test_pooled_objective_hands_each_trial_its_own_rows():
    from fjr_rt.tuning.pool import PooledObjective

    calls = []

    class Sum:
        workers = 1

        def __call__(self, X):
            calls.append(len(X))
            return X.sum(axis=1)

    pool = PooledObjective(Sum())
    got = {}

    def job(i):
        def run(obj):
            out = []
            for r in range(3 + i):  # jobs of different lengths
                X = np.full((i + 1, 2), float(10 * i + r))
                out.append(obj(X).tolist())
            return out
        return run

    pool.serve([job(i) for i in range(3)], lambda i, res: got.__setitem__(i, res))
    for i in range(3):
        assert got[i] == [[2.0 * (10 * i + r)] * (i + 1) for r in range(3 + i)]
    # rounds: all three jobs together while they all run, then the longer ones alone
    assert calls == [6, 6, 6, 5, 3]


def test_pooled_objective_stops_every_trial_when_one_fails():
    from fjr_rt.tuning.pool import PooledObjective

    class Ident:
        workers = 1

        def __call__(self, X):
            return X[:, 0]

    def good(obj):
        while True:
            obj(np.ones((1, 1)))

    def bad(obj):
        obj(np.ones((1, 1)))
        raise RuntimeError("trial failed")

    pool = PooledObjective(Ident())
    with pytest.raises(RuntimeError, match="trial failed"):
        pool.serve([good, bad, good], lambda i, res: None)


def test_resume_continues_and_keeps_finished_trials(tiny_run, tmp_path, console_script,
                                                    subprocess_env):
    ref, _ = tiny_run
    out = tmp_path / "resumed"
    _run(console_script, subprocess_env, "--algo", "pso", "--trials", "1", "--out", str(out), *TINY)
    first = _trials(out)
    assert list(first) == [("pso", 0)]
    # without --resume an existing study is not overwritten
    p = _run(console_script, subprocess_env, "--algo", "both", "--trials", "2", "--out", str(out),
             *TINY, check=False)
    assert p.returncode == 2 and "--resume" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    # a different seed cannot resume
    bad = [a if a != "7" else "8" for a in TINY]
    p = _run(console_script, subprocess_env, "--trials", "2", "--out", str(out), "--resume", *bad,
             check=False)
    assert p.returncode == 2 and "tuning.seed: 7 there, 8 now" in p.stderr
    p = _run(console_script, subprocess_env, "--algo", "both", "--trials", "2", "--out", str(out),
             "--resume", *TINY)
    assert "1 finished trial(s) kept, 3 to run" in p.stderr
    done = _trials(out)
    assert done[("pso", 0)] == first[("pso", 0)]
    assert done == _trials(ref)  # as if it had run in one go


def test_ctrl_c_keeps_finished_trials_and_resume_completes(tmp_path, console_script,
                                                          subprocess_env):
    out = tmp_path / "sigint"
    args = ["--algo", "both", "--trials", "40", "--out", str(out), "--workers", "1",
            "--particles", "4", "--iterations", "3", "--horizon", "0.5", "--seed", "3",
            "--sequential"]
    proc = subprocess.Popen([console_script("fjr-tune"), *args], env=subprocess_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = out / "results.json"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if json.loads(results.read_text())["trials"]:
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    kept = _trials(out)
    # 80 trials do not finish in the ~50 ms between the first one landing and the signal
    assert proc.returncode != 0, "the study finished before SIGINT arrived: raise --trials"
    assert proc.returncode == 130, err
    assert "finished trial(s) kept" in err and "Traceback" not in err
    assert 1 <= len(kept) < 80
    assert (out / "table2.md").exists()  # reports of the finished trials
    _run(console_script, subprocess_env, *args, "--resume")
    done = _trials(out)
    assert len(done) == 80
    assert all(done[k] == v for k, v in kept.items())


def test_ctrl_c_stops_concurrent_trials_and_resume_completes(tmp_path, console_script,
                                                            subprocess_env):
    out = tmp_path / "sigint-concurrent"
    args = ["--algo", "pso", "--trials", "6", "--out", str(out), "--workers", "1",
            "--particles", "4", "--iterations", "400", "--horizon", "0.5", "--seed", "3"]
    proc = subprocess.Popen([console_script("fjr-tune"), *args], env=subprocess_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = out / "results.json"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not results.exists():
        time.sleep(0.02)
    time.sleep(1.0)  # mid-run: 6 x 1604 evaluations of 0.5 s take far longer
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "finished trial(s) kept" in err and "Traceback" not in err
    assert _trials(out) == {}


# ---- configuration ---------------------------------------------------------------------
def test_tuning_yaml_holds_the_builtin_paper_defaults(repo_root):
    from fjr_rt.tuning.study import TuningSettings, parse_tuning

    s = parse_tuning(read_yaml(repo_root / "configs" / "tuning.yaml")["tuning"])
    assert s == TuningSettings()
    assert (s.pso.particles, s.pso.iterations, s.pso.w1, s.pso.w2, s.pso.n) == (20, 100, 0.9, 0.4, 1.0)
    assert (s.pso.c1i, s.pso.c1f, s.pso.c2i, s.pso.c2f) == (2.5, 0.5, 0.5, 2.5)
    assert s.box() == [(0.0, 600.0), (0.0, 600.0), (0.0, 20.0)]
    assert (s.ga.population, s.ga.generations) == (20, 100)


@pytest.mark.parametrize("section, message", [
    ({"pso": {"w1": float("nan")}}, "tuning.pso.w1: must be finite"),
    ({"pso": {"w3": 1.0}}, "tuning.pso.w3: unknown key"),
    ({"pso": {"particles": 2.5}}, "tuning.pso.particles: expected an integer"),
    ({"pso": {"particles": True}}, "tuning.pso.particles: expected an integer"),
    ({"pso": {"boundary": "wrap"}}, "tuning.pso.boundary: must be one of"),
    ({"ga": {"crossover_prob": 1.5}}, "tuning.ga.crossover_prob: must be in [0, 1]"),
    ({"ga": {"elite": 20}}, "tuning.ga.elite: must be < ga.population"),
    ({"ga": "sbx"}, "tuning.ga: expected a mapping"),
    ({"bounds": {"kp": [600, 0]}}, "tuning.bounds.kp: low must be < high"),
    ({"bounds": {"kp": [-1, 600]}}, "tuning.bounds.kp[0]: must be in [0, 1e6]"),
    ({"bounds": {"kx": [0, 1]}}, "tuning.bounds.kx: unknown key"),
    ({"horizon": float("inf")}, "tuning.horizon: must be finite"),
    ({"horizon": "20 s"}, "tuning.horizon: expected a number or null"),
    ({"trials": 0}, "tuning.trials: must be in [1, 1e4]"),
    ({"iterations": 5}, "tuning.iterations: unknown key"),
])
def test_malformed_tuning_section_names_the_key(section, message):
    from fjr_rt.tuning.study import parse_tuning

    with pytest.raises(ConfigError) as exc:
        parse_tuning(section)
    assert str(exc.value).startswith(message) and "\n" not in str(exc.value)


def test_malformed_config_file_is_one_line_exit_2(tmp_path, console_script, subprocess_env):
    bad = tmp_path / "bad.yaml"
    bad.write_text("tuning:\n  pso:\n    w1: .nan\n")
    p = _run(console_script, subprocess_env, "--config", str(bad), "--out", str(tmp_path / "o"),
             check=False)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "tuning.pso.w1: must be finite" in lines[0] and str(bad) in lines[0]
    assert not (tmp_path / "o" / "results.json").exists()


def test_trial_seeds_are_derived_and_distinct():
    from fjr_rt.tuning.study import trial_seed

    seeds = {trial_seed(1, a, k) for a in ("pso", "ga") for k in range(20)}
    assert len(seeds) == 40
    assert trial_seed(1, "pso", 3) == trial_seed(1, "pso", 3) != trial_seed(2, "pso", 3)
    expect = np.random.SeedSequence(1, spawn_key=(0, 3)).generate_state(1, np.uint64)[0]
    assert trial_seed(1, "pso", 3) == int(expect)


# ---- progress display ----------------------------------------------------------------------
class _Partial:
    def __init__(self, nit, nfev, fun):
        self.nit, self.nfev, self.fun = nit, nfev, fun


def _drive(tty):
    from fjr_rt.tuning.progress import Progress

    now = [0.0]
    buf = io.StringIO()
    p = Progress(buf, tty=tty, refresh=0.2, log_every=5.0, clock=lambda: now[0])
    p.set_trial_counts({"pso": 1})
    p.start([("pso", 0, 30)])
    p.begin_trial("pso", 0, 2, 30)
    for it in range(1, 3):
        now[0] += 3.0
        p.callback(_Partial(it, 10 * (it + 1), 1.0 / it))
    p.end_trial({"algo": "pso", "trial": 0, "nfev": 30, "best_cf": 0.5, "wall_time_s": 6.0,
                 "best_gains": {"kp": 1.0, "kd": 2.0, "ki": 3.0}})
    p.close()
    return buf.getvalue()


def test_progress_tty_line_and_plain_log():
    tty = _drive(True)
    assert "\rpso trial 1/1  iter   1/2  best 1" in tty and "ev/s  ETA" in tty
    assert "pso trial 1/1 done: CF 0.5" in tty
    plain = _drive(False)
    assert "\r" not in plain
    lines = plain.splitlines()
    assert any("iter   2/2" in ln for ln in lines)  # one periodic line (every 5 s)
    assert not any("iter   1/2" in ln for ln in lines)
    assert lines[-1].startswith("pso trial 1/1 done")


# ---- Dask backend --------------------------------------------------------------------------
def test_cluster_backend_gives_identical_results(tmp_path):
    distributed = pytest.importorskip(
        "dask.distributed",
        reason="!!! dask[distributed] NOT INSTALLED: fjr-tune --cluster (DaskBackend) is NOT "
               "TESTED here; pip install 'fjr[cluster]' to run this test !!!")
    from fjr_rt.tuning.study import DaskObjective, LocalObjective, Study, study_config

    cfg, st = study_config(horizon=1.0, trials=2, seed=7, particles=5, iterations=4)
    with LocalObjective(cfg, 1) as obj:
        local = Study(cfg, st, tmp_path / "local", ("pso", "ga"))
        local.load(resume=False)
        local.run(obj)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        study = Study(cfg, st, tmp_path / "dask", ("pso", "ga"))
        study.load(resume=False)
        with DaskObjective(cfg, cluster.scheduler_address) as obj:
            assert obj.workers == 2
            study.run(obj)
    assert _trials(tmp_path / "dask") == _trials(tmp_path / "local")
    assert len(_trials(tmp_path / "dask")) == 4
