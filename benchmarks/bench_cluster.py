"""Cluster benchmark (not a test): the robust cost on a Dask LocalCluster against local threads.

    .venv/bin/python benchmarks/bench_cluster.py [--workers 2] [--iterations 5] [--particles 20]

Evaluates the same populations under the robust cost (configs/tune_robust.yaml: an
ensemble of scenarios per candidate, fjr_rt/robust.py) twice, in one run:

* locally, ``--workers`` numba threads in this process (``LocalRobustObjective``);
* on a ``dask.distributed.LocalCluster`` of ``--workers`` worker processes with one thread
  each (``DaskRobustObjective``, what ``fjr-tune --cluster ADDRESS`` uses);

checks that both give the same costs bit for bit, prints the speed-up of the cluster over
the threads, and from the cluster's rate the number of such workers a 1 000-trial robust
study (20 particles x 100 iterations each) needs to finish in 10 minutes, assuming the rate
scales linearly with workers (the populations split into independent chunks; the
scheduler's overhead per round is measured here, not extrapolated away).
Needs the ``cluster`` extra (dask[distributed]).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="threads locally, worker processes on the cluster")
    ap.add_argument("--iterations", type=int, default=5, help="populations evaluated per backend")
    ap.add_argument("--particles", type=int, default=20, help="candidates per population")
    args = ap.parse_args(argv)

    try:
        from distributed import LocalCluster
    except ImportError:
        print("bench_cluster: needs dask[distributed] (pip install -e '.[cluster]')")
        return 1
    from fjr_rt.tuning.study import DaskRobustObjective, LocalRobustObjective, study_config

    cfg, st = study_config(REPO / "configs" / "tune_robust.yaml")
    box = np.array(st.box())
    rng = np.random.default_rng(0)
    pops = [box[:, 0] + (box[:, 1] - box[:, 0]) * rng.random((args.particles, 3))
            for _ in range(args.iterations)]
    m = st.robust.scenarios
    sims = args.iterations * args.particles * m
    print(f"bench_cluster: {os.cpu_count()} CPUs, robust cost with {m} scenarios per candidate, "
          f"{args.iterations} populations of {args.particles} ({sims} closed loops of "
          f"{cfg.simulation.duration:g} s), load average {os.getloadavg()[0]:.2f}")

    def run(obj) -> tuple[float, np.ndarray]:
        obj.begin(1)
        obj(pops[0][:1])  # load the kernels (workers: first task)
        obj.begin(1)
        t0 = time.perf_counter()
        costs = np.concatenate([obj(x) for x in pops])
        return time.perf_counter() - t0, costs

    with LocalRobustObjective(cfg, st.robust, args.workers) as local:
        t_local, c_local = run(local)
    print(f"  local   {args.workers} numba threads:          {t_local:6.1f} s = {sims / t_local:6.1f} closed loops/s")

    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        with DaskRobustObjective(cfg, st.robust, cluster.scheduler_address) as dask_obj:
            t_dask, c_dask = run(dask_obj)
    same = np.array_equal(c_local, c_dask)
    print(f"  cluster {args.workers} worker processes x 1 thread: {t_dask:6.1f} s = {sims / t_dask:6.1f} closed loops/s; "
          f"costs identical to local: {same}")
    print(f"  speed-up of the cluster over the threads: {t_local / t_dask:.2f}x")
    per_worker = sims / t_dask / args.workers  # closed loops per second and worker
    study = 1000 * (st.pso.particles * (st.pso.iterations + 1)) * m
    need = study / per_worker / 600.0
    print(f"  a 1 000-trial robust study ({st.pso.particles} x {st.pso.iterations}, {m} scenarios: "
          f"{study:.3g} closed loops) in 10 min needs ~{int(np.ceil(need))} such workers "
          f"({per_worker:.1f} closed loops/s each), scaling linearly")
    print(f"  load average now {os.getloadavg()[0]:.2f}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
