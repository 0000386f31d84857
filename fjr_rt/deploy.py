"""Deployability checks of a configuration overlay (ours): the targets of the README's
"Deployable configuration" section, computed with the offline closed loop.

    python -m fjr_rt.deploy configs/recommended.yaml [--json FILE]

Nominal run = case-2 settings (nominal plant, quantized, 2 substeps, 20 s) with the overlay.
Every figure comes from the same compiled closed loop as fjr-sim.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from collections.abc import Sequence

import numpy as np

from .batch import draw_factors, montecarlo, perturbed_plant
from .config import Config, load_config
from .sim import simulate

#: the targets (README, "Deployable configuration")
TARGETS = {
    "cf": 0.01,  # rad^2, nominal
    "max_e_after_2s": 0.05,  # rad
    "saturation": 0.02,  # fraction of samples per motor
    "tv": 1000.0,  # V/s per motor
    "gain_ratio": 1.5,  # max CF / nominal over the gain draws
    "structure_change": 0.10,  # |CF / nominal - 1| for quantize off, substeps 4
    "mc_max_e": 0.5,  # rad, on every Monte-Carlo plant
    "case3_ratio": 2.0,  # case-3 CF / nominal
}

#: controller parameters perturbed by the gain draws (every gain of the controller)
GAIN_FIELDS = ("kp", "kd", "ki", "gamma1", "derivative_cutoff_hz", "inner_derivative_cutoff_hz",
               "leakage", "theta_box", "slew_rate", "inner_kp", "inner_kd", "fbl_alpha")


def run_metrics(cfg: Config) -> dict:
    """CF, max |E| after 2 s, saturation and voltage total variation per motor of one run."""
    tr = simulate(cfg)
    t, e, u = tr["t"], tr.pair("E"), tr.pair("u")
    umax = cfg.controller.u_max * (1 - 1e-12)
    dur = t[-1] - t[0] if len(t) > 1 else 1.0
    late = t >= 2.0
    return {
        "cf": tr.cost, "diverged": tr.diverged,
        "max_e": float(np.abs(e).max()),
        "max_e_after_2s": float(np.abs(e[late]).max()) if late.any() else float("nan"),
        "saturation": [float(v) for v in (np.abs(u[:-1]) >= umax).mean(axis=0)],
        "tv": [float(v) for v in np.abs(np.diff(u[:-1], axis=0)).sum(axis=0) / dur],
    }


def perturb_gains(cfg: Config, factors: dict) -> Config:
    """``cfg`` with each named controller gain multiplied by its factor."""
    c = cfg.controller
    g = dataclasses.replace(c.gains, **{k: getattr(c.gains, k) * f for k, f in factors.items()
                                        if k in ("kp", "kd", "ki")})
    other = {k: getattr(c, k) * f for k, f in factors.items() if k not in ("kp", "kd", "ki")}
    return dataclasses.replace(cfg, controller=dataclasses.replace(c, gains=g, **other))


def _sim(cfg: Config, **kw) -> Config:
    return dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, **kw))


def gain_draws(cfg: Config, draws: int, spread: float, seed: int) -> np.ndarray:
    """CF of ``draws`` runs with every nonzero gain scaled by U[1 - spread, 1 + spread)."""
    rng = np.random.default_rng(seed)
    fields = [f for f in GAIN_FIELDS if _value(cfg, f) != 0.0]
    out = []
    for _ in range(draws):
        f = dict(zip(fields, rng.uniform(1 - spread, 1 + spread, len(fields))))
        out.append(simulate(perturb_gains(cfg, f)).cost)
    return np.array(out)


def _value(cfg: Config, name: str) -> float:
    c = cfg.controller
    return float(getattr(c.gains, name) if name in ("kp", "kd", "ki") else getattr(c, name))


def check(overlays: Sequence[str | Path], gain_draw_count: int = 50, gain_spread: float = 0.05,
          mc_draws: int = 100, seed: int = 2024) -> dict:
    """Every figure of the targets for the overlay(s) on top of case 2 (and case 3)."""
    cfg = load_config(*overlays, case=2)
    nom = run_metrics(cfg)
    cf0 = nom["cf"]
    gains = gain_draws(cfg, gain_draw_count, gain_spread, seed)
    unq = simulate(_sim(cfg, quantize=False)).cost
    sub4 = simulate(_sim(cfg, substeps=4)).cost
    delay = simulate(_sim(cfg, command_delay=1)).cost
    factors = draw_factors(mc_draws, seed, 0.2)
    mc = montecarlo(cfg, factors)
    late = []
    for f in factors:  # every plant again, traced, for max |E| after 2 s
        tr = simulate(dataclasses.replace(cfg, plant=perturbed_plant(cfg.plant, f)))
        late.append(float(np.abs(tr.pair("E")[tr["t"] >= 2.0]).max()) if len(tr.data) > 2001 else float("inf"))
    c3 = run_metrics(load_config(*overlays, case=3))
    res = {
        "nominal": nom,
        "gain_draws": {"draws": gain_draw_count, "spread": gain_spread, "seed": seed,
                       "max_ratio": float(gains.max() / cf0), "median_ratio": float(np.median(gains) / cf0)},
        "quantize_off_change": float(unq / cf0 - 1), "substeps4_change": float(sub4 / cf0 - 1),
        "latency1_change": float(delay / cf0 - 1),
        "montecarlo": {"draws": mc_draws, "seed": seed, "spread": 0.2,
                       "max_e_worst": float(mc.max_error.max()), "diverged": int(mc.diverged.sum()),
                       "max_e_after_2s_worst": float(max(late)),
                       "n_above_target": int((mc.max_error > TARGETS["mc_max_e"]).sum()),
                       "cf_median": float(np.median(mc.cf)), "cf_worst": float(mc.cf.max())},
        "case3": c3, "case3_ratio": float(c3["cf"] / cf0),
    }
    res["targets"] = verdicts(res)
    return res


def verdicts(r: dict) -> dict:
    n, t = r["nominal"], TARGETS
    return {
        "cf": n["cf"] <= t["cf"],
        "max_e_after_2s": n["max_e_after_2s"] <= t["max_e_after_2s"],
        "saturation": max(n["saturation"]) <= t["saturation"],
        "tv": max(n["tv"]) <= t["tv"],
        "gain_draws": r["gain_draws"]["max_ratio"] <= t["gain_ratio"],
        "quantize_off": abs(r["quantize_off_change"]) <= t["structure_change"],
        "substeps4": abs(r["substeps4_change"]) <= t["structure_change"],
        "montecarlo": r["montecarlo"]["max_e_worst"] <= t["mc_max_e"] and r["montecarlo"]["diverged"] == 0,
        "case3": r["case3_ratio"] <= t["case3_ratio"],
    }


def report(r: dict) -> str:
    n, ok = r["nominal"], r["targets"]
    mark = lambda k: "met" if ok[k] else "NOT met"  # noqa: E731
    g, mc = r["gain_draws"], r["montecarlo"]
    return "\n".join([
        f"nominal CF {n['cf']!r} rad^2 (target <= 0.01: {mark('cf')})",
        f"max |E| for t >= 2 s {n['max_e_after_2s']:.5f} rad (<= 0.05: {mark('max_e_after_2s')}); "
        f"max |E| overall {n['max_e']:.4f} rad",
        f"saturation per motor {100 * n['saturation'][0]:.2f} / {100 * n['saturation'][1]:.2f} % "
        f"(<= 2 %: {mark('saturation')})",
        f"voltage total variation per motor {n['tv'][0]:.0f} / {n['tv'][1]:.0f} V/s (<= 1000: {mark('tv')})",
        f"{g['draws']} draws of +-{100 * g['spread']:g} % on every gain: max CF / nominal {g['max_ratio']:.3f}, "
        f"median {g['median_ratio']:.3f} (<= 1.5: {mark('gain_draws')})",
        f"quantize off: CF {100 * r['quantize_off_change']:+.2f} % ({mark('quantize_off')}); substeps 4: "
        f"{100 * r['substeps4_change']:+.2f} % ({mark('substeps4')}); one period of latency: "
        f"{100 * r['latency1_change']:+.2f} % (no target)",
        f"Monte Carlo {mc['draws']} plants +-20 %: worst max |E| {mc['max_e_worst']:.4f} rad, "
        f"({mc['n_above_target']} above 0.5 rad), worst max |E| for t >= 2 s {mc['max_e_after_2s_worst']:.4f} rad, "
        f"{mc['diverged']} diverged, CF median {mc['cf_median']:.5f} worst {mc['cf_worst']:.5f} "
        f"(<= 0.5 rad on all: {mark('montecarlo')})",
        f"case 3: CF {r['case3']['cf']:.6f} = {r['case3_ratio']:.3f} x nominal (<= 2: {mark('case3')})",
    ])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fjr_rt.deploy", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="+", help="overlay file(s) on top of case 2")
    ap.add_argument("--json", help="also write every figure to this JSON file")
    args = ap.parse_args(argv)
    r = check(args.config)
    print(report(r))
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1) + "\n")
    return 0 if all(r["targets"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
