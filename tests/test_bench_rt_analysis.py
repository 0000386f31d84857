"""benchmarks/bench_rt.py's host-speed analysis (the README's split of each node's compute p99
into cycles at full speed and the rest): which cycles count as run at full speed."""
from __future__ import annotations

import importlib.util

import numpy as np



def _bench_rt(repo_root):
    spec = importlib.util.spec_from_file_location("bench_rt", repo_root / "benchmarks" / "bench_rt.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _probes(slow_cpu: int, slow_from: float, slow_to: float) -> np.ndarray:
    """Probes of CPUs 0 and 1 every 100 ms for 10 s at 33 µs; ``slow_cpu`` at 2x in [from, to)."""
    rows = []
    for k in range(100):
        t = 1000.0 + 0.1 * k
        for cpu in (0, 1):
            slow = cpu == slow_cpu and slow_from <= t - 1000.0 < slow_to
            rows.append((t + 0.001 * cpu, cpu, 66.0 if slow else 33.0 + 0.1 * (k % 3)))
    return np.array(rows)


def test_cycles_near_a_slow_probe_are_not_at_full_speed(repo_root):
    b = _bench_rt(repo_root)
    probes = _probes(slow_cpu=1, slow_from=3.0, slow_to=4.0)
    wall = 1000.0 + np.arange(0, 10.0, 0.001)
    ok, ref = b.full_speed(probes, wall)
    assert ref == 33.0
    rel = wall - 1000.0
    # slow probes of CPU 1 at 3.0 ... 3.9 s (+1 ms): a cycle within one interval of one is not
    assert not ok[(rel > 2.95) & (rel < 3.95)].any()
    assert ok[(rel < 2.85) | (rel > 4.05)].all()
    # judged by CPU 0 alone (a node pinned there), every cycle ran at full speed
    ok0, _ = b.full_speed(probes, wall, cpu=0)
    assert ok0.all()
    ok1, _ = b.full_speed(probes, wall, cpu=1)
    assert (ok1 == ok).all()


def test_a_run_without_slow_probes_is_all_full_speed(repo_root):
    b = _bench_rt(repo_root)
    probes = _probes(slow_cpu=0, slow_from=20.0, slow_to=21.0)  # never slow
    ok, _ = b.full_speed(probes, 1000.0 + np.arange(0, 10.0, 0.01))
    assert ok.all()
