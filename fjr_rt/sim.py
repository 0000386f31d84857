"""Offline closed loop: the plant kernel and the controller step, sampled at the control period.

Per control period k (t_k = k Ts):
    measure (quantized theta, theta_m, Ia of the plant state at t_k)
    u_k = controller_step(...)               (then quantized as the bus would carry it)
    plant advances over [t_k, t_k + Ts] with u_k held (zero-order hold)

The same sequence runs in a lock-step HIL run, which is why both give identical numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import prange

from plant_emulator.dynamics import inside_envelope, inside_envelope_lane, rk4_lanes, rk4_period_work
from plant_emulator.numba_cache import cached_njit
from plant_emulator.params import N_STATES, pack_plant
from plant_emulator.sensors import (
    command_on_bus, command_on_bus_lanes, measure, measure_lanes, quantization_table,
)

from .config import Config
from .controller import (
    D_SMALL_DE, D_SMALL_E, D_THETA_MD, N_DIAG, N_STATE_COLS, controller_step_inplace, controller_step_lanes, initial_state,
    lowpass_coefficient, theta_norm, trajectory,
)
from .kinds import (
    C_ALPHA_INNER, C_ALPHA_OUTER, C_KD, C_KI, C_KP, C_TS, C_UMAX, N_CONTROLLER_PARAMS, PARAMS,
    kind_code, C_ANTI_WINDUP, C_DELAY, C_GRAV_FF, C_GRAV_A, C_GRAV_B, C_K_NOM1, C_K_NOM2,
)

#: Penalty cost of a run that diverges or leaves the envelope (finite, never an exception).
DIVERGED_COST = 1.0e6

# recorded columns per control step
TRACE_COLUMNS = (
    "t", "theta_d1", "theta_d2", "theta1", "theta2", "dtheta1", "dtheta2", "theta_m1", "theta_m2",
    "dtheta_m1", "dtheta_m2", "ia1", "ia2", "u1", "u2", "E1", "E2", "e1", "e2", "de1", "de2",
    "theta_md1", "theta_md2", "Theta_norm1", "Theta_norm2",
)
N_TRACE = len(TRACE_COLUMNS)
# first column of each group (joint j at +j; the state x at T_X + i, i < N_STATES)
T_T = TRACE_COLUMNS.index("t")
T_THETA_D = TRACE_COLUMNS.index("theta_d1")
T_X = TRACE_COLUMNS.index("theta1")
T_U = TRACE_COLUMNS.index("u1")
T_E = TRACE_COLUMNS.index("E1")
T_SMALL_E = TRACE_COLUMNS.index("e1")
T_DE = TRACE_COLUMNS.index("de1")
T_THETA_MD = TRACE_COLUMNS.index("theta_md1")
T_THETA_NORM = TRACE_COLUMNS.index("Theta_norm1")


def pack_controller(cfg: Config) -> np.ndarray:
    """Flatten the controller config into the kernel's float64 vector (layout: fjr_rt.kinds.PARAMS)."""
    c = cfg.controller
    cp = np.zeros(N_CONTROLLER_PARAMS)
    for param in PARAMS:
        if param.path is not None:
            value: Any = c
            for part in param.path:
                value = getattr(value, part)
            cp[param.index] = value
    cp[C_ALPHA_OUTER] = lowpass_coefficient(c.derivative_cutoff_hz, c.ts)
    cp[C_ALPHA_INNER] = lowpass_coefficient(c.inner_derivative_cutoff_hz, c.ts)
    cp[C_DELAY] = float(cfg.simulation.command_delay)
    cp[C_ANTI_WINDUP] = 1.0 if c.anti_windup else 0.0
    cp[C_GRAV_FF] = 1.0 if c.gravity_feedforward else 0.0
    # the controller's model for the gravity feed-forward: the configured plant *before*
    # ``scale`` (the nominal plant; case 3 and the Monte Carlo perturb only the true plant)
    links = cfg.plant.links
    cp[C_GRAV_A] = links.m2 * links.l2 * links.g
    cp[C_GRAV_B] = (links.m1 + links.m2) * links.l1 * links.g
    cp[C_K_NOM1], cp[C_K_NOM2] = cfg.plant.motor.K
    return cp


def n_steps(cfg: Config) -> int:
    return int(round(cfg.simulation.duration / cfg.controller.ts))


#: Effort statistics of :func:`closed_loop_core` (its ``stats`` argument, when it has N_STATS
#: entries): mean over the samples t_0 .. t_{steps-1} of u1^2 + u2^2 (V^2) and of
#: |u1_k - u1_{k-1}| + |u2_k - u2_{k-1}| (V per control period, zero at k = 0), max |E| per
#: joint over t_0 .. t_steps, and the fraction of samples with |u_j| at u_max (both joints).
ST_MEAN_U2, ST_MEAN_DU, ST_MAX_E1, ST_MAX_E2, ST_SAT = range(5)
N_STATS = 5


@cached_njit
def closed_loop_kernel(x0, p, cp, kind, steps, substeps, q, quant, amp, half_period, trace):
    """Run ``steps`` control periods; fill ``trace`` (steps + 1, N_TRACE) if it has rows.

    Returns (cost CF, steps completed, diverged flag). CF = (1/T) sum Ts (E1^2 + E2^2)
    over the samples t_0 .. t_{steps-1} (rectangle rule), T = steps Ts. A state leaving the
    envelope or a non-finite controller output (command or theta_md) is divergence: the
    cost is DIVERGED_COST.
    """
    return closed_loop_core(x0, p, cp, kind, steps, substeps, q, quant, amp, half_period, trace,
                            np.zeros(0))


@cached_njit
def closed_loop_core(x0, p, cp, kind, steps, substeps, q, quant, amp, half_period, trace, stats):
    """:func:`closed_loop_kernel`, also filling ``stats`` (ST_* layout) if it has N_STATS entries."""
    x = x0.copy()
    st = np.zeros((2, N_STATE_COLS))
    theta = np.empty(2)
    theta_m = np.empty(2)
    ia = np.empty(2)
    theta_d = np.empty(2)
    u = np.zeros(2)
    u_bus = np.zeros(2)
    diag = np.zeros((2, N_DIAG))
    work = np.empty((6, N_STATES))
    ts = cp[C_TS]
    record = trace.shape[0] > 0
    acc = 0.0
    want_stats = stats.shape[0] >= N_STATS
    s_u2 = 0.0
    s_du = 0.0
    s_sat = 0.0
    max_e1 = 0.0
    max_e2 = 0.0
    u_prev0 = 0.0
    u_prev1 = 0.0
    u_sat = cp[C_UMAX] * (1.0 - 1e-12)
    diverged = False
    k = 0
    for k in range(steps + 1):
        t = k * ts
        theta_d[0] = trajectory(t, amp[0], half_period)
        theta_d[1] = trajectory(t, amp[1], half_period)
        measure(x, q, quant, theta, theta_m, ia)
        controller_step_inplace(kind, st, theta, theta_m, ia, theta_d, cp, u, diag)
        command_on_bus(u, q, quant, u_bus)
        e1 = theta_d[0] - x[0]
        e2 = theta_d[1] - x[1]
        if record:
            row = trace[k]
            row[T_T] = t
            for i in range(N_STATES):
                row[T_X + i] = x[i]
            row[T_E] = e1
            row[T_E + 1] = e2
            for j in range(2):
                row[T_THETA_D + j] = theta_d[j]
                row[T_U + j] = u_bus[j]
                row[T_SMALL_E + j] = diag[j, D_SMALL_E]
                row[T_DE + j] = diag[j, D_SMALL_DE]
                row[T_THETA_MD + j] = diag[j, D_THETA_MD]
                # Theta used to compute u_k is the one before this step's update; the norm
                # recorded here is after it (the value entering step k+1)
                row[T_THETA_NORM + j] = theta_norm(st, j)
        if want_stats:
            max_e1 = max(max_e1, abs(e1))
            max_e2 = max(max_e2, abs(e2))
        # a non-finite controller output (e.g. gains so large the state overflows) is
        # divergence, not a silent 0 V on the bus
        if not (math.isfinite(u[0]) and math.isfinite(u[1])
                and math.isfinite(diag[0, D_THETA_MD]) and math.isfinite(diag[1, D_THETA_MD])):
            diverged = True
            break
        if k == steps:
            break
        acc += ts * (e1 * e1 + e2 * e2)
        if want_stats:
            s_u2 += u_bus[0] * u_bus[0] + u_bus[1] * u_bus[1]
            if k > 0:
                s_du += abs(u_bus[0] - u_prev0) + abs(u_bus[1] - u_prev1)
            u_prev0 = u_bus[0]
            u_prev1 = u_bus[1]
            s_sat += (abs(u_bus[0]) >= u_sat) + (abs(u_bus[1]) >= u_sat)
        rk4_period_work(x, u_bus, t, ts, substeps, p, work)
        if not inside_envelope(x, p):
            diverged = True
            break
    if want_stats:
        n = k + 1 if diverged else steps
        stats[ST_MEAN_U2] = s_u2 / n
        stats[ST_MEAN_DU] = s_du / n
        stats[ST_MAX_E1] = max_e1
        stats[ST_MAX_E2] = max_e2
        stats[ST_SAT] = s_sat / (2.0 * n)
    total = steps * ts
    if diverged:
        return DIVERGED_COST, k + 1, True
    return acc / total, steps, False


@cached_njit(parallel=True)
def cost_batch_kernel(gains, x0, p, cp, kind, steps, substeps, q, quant, amp, half_period):
    """CF for each row (kp, kd, ki) of ``gains``, in parallel over rows (deterministic per row)."""
    n = gains.shape[0]
    out = np.empty(n)
    empty = np.zeros((0, N_TRACE))
    for i in prange(n):
        cpi = cp.copy()
        cpi[C_KP] = gains[i, 0]
        cpi[C_KD] = gains[i, 1]
        cpi[C_KI] = gains[i, 2]
        cost, _, _ = closed_loop_kernel(x0, p, cpi, kind, steps, substeps, q, quant, amp,
                                        half_period, empty)
        out[i] = cost if math.isfinite(cost) else DIVERGED_COST
    return out


#: Columns of :func:`batch_kernel`'s output: CF, diverged flag, then the ST_* statistics.
B_CF, B_DIVERGED = 0, 1
N_BATCH_OUT = 2 + N_STATS
#: SIMD width of every block of :func:`batch_kernel`: a compile-time constant, so that LLVM
#: knows the trip count and the row stride of each loop over lanes, proves the rows of an
#: array disjoint and vectorizes the plant's loops (AVX2: 4 float64 per instruction). With a
#: run-time width the plant loops needed more alias checks than LLVM allows and stayed
#: scalar; widths 8 and 12 do not vectorize, 16 does (docs/performance.md).
SIMD_LANES = 16
#: Rows per block by default (at most SIMD_LANES; fewer when a batch is small so that every
#: thread gets a block). A block always computes SIMD_LANES lanes, padded with its last row.
DEFAULT_LANES = SIMD_LANES
#: A block of at most this many rows runs them through the scalar kernel instead: a padded
#: SIMD block costs about as much as 3 scalar closed loops (benchmarks/bench_sim.py).
SCALAR_ROWS = 2


@cached_njit(error_model="numpy")
def closed_loop_block(x0s, ps, cps, kind, steps, substeps, q, quants, amp, half_period, start,
                      rows, out):
    """Rows start .. start + rows - 1 (rows <= SIMD_LANES) of (x0s, ps, cps) as one block of
    SIMD_LANES lanes; lanes past ``rows`` repeat the last row and are not written out.

    Every lane runs :func:`closed_loop_core`'s sequence (same plant, sensor and controller
    functions, lanes in the innermost dimension so each stage vectorizes) and gets the
    same CF, divergence and statistics; ``out[row]`` = (CF, diverged, ST_* ...). The rows
    share ``kind``, the horizon, the reference and ``substeps``; the control period is row
    ``start``'s. ``quants[row]`` says whether row ``row`` quantizes: a block whose rows
    differ computes both sensor and command paths and selects per lane.
    A diverged lane is frozen (its accumulators stop, its state is reset to x0 so that
    it computes harmless numbers) and the block stops when every lane has diverged. A
    non-finite controller output diverges a lane as it does the scalar loop.
    """
    n_cp = cps.shape[1]
    n_p = ps.shape[1]
    lanes = SIMD_LANES  # a constant: see SIMD_LANES
    x = np.empty((N_STATES, lanes))
    p = np.empty((n_p, lanes))
    cp = np.empty((n_cp, lanes))
    for lane in range(lanes):
        r = start + min(lane, rows - 1)
        for i in range(N_STATES):
            x[i, lane] = x0s[r, i]
        for i in range(n_p):
            p[i, lane] = ps[r, i]
        for i in range(n_cp):
            cp[i, lane] = cps[r, i]
    x0 = x.copy()
    quant_l = np.empty(lanes, dtype=np.bool_)
    for lane in range(lanes):
        quant_l[lane] = quants[start + min(lane, rows - 1)]
    quant = quant_l[0]
    mixed = False
    for lane in range(lanes):
        mixed = mixed or quant_l[lane] != quant
    st = np.zeros((2, N_STATE_COLS, lanes))
    theta = np.empty((2, lanes))
    theta_m = np.empty((2, lanes))
    ia = np.empty((2, lanes))
    raw = np.empty((3, 2, lanes))  # unquantized theta, theta_m, ia (mixed blocks)
    theta_d = np.empty((2, lanes))
    u = np.zeros((2, lanes))
    u_bus = np.zeros((2, lanes))
    diag = np.zeros((2, N_DIAG, lanes))
    work = np.empty((6, N_STATES, lanes))
    acc = np.zeros(lanes)
    s_u2 = np.zeros(lanes)
    s_du = np.zeros(lanes)
    s_sat = np.zeros(lanes)
    max_e1 = np.zeros(lanes)
    max_e2 = np.zeros(lanes)
    u_prev0 = np.zeros(lanes)
    u_prev1 = np.zeros(lanes)
    u_sat = np.empty(lanes)
    alive = np.ones(lanes, dtype=np.bool_)
    n_run = np.full(lanes, steps, dtype=np.int64)
    for lane in range(lanes):
        u_sat[lane] = cp[C_UMAX, lane] * (1.0 - 1e-12)
    ts = cp[C_TS, 0]
    n_alive = lanes
    for k in range(steps + 1):
        t = k * ts
        td0 = trajectory(t, amp[0], half_period)
        td1 = trajectory(t, amp[1], half_period)
        for lane in range(lanes):
            theta_d[0, lane] = td0
            theta_d[1, lane] = td1
        measure_lanes(x, q, quant, theta, theta_m, ia, lanes)
        if mixed:
            measure_lanes(x, q, not quant, raw[0], raw[1], raw[2], lanes)
            for j in range(2):
                for lane in range(lanes):
                    keep = quant_l[lane] == quant
                    theta[j, lane] = theta[j, lane] if keep else raw[0, j, lane]
                    theta_m[j, lane] = theta_m[j, lane] if keep else raw[1, j, lane]
                    ia[j, lane] = ia[j, lane] if keep else raw[2, j, lane]
        controller_step_lanes(kind, st, theta, theta_m, ia, theta_d, cp, u, diag, lanes)
        command_on_bus_lanes(u, q, quant, u_bus, lanes)
        if mixed:
            command_on_bus_lanes(u, q, not quant, raw[0], lanes)
            for j in range(2):
                for lane in range(lanes):
                    u_bus[j, lane] = u_bus[j, lane] if quant_l[lane] == quant else raw[0, j, lane]
        for lane in range(lanes):
            live = alive[lane]
            e1 = td0 - x[0, lane]
            e2 = td1 - x[1, lane]
            max_e1[lane] = max(max_e1[lane], abs(e1)) if live else max_e1[lane]
            max_e2[lane] = max(max_e2[lane], abs(e2)) if live else max_e2[lane]
        # a non-finite controller output is divergence (as in closed_loop_core)
        died = 0
        for lane in range(lanes):
            finite = (u[0, lane] - u[0, lane] == 0.0) & (u[1, lane] - u[1, lane] == 0.0) \
                & (diag[0, D_THETA_MD, lane] - diag[0, D_THETA_MD, lane] == 0.0) \
                & (diag[1, D_THETA_MD, lane] - diag[1, D_THETA_MD, lane] == 0.0)
            dies = alive[lane] & (not finite)
            n_run[lane] = k + 1 if dies else n_run[lane]
            died += dies
            alive[lane] = alive[lane] & finite
        n_alive -= died
        if k == steps or n_alive == 0:
            break
        for lane in range(lanes):
            live = alive[lane]
            e1 = td0 - x[0, lane]
            e2 = td1 - x[1, lane]
            ub0 = u_bus[0, lane]
            ub1 = u_bus[1, lane]
            acc[lane] = acc[lane] + ts * (e1 * e1 + e2 * e2) if live else acc[lane]
            s_u2[lane] = s_u2[lane] + (ub0 * ub0 + ub1 * ub1) if live else s_u2[lane]
            du = abs(ub0 - u_prev0[lane]) + abs(ub1 - u_prev1[lane])
            s_du[lane] = s_du[lane] + du if (live and k > 0) else s_du[lane]
            u_prev0[lane] = ub0
            u_prev1[lane] = ub1
            sat = (abs(ub0) >= u_sat[lane]) + (abs(ub1) >= u_sat[lane])
            s_sat[lane] = s_sat[lane] + sat if live else s_sat[lane]
        rk4_lanes(x, u_bus, t, ts, substeps, p, work, lanes)
        died = 0
        for lane in range(lanes):  # no inner loop and no branch: vectorizes
            ok = inside_envelope_lane(x, p, lane)
            dies = alive[lane] & (not ok)
            n_run[lane] = k + 1 if dies else n_run[lane]
            died += dies
            alive[lane] = alive[lane] & ok
        n_alive -= died
        if n_alive == 0:
            break
        if n_alive < lanes:  # a diverged lane restarts from x0 each period (harmless numbers)
            for i in range(N_STATES):
                for lane in range(lanes):
                    x[i, lane] = x[i, lane] if alive[lane] else x0[i, lane]
    total = steps * ts
    for lane in range(rows):
        row = start + lane
        n = n_run[lane] if not alive[lane] else steps
        cost = acc[lane] / total
        bad = (not alive[lane]) or not math.isfinite(cost)
        out[row, B_CF] = DIVERGED_COST if bad else cost
        out[row, B_DIVERGED] = 1.0 if bad else 0.0
        out[row, 2 + ST_MEAN_U2] = s_u2[lane] / n
        out[row, 2 + ST_MEAN_DU] = s_du[lane] / n
        out[row, 2 + ST_MAX_E1] = max_e1[lane]
        out[row, 2 + ST_MAX_E2] = max_e2[lane]
        out[row, 2 + ST_SAT] = s_sat[lane] / (2.0 * n)


@cached_njit(parallel=True, error_model="numpy")
def batch_kernel(x0s, ps, cps, kind, steps, substeps, q, quants, amp, half_period, block_start,
                 block_rows, bins):
    """(n, N_BATCH_OUT) for n independent closed loops (row i: x0s[i], ps[i], cps[i], RK4
    substeps[i], quantization quants[i]).

    Block b is rows block_start[b] .. + block_rows[b] - 1 (at most SIMD_LANES, one value of
    substeps), run as SIMD lanes (:func:`closed_loop_block`); a block of at most SCALAR_ROWS
    rows runs them through :func:`closed_loop_core`. Thread w runs the blocks bins[w, :]
    (-1: none), the bins in parallel (prange). Row i's result does not depend on the block
    it lands in, the block sizes, the bins or the number of threads.
    """
    n = cps.shape[0]
    out = np.empty((n, N_BATCH_OUT))
    for w in prange(bins.shape[0]):
        for m in range(bins.shape[1]):
            b = bins[w, m]
            if b < 0:
                continue
            start = block_start[b]
            rows = block_rows[b]
            if rows > SCALAR_ROWS:
                closed_loop_block(x0s, ps, cps, kind, steps, substeps[start], q, quants, amp,
                                  half_period, start, rows, out)
                continue
            empty = np.zeros((0, N_TRACE))
            for row in range(start, start + rows):
                stats = np.zeros(N_STATS)
                cost, _, diverged = closed_loop_core(x0s[row], ps[row], cps[row], kind, steps,
                                                     substeps[row], q, quants[row], amp,
                                                     half_period, empty, stats)
                bad = diverged or not math.isfinite(cost)
                out[row, B_CF] = DIVERGED_COST if bad else cost
                out[row, B_DIVERGED] = 1.0 if bad else 0.0
                for i in range(N_STATS):
                    out[row, 2 + i] = stats[i]
    return out


def block_lanes(n: int, lanes: int | None = None, threads: int | None = None) -> int:
    """Rows per block for n rows: ``lanes`` if given (1 .. SIMD_LANES), else at most
    DEFAULT_LANES and few enough that every thread gets a block (20 PSO particles on 2
    threads: 2 blocks of 10)."""
    if lanes is not None:
        if not 1 <= lanes <= SIMD_LANES:
            raise ValueError(f"lanes must be in [1, {SIMD_LANES}], got {lanes}")
        return int(lanes)
    import numba

    threads = threads or numba.get_num_threads()
    return max(1, min(DEFAULT_LANES, -(-n // max(1, threads))))


#: Relative cost of a block in :func:`plan_blocks`: CONTROL_COST + substeps per period (the
#: controller, sensors and bookkeeping weigh about one RK4 substep: bench_sim.py --split, afc
#: 162 / 244 / 411 ns per period and lane at 1 / 2 / 4 substeps); a scalar row costs
#: SCALAR_COST of a SIMD block.
CONTROL_COST = 1.0
SCALAR_COST = 0.3


def plan_blocks(substeps: np.ndarray, lanes: int | None = None, threads: int | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blocks and bins for :func:`batch_kernel` over rows whose ``substeps`` (n,) are sorted
    (equal values contiguous): each run of equal substeps is cut into blocks of
    :func:`block_lanes` rows, and the blocks are dealt to one bin per thread, the costliest
    first, each to the bin with the least work so far (longest processing time first).
    Returns (block_start, block_rows, bins (threads, m), -1 padded)."""
    import numba

    threads = int(threads or numba.get_num_threads())
    n = len(substeps)
    starts: list[int] = []
    sizes: list[int] = []
    cost: list[float] = []
    i = 0
    while i < n:
        j = i
        while j < n and substeps[j] == substeps[i]:
            j += 1
        per = block_lanes(j - i, lanes, threads)
        for s0 in range(i, j, per):
            rows = min(per, j - s0)
            starts.append(s0)
            sizes.append(rows)
            c = CONTROL_COST + float(substeps[i])
            cost.append(c if rows > SCALAR_ROWS else c * SCALAR_COST * rows)
        i = j
    load = [0.0] * threads
    members: list[list[int]] = [[] for _ in range(threads)]
    for b in sorted(range(len(starts)), key=lambda b: (-cost[b], b)):
        w = min(range(threads), key=lambda w: (load[w], w))
        members[w].append(b)
        load[w] += cost[b]
    width = max(1, max(len(m) for m in members))
    bins = np.full((threads, width), -1, dtype=np.int64)
    for w, m in enumerate(members):
        bins[w, :len(m)] = sorted(m)
    return np.array(starts, dtype=np.int64), np.array(sizes, dtype=np.int64), bins


def evaluate_batch(x0s: np.ndarray, ps: np.ndarray, cps: np.ndarray, kind: int, steps: int,
                   substeps: int | np.ndarray, q: np.ndarray, quant: bool | np.ndarray,
                   amp: np.ndarray, half_period: float, lanes: int | None = None) -> np.ndarray:
    """:func:`batch_kernel` of the rows (x0s, ps, cps); ``substeps`` and ``quant`` are one
    value for every row or one per row (the rows are grouped by substeps for the blocks, and
    by quantization within, and the results returned in the input's order)."""
    cps = np.ascontiguousarray(np.atleast_2d(cps), dtype=np.float64)
    n = cps.shape[0]
    sub = np.broadcast_to(np.asarray(substeps, dtype=np.int64), (n,))
    qnt = np.broadcast_to(np.asarray(quant, dtype=np.bool_), (n,))
    order = np.lexsort((qnt, sub))  # by substeps (blocks), then quantization (fewer mixed blocks)
    sub_s = np.ascontiguousarray(sub[order])
    block_start, block_rows, bins = plan_blocks(sub_s, lanes)
    raw = batch_kernel(np.ascontiguousarray(np.asarray(x0s, dtype=np.float64)[order]),
                       np.ascontiguousarray(np.asarray(ps, dtype=np.float64)[order]),
                       np.ascontiguousarray(cps[order]), kind, steps, sub_s, q,
                       np.ascontiguousarray(qnt[order]), amp, half_period, block_start,
                       block_rows, bins)
    out = np.empty_like(raw)
    out[order] = raw
    return out


@dataclass(frozen=True)
class Trace:
    """A closed-loop run sampled at the control period (columns: :data:`TRACE_COLUMNS`)."""

    data: np.ndarray  # (n, N_TRACE)
    cost: float  # CF of docs/model.md §5
    diverged: bool
    config: Config

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, TRACE_COLUMNS.index(name)]

    def pair(self, stem: str) -> np.ndarray:
        """Columns stem1, stem2 as an (n, 2) array."""
        return np.stack([self[f"{stem}1"], self[f"{stem}2"]], axis=1)


class KernelArgs(NamedTuple):
    """The closed-loop kernels' common arguments, in their positional order
    (``closed_loop_kernel(*kernel_args(cfg), trace)``)."""

    x0: np.ndarray  # (N_STATES,) initial plant state
    p: np.ndarray  # packed plant parameters (plant_emulator.params.pack_plant)
    cp: np.ndarray  # packed controller parameters (pack_controller)
    kind: int  # controller kind code (fjr_rt.kinds)
    steps: int  # control periods
    substeps: int  # RK4 steps per control period
    q: np.ndarray  # quantization table (plant_emulator.sensors.quantization_table)
    quant: bool  # quantize sensors and commands
    amp: np.ndarray  # (2,) trajectory amplitudes, rad
    half_period: float  # trajectory half period, s


def kernel_args(cfg: Config) -> KernelArgs:
    """The arguments the closed-loop kernels take, from ``cfg``."""
    sim = cfg.simulation
    return KernelArgs(
        cfg.plant.x0(), pack_plant(cfg.plant), pack_controller(cfg),
        kind_code(cfg.controller.kind), n_steps(cfg), sim.substeps,
        quantization_table(), sim.quantize, np.array(sim.trajectory.amplitude, dtype=float),
        sim.trajectory.half_period,
    )


def simulate(cfg: Config) -> Trace:
    """Run the closed loop of ``cfg`` and return the recorded trace."""
    ka = kernel_args(cfg)
    trace = np.full((ka.steps + 1, N_TRACE), np.nan)
    cost, done, diverged = closed_loop_kernel(*ka, trace)
    rows = done + 1 if not diverged else done
    return Trace(trace[:rows], float(cost), bool(diverged), cfg)


def cost_of_gains(cfg: Config, gains: np.ndarray, lanes: int | None = None) -> np.ndarray:
    """CF for each (kp, kd, ki) row of ``gains`` (n, 3), all cores, SIMD lanes (:func:`batch_kernel`);
    diverged runs cost DIVERGED_COST. Row i equals ``closed_loop_kernel`` of those gains."""
    ka = kernel_args(cfg)
    g = np.atleast_2d(np.asarray(gains, dtype=np.float64))
    n = g.shape[0]
    cps = np.tile(ka.cp, (n, 1))
    cps[:, C_KP], cps[:, C_KD], cps[:, C_KI] = g[:, 0], g[:, 1], g[:, 2]
    out = evaluate_batch(np.tile(ka.x0, (n, 1)), np.tile(ka.p, (n, 1)), cps, ka.kind, ka.steps,
                         ka.substeps, ka.q, ka.quant, ka.amp, ka.half_period, lanes)
    return out[:, B_CF].copy()


def cost_of_gains_scalar(cfg: Config, gains: np.ndarray) -> np.ndarray:
    """:func:`cost_of_gains` through the scalar kernel, one closed loop per thread (the baseline
    of benchmarks/bench_sim.py)."""
    g = np.ascontiguousarray(np.atleast_2d(gains), dtype=np.float64)
    return cost_batch_kernel(g, *kernel_args(cfg))


def initial_controller_state() -> np.ndarray:
    return initial_state()


def summarize_trace(trace: Trace):
    """:class:`fjr_rt.metrics.Summary` of a simulated trace."""
    from .metrics import summarize

    return summarize(trace["t"], trace.pair("E"), trace.pair("u"), trace.cost,
                     trace.config.controller.u_max, trace.diverged)


def write_trace(trace: Trace, path) -> None:
    """Write the trace as CSV (header = column names) or NPZ, by the file suffix."""
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        np.savez_compressed(path, columns=np.array(TRACE_COLUMNS), data=trace.data, cost=trace.cost)
    else:
        np.savetxt(path, trace.data, delimiter=",", header=",".join(TRACE_COLUMNS), comments="",
                   fmt="%.10g")
