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
    threads vs the same kernel on one thread;
  * the SIMD batch kernel (fjr_rt.sim.batch_kernel) against the scalar kernel, both on ONE
    thread (per core), over ``--candidates`` gains, for each lane width of ``--lanes``: sims/s
    and the ratio (target >= 4x), the costs compared bit for bit;
  * the floor: measured ns per derivative evaluation (scalar, and per lane in a loop over
    16 lanes), the 2 x substeps x 4 evaluations per control period, and how close the batch
    kernel's ns per simulated period and lane gets to that plant-only floor.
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


def batch_vs_scalar(cfg, args) -> None:
    """SIMD batch kernel vs scalar kernel on one thread, and the derivative-evaluation floor."""
    import numba

    from fjr_rt.sim import cost_of_gains, cost_of_gains_scalar, kernel_args
    from plant_emulator.dynamics import derivatives_lane

    n = args.candidates
    rng = np.random.default_rng(0)
    gains = np.column_stack([rng.uniform(10, 400, n), rng.uniform(1, 250, n), rng.uniform(1, 19, n)])
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        cost_of_gains_scalar(cfg, gains[:1])
        widths = [int(w) for w in args.lanes.split(",")]
        cost_of_gains(cfg, gains[:1], lanes=widths[0])  # compile or load
        reps = max(1, args.repeat // 5)
        t_sc = best_of(lambda: cost_of_gains_scalar(cfg, gains), reps)
        ref = cost_of_gains_scalar(cfg, gains)
        print(f"per core  (1 thread, {n} candidates, load average {os.getloadavg()[0]:.2f}): "
              f"scalar kernel {n / t_sc:7.1f} sims/s")
        best_rate = 0.0
        cpu = time.process_time  # this process's CPU time: robust to other processes' load
        for w in widths:
            t_b = best_of(lambda: cost_of_gains(cfg, gains, lanes=w), reps)
            c_b = best_of(lambda: cost_of_gains(cfg, gains, lanes=w), reps, cpu)
            same = np.array_equal(cost_of_gains(cfg, gains, lanes=w), ref)
            t_sc2 = best_of(lambda: cost_of_gains_scalar(cfg, gains), reps)  # baseline again, same load
            c_sc = best_of(lambda: cost_of_gains_scalar(cfg, gains), reps, cpu)
            ratio = (n / t_b) / (n / min(t_sc, t_sc2))
            best_rate = max(best_rate, n / c_b)
            print(f"per core  batch kernel, {w:2d} lanes {n / t_b:7.1f} sims/s = {ratio:5.2f} x scalar "
                  f"(wall); CPU time: {n / c_b:7.1f} vs {n / c_sc:7.1f} sims/s per CPU second = "
                  f"{c_sc / c_b:5.2f} x (target >= 4x); costs bit-identical to scalar: {same}; "
                  f"load average {os.getloadavg()[0]:.2f}")
    finally:
        numba.set_num_threads(threads)

    # floor: ns per derivative evaluation, scalar and per lane over SIMD_LANES lanes (a
    # compile-time trip count, as in the batch kernel's blocks: the loop vectorizes)
    from fjr_rt.sim import SIMD_LANES

    x0, p, *_rest = kernel_args(cfg)
    ts, substeps = cfg.controller.ts, cfg.simulation.substeps
    evals = 200_000

    @numba.njit(cache=False, error_model="numpy")
    def one_lane_evals(x, u, pp, dx, reps):
        for r in range(reps):
            derivatives_lane(1e-3 * r, x, u, pp, dx, 0)
            x[0, 0] += 1e-9 * dx[2, 0]

    @numba.njit(cache=False, error_model="numpy")
    def simd_lane_evals(x_in, u_in, pp_in, dx_out, reps):
        # local arrays of constant shape, as closed_loop_block allocates them
        x = np.empty((x_in.shape[0], SIMD_LANES))
        u = np.empty((2, SIMD_LANES))
        pp = np.empty((pp_in.shape[0], SIMD_LANES))
        dx = np.empty((x_in.shape[0], SIMD_LANES))
        x[:] = x_in
        u[:] = u_in
        pp[:] = pp_in
        for r in range(reps):
            for lane in range(SIMD_LANES):
                derivatives_lane(1e-3 * r, x, u, pp, dx, lane)
            for lane in range(SIMD_LANES):
                x[0, lane] += 1e-9 * dx[2, lane]
        dx_out[:] = dx

    for lanes, fn in ((1, one_lane_evals), (SIMD_LANES, simd_lane_evals)):
        x = np.tile(x0[:, None], (1, lanes)) + 0.1
        u = np.full((2, lanes), 3.0)
        pp = np.tile(p[:, None], (1, lanes))
        dx = np.empty_like(x)
        fn(x, u, pp, dx, 10)
        reps = evals // lanes
        t = best_of(lambda fn=fn, x=x, u=u, pp=pp, dx=dx, reps=reps: fn(x, u, pp, dx, reps), 3)
        ns = t / (reps * lanes) * 1e9
        print(f"floor     derivative evaluation: {ns:6.1f} ns per lane ({lanes} lane(s)); "
              f"{4 * substeps} per control period -> plant-only floor {4 * substeps * ns:6.0f} ns "
              f"per period and lane")
    steps = int(round(cfg.simulation.duration / ts))
    if best_rate > 0:
        print(f"batch     best {1e9 / best_rate / steps:6.0f} ns (CPU) per simulated period and lane "
              f"(~{OPS_PER_PERIOD} float ops per period counted in docs/performance.md)")


#: float operations per control period, counted in docs/performance.md (2 substeps)
OPS_PER_PERIOD = 1500


def time_split(args) -> None:
    """Where the batch kernel's time goes: CPU ns per simulated period and lane (16-lane
    blocks, one thread) by controller kind and RK4 substeps (case 2, quantized)."""
    import dataclasses

    import numba

    from fjr_rt.config import load_config
    from fjr_rt.sim import SIMD_LANES, evaluate_batch, kernel_args

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        for kind, substeps in (("afc", 2), ("afc", 1), ("afc", 4), ("cascade_pd", 2), ("cascade_pd", 1)):
            cfg = load_config(case=2)
            cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, kind=kind))
            ka = kernel_args(cfg)
            n = 2 * SIMD_LANES
            rows = (np.tile(ka.x0, (n, 1)), np.tile(ka.p, (n, 1)), np.tile(ka.cp, (n, 1)), ka.kind,
                    ka.steps, substeps, ka.q, ka.quant, ka.amp, ka.half_period)
            evaluate_batch(*rows, lanes=SIMD_LANES)
            t = best_of(lambda rows=rows: evaluate_batch(*rows, lanes=SIMD_LANES), 3, time.process_time)
            print(f"split     {kind:<10s} {substeps} substep(s): {t / n / ka.steps * 1e9:6.0f} ns (CPU) "
                  f"per simulated period and lane")
    finally:
        numba.set_num_threads(threads)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=10, help="kernel timings, best of N")
    ap.add_argument("--ref-duration", type=float, default=0.5, help="reference horizon, s")
    ap.add_argument("--ref-method", default="LSODA", choices=("LSODA", "Radau"))
    ap.add_argument("--no-cold", action="store_true", help="skip the fresh-process timings")
    ap.add_argument("--candidates", type=int, default=48, help="batch vs scalar: candidates")
    ap.add_argument("--lanes", default="4,8,16", help="batch vs scalar: lane widths (comma list)")
    ap.add_argument("--no-ref", action="store_true", help="skip the scipy reference timing")
    ap.add_argument("--split", action="store_true",
                    help="also: the batch kernel's time by controller kind and substeps")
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

    if not args.no_ref:
        ref_cfg = with_duration(cfg, args.ref_duration)
        ref = reference_closed_loop(ref_cfg, method=args.ref_method, rtol=1e-9, atol=1e-12)
        t_ref = ref.seconds / args.ref_duration * duration
        print(f"reference solve_ivp {args.ref_method} rtol 1e-9 per period: {ref.seconds:.2f} s for "
              f"{args.ref_duration:g} s simulated -> {t_ref:8.1f} s per 20 s run (extrapolated)")
        print(f"ratio     reference / kernel        {t_ref / t_sim:8.0f} x (simulate), "
              f"{t_ref / t_kernel:.0f} x (bare)")

    batch_vs_scalar(cfg, args)
    if args.split:
        time_split(args)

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
