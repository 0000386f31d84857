"""The SIMD batch kernel computes what the scalar kernel computes (issue #15).

For every controller kind in the registry, 200 random candidates (controller parameters
scaled by random factors around the case-2 config, a mix of converging, saturating and
diverging loops) on random plants (Monte-Carlo draws, one per row, so every lane has its
own plant) are run both through :func:`fjr_rt.sim.batch_kernel` (lanes of several widths)
and one by one through the scalar :func:`fjr_rt.sim.closed_loop_core` that the real-time
controller shares. CF, divergence, max |E| and the effort statistics must agree within
1e-9 relative (they are in fact bit-identical: no fast-math, the same functions).
A short horizon (2 s) keeps the file fast; the kernels do not depend on the horizon.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fjr_rt.batch import METRICS, PARAMETERS, draw_factors, perturbed_plant
from fjr_rt.config import load_config
from fjr_rt.controller import C_DELAY, C_KI, C_KP, CONTROLLER_KINDS
from fjr_rt.sim import (
    B_CF, B_DIVERGED, DIVERGED_COST, N_STATS, N_TRACE, closed_loop_core, evaluate_batch,
    kernel_args, pack_controller,
)
from plant_emulator.params import (
    P_ENV_THETA, P_PULSE_AMP, P_PULSE_DELAY, P_PULSE_PERIOD, P_PULSE_WIDTH, pack_plant,
)

N = 200


def _config(kind: str):
    cfg = load_config(case=2)
    c = dataclasses.replace(cfg.controller, kind=kind)
    sim = dataclasses.replace(cfg.simulation, duration=2.0)
    return dataclasses.replace(cfg, controller=c, simulation=sim)


def _rows(cfg, seed: int):
    rng = np.random.default_rng(seed)
    cps = np.tile(pack_controller(cfg), (N, 1))
    for idx, _path in PARAMETERS.values():
        cps[:, idx] *= rng.uniform(0.1, 6.0, N)
        if cps[0, idx] == 0.0:  # an option off by default (slew limit, leak, box ...): on for some
            on = rng.random(N) < 0.5
            cps[on, idx] = rng.uniform(0.05, 20.0, int(on.sum()))
    cps[rng.random(N) < 0.3, C_DELAY] = 1.0  # one period of command latency on some rows
    unstable = rng.random(N) < 0.3  # positive feedback on the outer loop
    cps[unstable, C_KP] *= -30.0
    cps[unstable, C_KI] *= -30.0
    plants = [perturbed_plant(cfg.plant, f) for f in draw_factors(N, seed, spread=0.3)]
    ps = np.stack([pack_plant(pl) for pl in plants])
    x0s = np.stack([pl.x0() for pl in plants])
    # a tight link-angle envelope on some rows: they leave it at a random time (divergence path)
    tight = rng.random(N) < 0.3
    ps[tight, P_ENV_THETA] = rng.uniform(0.01, 0.5, int(tight.sum()))
    return x0s, ps, cps


def _scalar(args, x0s, ps, cps, substeps=None, quant=None):
    """The scalar kernel row by row; ``substeps`` / ``quant`` per row (default: ``args``')."""
    _x0, _p, _cp, kind, steps, sub, q, qnt, amp, hp = args
    n = len(cps)
    substeps = np.full(n, sub) if substeps is None else substeps
    quant = np.full(n, qnt) if quant is None else quant
    out = np.empty((n, 2 + N_STATS))
    empty = np.zeros((0, N_TRACE))
    for i in range(n):
        stats = np.zeros(N_STATS)
        cost, _, diverged = closed_loop_core(x0s[i], ps[i], cps[i], kind, steps, int(substeps[i]), q,
                                             bool(quant[i]), amp, hp, empty, stats)
        bad = diverged or not np.isfinite(cost)
        out[i, B_CF] = DIVERGED_COST if bad else cost
        out[i, B_DIVERGED] = float(bad)
        out[i, 2:] = stats
    return out


@pytest.mark.parametrize("kind", sorted(CONTROLLER_KINDS))
def test_batch_kernel_agrees_with_scalar_kernel(kind):
    cfg = _config(kind)
    args = kernel_args(cfg)
    _x0, _p, _cp, k, steps, substeps, q, quant, amp, hp = args
    x0s, ps, cps = _rows(cfg, seed=CONTROLLER_KINDS[kind] + 11)
    ref = _scalar(args, x0s, ps, cps)
    n_div = int(ref[:, B_DIVERGED].sum())
    # the sample must exercise both converging and diverging lanes
    assert 0 < n_div < N, f"{kind}: {n_div}/{N} diverged: widen or narrow the sample"
    for lanes in (1, 7, 16):
        got = evaluate_batch(x0s, ps, cps, k, steps, substeps, q, quant, amp, hp, lanes=lanes)
        assert got.shape == ref.shape
        np.testing.assert_array_equal(got[:, B_DIVERGED], ref[:, B_DIVERGED])
        scale = np.maximum(np.abs(ref), 1e-300)
        rel = np.abs(got - ref) / scale
        worst = np.unravel_index(np.argmax(rel), rel.shape)
        assert rel.max() <= 1e-9, (kind, lanes, worst, got[worst], ref[worst])


def test_batch_metrics_columns_follow_the_scalar_layout():
    # evaluate_rows (tuner, fjr-compare, Monte Carlo) is the batch kernel with METRICS columns
    from fjr_rt.batch import evaluate_rows, sequential_metrics

    cfg = _config("afc")
    got = evaluate_rows(cfg, pack_controller(cfg)[None, :])[0]
    ref = sequential_metrics(cfg)
    assert len(got) == len(METRICS)
    np.testing.assert_array_equal(got, ref)


def test_rows_of_mixed_structure_share_one_batch():
    # per-row quantization and substeps (the robust cost's scenarios in one call): every row
    # equals the scalar kernel with its own settings, whatever block or bin it lands in
    cfg = _config("afc")
    args = kernel_args(cfg)
    _x0, _p, _cp, k, steps, _sub, q, _quant, amp, hp = args
    x0s, ps, cps = _rows(cfg, seed=5)
    rng = np.random.default_rng(6)
    quant = rng.random(N) < 0.5
    substeps = rng.choice([1, 2, 4], N)
    ref = _scalar(args, x0s, ps, cps, substeps, quant)
    assert 0 < ref[:, B_DIVERGED].sum() < N
    for lanes in (None, 7, 16):
        got = evaluate_batch(x0s, ps, cps, k, steps, substeps, q, quant, amp, hp, lanes=lanes)
        np.testing.assert_array_equal(got, ref)


def test_plan_blocks_keeps_substeps_apart_and_balances_the_bins():
    from fjr_rt.sim import plan_blocks

    sub = np.array([2] * 80 + [4] * 80)
    start, rows, bins = plan_blocks(sub, threads=2)
    assert rows.sum() == 160 and (rows == 16).all()
    for s0, r in zip(start, rows):
        assert len(set(sub[s0:s0 + r])) == 1  # a block never mixes substeps
    used = sorted(b for b in bins.ravel() if b >= 0)
    assert used == list(range(len(start)))  # every block in exactly one bin
    # 5 blocks of each: an even split is impossible; longest-first keeps the two bins within
    # one 4-substep block's cost of each other
    from fjr_rt.sim import CONTROL_COST

    load = [sum(CONTROL_COST + sub[start[b]] for b in w if b >= 0) for w in bins]
    assert abs(load[0] - load[1]) <= CONTROL_COST + 4


def test_voltage_pulse_shared_or_per_lane():
    # the drive computes one pulse for a block whose lanes share it (vectorized) and one per
    # lane otherwise: rows 0-99 share a pulse, rows 100-199 each have their own
    cfg = _config("afc")
    args = kernel_args(cfg)
    x0s, ps, cps = _rows(cfg, seed=9)
    rng = np.random.default_rng(10)
    ps[:100, P_PULSE_AMP], ps[:100, P_PULSE_DELAY] = 4.0, 0.3
    ps[:100, P_PULSE_PERIOD], ps[:100, P_PULSE_WIDTH] = 0.5, 0.3
    ps[100:, P_PULSE_AMP] = rng.choice([0.0, -6.0, 3.0], 100)
    ps[100:, P_PULSE_DELAY] = rng.uniform(0.0, 1.0, 100)
    ps[100:, P_PULSE_PERIOD] = rng.uniform(0.1, 1.0, 100)
    ps[100:, P_PULSE_WIDTH] = rng.uniform(0.0, 1.0, 100)
    ref = _scalar(args, x0s, ps, cps)
    _x0, _p, _cp, k, steps, substeps, q, quant, amp, hp = args
    for lanes in (7, 16):
        got = evaluate_batch(x0s, ps, cps, k, steps, substeps, q, quant, amp, hp, lanes=lanes)
        np.testing.assert_array_equal(got, ref)
    # and the pulse matters: without it the costs differ
    ps[:, P_PULSE_AMP] = 0.0
    assert not np.array_equal(_scalar(args, x0s, ps, cps)[:, B_CF], ref[:, B_CF])
