"""Tuning benchmark (not a test): closed-loop evaluations per second, serial vs parallel,
and the wall time of one PSO run of 20 particles x 100 iterations (2,020 evaluations).

    .venv/bin/python benchmarks/bench_tune.py [--candidates 40] [--repeat 3] [--no-pso] [--serial-pso]
                                              [--robust]

* Evaluations/s: the same ``--candidates`` gains, drawn uniformly in the search box
  (seed 0; a mix of converging and diverging loops, like an initial swarm), evaluated
  by ``fjr_rt.tuning.study.LocalObjective`` (``cost_of_gains``, numba ``prange``
  over the candidates) with 1 thread (the serial baseline) and with all cores, best
  of ``--repeat``; the two cost vectors must be bit-identical.
* One PSO run with the paper's settings (case-2 nominal plant, 20 s horizon, seed 1)
  on all cores — target <= 8 s on the 2-core reference machine. ``--serial-pso``
  also times it on 1 thread.
* The full Table 2 (PSO + GA, 20 trials each) estimated from the rate of full SIMD blocks
  (the study runs its trials side by side: fjr_rt/tuning/pool.py) — target <= 5 min; the
  measured figure is ``make tune``'s "study wall time".
* ``--robust``: one PSO run (20 x 100) under the robust cost of configs/tune_robust.yaml
  (an ensemble of scenarios per candidate) — target <= 60 s.

The reference machine is shared and noisy; the load average is printed with the
figures so they can be judged.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-pso", action="store_true", help="skip the 20 x 100 PSO run")
    ap.add_argument("--serial-pso", action="store_true", help="also time the PSO run on 1 thread")
    ap.add_argument("--robust", action="store_true",
                    help="also time one PSO run under the robust cost (configs/tune_robust.yaml)")
    args = ap.parse_args(argv)

    import numba

    from fjr_rt.tuning import minimize_pso
    from fjr_rt.tuning.study import LocalObjective, study_config, trial_seed

    cfg, st = study_config()
    box = np.array(st.box())
    cores = int(numba.config.NUMBA_NUM_THREADS)
    print(f"bench_tune: python {platform.python_version()}, numba {numba.__version__} "
          f"(threading layer {numba.config.THREADING_LAYER}), "
          f"{os.cpu_count()} CPUs, {cores} numba threads, "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"  closed loop: horizon {cfg.simulation.duration:g} s, Ts {cfg.controller.ts * 1e3:g} ms, "
          f"{cfg.simulation.substeps} RK4 substeps")

    X = box[:, 0] + (box[:, 1] - box[:, 0]) * np.random.default_rng(0).random((args.candidates, 3))
    rates = {}
    costs = {}
    for threads in (1, cores):
        obj = LocalObjective(cfg, threads)
        obj.warmup()
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            c = obj(X)
            best = min(best, time.perf_counter() - t0)
        rates[threads] = args.candidates / best
        costs[threads] = c
        print(f"  {threads} thread(s): {rates[threads]:8.1f} evaluations/s "
              f"({best * 1e3 / args.candidates:.1f} ms each, best of {args.repeat} x {args.candidates})")
    same = np.array_equal(costs[1], costs[cores])
    print(f"  speed-up {rates[cores] / rates[1]:.2f}x on {cores} threads; costs identical: {same}; "
          f"diverged candidates {int(np.sum(costs[1] >= 1e6))}/{args.candidates}")

    if not args.no_pso:
        runs = [cores] + ([1] if args.serial_pso and cores != 1 else [])
        for threads in runs:
            obj = LocalObjective(cfg, threads)
            obj.warmup()
            t0 = time.perf_counter()
            res = minimize_pso(obj, st.box(), rng=trial_seed(1, "pso", 0), **st.pso.kwargs())
            wall = time.perf_counter() - t0
            verdict = "meets" if wall <= 8 else "MISSES"
            print(f"  PSO {st.pso.particles} x {st.pso.iterations} on {threads} thread(s): "
                  f"{wall:.1f} s for {res.nfev} evaluations ({res.nfev / wall:.1f} ev/s), "
                  f"CF {res.fun:.6g}; {verdict} the 8 s target")
        # the study's trials side by side fill the SIMD blocks: the rate of a large batch
        obj = LocalObjective(cfg, cores)
        big = box[:, 0] + (box[:, 1] - box[:, 0]) * np.random.default_rng(1).random((32 * cores, 3))
        obj(big[:2])
        t0 = time.perf_counter()
        obj(big)
        full_rate = len(big) / (time.perf_counter() - t0)
        est = 2 * st.trials * st.budget("pso") / full_rate
        print(f"  full SIMD blocks ({len(big)} candidates): {full_rate:.1f} evaluations/s; estimated "
              f"full Table 2 (PSO + GA, {st.trials} trials each, side by side): {est / 60:.1f} min "
              f"(target 5 min; measured: make tune)")
    if args.robust:
        from pathlib import Path

        from fjr_rt.tuning.study import make_objective

        rcfg, rst = study_config(Path(__file__).resolve().parents[1] / "configs" / "tune_robust.yaml")
        with make_objective(rcfg, rst) as robj:
            robj.begin(trial_seed(rst.seed, "pso", 0) % (2**62))
            t0 = time.perf_counter()
            res = minimize_pso(robj, rst.box(), rng=trial_seed(rst.seed, "pso", 0), **rst.pso.kwargs())
            wall = time.perf_counter() - t0
        n_sims = res.nfev * rst.robust.scenarios
        print(f"  robust PSO {rst.pso.particles} x {rst.pso.iterations} ({rst.robust.scenarios} scenarios "
              f"per candidate, {n_sims} closed loops): {wall:.1f} s ({n_sims / wall:.1f} closed loops/s), "
              f"J {res.fun:.6g}; {'meets' if wall <= 60 else 'MISSES'} the 60 s target")
    print(f"  load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
