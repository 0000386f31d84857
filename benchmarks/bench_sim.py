"""Benchmark of the offline closed loop (not a test).

    .venv/bin/python benchmarks/bench_sim.py [--repeat 10] [--ref-duration 0.5] [--no-cold]

Prints, in one run:
  * the compiled kernel: one 20 s case-1 closed loop (20 000 control periods, RK4 with the
    default substeps), best of N after warm-up, both as ``simulate`` (with the recorded trace)
    and as the bare kernel the tuner calls (no trace);
  * the scipy reference loop (fjr_rt.verify: solve_ivp per control period, LSODA rtol 1e-9)
    over a shorter horizon, extrapolated linearly per simulated second to 20 s, and the ratio;
  * the first call in a fresh process: with a cold numba cache (NUMBA_CACHE_DIR = a new empty
    directory: compilation) and again with that cache warm (cache load);
  * cost_of_gains throughput for 20 candidates: the parallel (prange) batch kernel on all
    threads vs the same kernel on one thread.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

FIRST_CALL = r"""
import time
t0 = time.perf_counter()
from fjr_rt.config import load_config
from fjr_rt.sim import simulate
t1 = time.perf_counter()
simulate(load_config(case=1))
t2 = time.perf_counter()
from fjr_rt.sim import cost_of_gains
cost_of_gains(load_config(case=1), [[20.0, 2.0, 10.0]])
t3 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f} {t3 - t2:.3f}")
"""


def best_of(fn, repeat: int, clock=time.perf_counter) -> float:
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def first_call(cache_dir: str) -> tuple[float, float, float]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", FIRST_CALL], env=env, capture_output=True,
                         text=True, check=True, timeout=900)
    a, b, c = (float(v) for v in out.stdout.split())
    return a, b, c


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=10, help="kernel timings, best of N")
    ap.add_argument("--ref-duration", type=float, default=0.5, help="reference horizon, s")
    ap.add_argument("--ref-method", default="LSODA", choices=("LSODA", "Radau"))
    ap.add_argument("--no-cold", action="store_true", help="skip the fresh-process timings")
    args = ap.parse_args(argv)

    import numba

    from fjr_rt.config import load_config
    from fjr_rt.sim import N_TRACE, closed_loop_kernel, cost_of_gains, kernel_args, simulate
    from fjr_rt.verify import reference_closed_loop, with_duration

    cfg = load_config(case=1)
    duration = cfg.simulation.duration
    print(f"machine: {os.cpu_count()} CPUs, numba {numba.__version__}, {numba.get_num_threads()} threads, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"case 1, {duration:g} s, Ts = {cfg.controller.ts * 1e3:g} ms, "
          f"substeps = {cfg.simulation.substeps} (RK4 step {cfg.controller.ts / cfg.simulation.substeps * 1e3:g} ms)")

    simulate(cfg)  # warm-up: compile or load the cache
    t_sim = best_of(lambda: simulate(cfg), args.repeat)
    x0, p, cp, kind, steps, substeps, q, quant, amp, hp = kernel_args(cfg)
    empty = np.zeros((0, N_TRACE))
    t_kernel = best_of(
        lambda: closed_loop_kernel(x0, p, cp, kind, steps, substeps, q, quant, amp, hp, empty),
        args.repeat)
    cpu_sim = best_of(lambda: simulate(cfg), args.repeat, time.process_time)
    cpu_kernel = best_of(
        lambda: closed_loop_kernel(x0, p, cp, kind, steps, substeps, q, quant, amp, hp, empty),
        args.repeat, time.process_time)
    print(f"kernel    simulate() with trace     {t_sim * 1e3:8.1f} ms per 20 s run (best of {args.repeat}), "
          f"CPU {cpu_sim * 1e3:.1f} ms")
    print(f"kernel    bare, no trace (tuner)    {t_kernel * 1e3:8.1f} ms per 20 s run (best of {args.repeat}), "
          f"CPU {cpu_kernel * 1e3:.1f} ms")

    ref_cfg = with_duration(cfg, args.ref_duration)
    ref = reference_closed_loop(ref_cfg, method=args.ref_method, rtol=1e-9, atol=1e-12)
    t_ref = ref.seconds / args.ref_duration * duration
    print(f"reference solve_ivp {args.ref_method} rtol 1e-9 per period: {ref.seconds:.2f} s for "
          f"{args.ref_duration:g} s simulated -> {t_ref:8.1f} s per 20 s run (extrapolated)")
    print(f"ratio     reference / kernel        {t_ref / t_sim:8.0f} x (simulate), "
          f"{t_ref / t_kernel:.0f} x (bare)")

    gains = np.column_stack([np.linspace(10, 400, 20), np.linspace(1, 250, 20), np.linspace(1, 19, 20)])
    cost_of_gains(cfg, gains[:2])  # warm-up of the batch kernel
    threads = numba.get_num_threads()
    t_par = best_of(lambda: cost_of_gains(cfg, gains), max(1, args.repeat // 3))
    numba.set_num_threads(1)
    t_ser = best_of(lambda: cost_of_gains(cfg, gains), max(1, args.repeat // 3))
    numba.set_num_threads(threads)
    print(f"cost_of_gains 20 candidates: parallel ({threads} threads) {t_par * 1e3:7.1f} ms = "
          f"{20 / t_par:6.1f} sim/s; serial (1 thread) {t_ser * 1e3:7.1f} ms = {20 / t_ser:6.1f} sim/s; "
          f"speed-up {t_ser / t_par:.2f}")

    if not args.no_cold:
        with tempfile.TemporaryDirectory(prefix="fjr-numba-cache-") as cache:
            imp, sim1, batch1 = first_call(cache)
            print(f"fresh process, cold cache (compile): import {imp:.2f} s, first simulate {sim1:.2f} s, "
                  f"first cost_of_gains {batch1:.2f} s")
            imp, sim1, batch1 = first_call(cache)
            print(f"fresh process, warm cache (load):    import {imp:.2f} s, first simulate {sim1:.2f} s, "
                  f"first cost_of_gains {batch1:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
