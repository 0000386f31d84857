"""Case 4 and beyond: fair tuning of the comparison controllers, comparison on cases 1-3,
Monte-Carlo robustness over plant parameters (``fjr-compare``; docs/compare.md).

* :func:`tune_controller` — the same PSO (paper constants, :func:`fjr_rt.tuning.minimize_pso`),
  budget, seed and cost for every controller, on the nominal plant; :func:`write_gains`
  stores the result as a config overlay ``configs/gains/<controller>_<cost>.yaml``.
* :func:`run_comparison` — every entry (controller + gains file) on cases 1-3: max |E| per
  joint, CF, effort cost, max |u|, saturation, chattering, case-3 degradation; one markdown
  table, one JSON file, one figure set.
* :func:`run_montecarlo` — every entry on the same ``draws`` random plants (common random
  numbers): distribution of CF and max |E| (box plot) and the fraction of unstable runs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import yaml

from .batch import (
    COSTS, M_CF, M_DIVERGED, M_MAX_E1, M_MAX_E2, M_MEAN_DU, M_MEAN_U2, M_SAT, MC_PARAMETERS, PARAMETERS,
    cost_of_params, draw_factors, effort_cost, factor_columns, montecarlo,
    params_of, sequential_metrics, weights_from, with_params,
)
from .config import (
    CONFIG_DIR, Config, ConfigError, bounds_pair, build, choices, deep_merge, fail, limits, load_config,
    read_yaml,
)
from .kinds import KIND_NAMES, reported_parameters

from .robust import RobustObjective, RobustSettings

#: tuning costs of fjr-compare: batch's cf / effort, and the robust ensemble cost (fjr_rt.robust)
COMPARE_COSTS = COSTS + ("robust",)

REPO = CONFIG_DIR.parent
DEFAULT_CONFIG = CONFIG_DIR / "compare.yaml"


# ---- settings -------------------------------------------------------------------------
@dataclass(frozen=True)
class ControllerSpec:
    name: str
    kind: str
    bounds: dict[str, tuple[float, float]]
    base: Path | None = None  # overlay with the controller's fixed settings (e.g. afc_ff's filters)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.bounds)


@dataclass(frozen=True)
class MonteCarloSettings:
    draws: int = 100
    seed: int = 2024
    spread: float = 0.2
    parameters: tuple[str, ...] = MC_PARAMETERS
    disturbances: bool = False
    lost_tracking_rad: float = 1.0  # a stable run with max |E| above this has lost the reference


@dataclass(frozen=True)
class CompareSettings:
    controllers: dict[str, ControllerSpec]
    costs: tuple[str, ...] = COSTS
    weights: tuple[float, float] = (1.0e-4, 1.0e-2)
    robust: RobustSettings = field(default_factory=RobustSettings)
    particles: int = 20
    iterations: int = 100
    seed: int = 1
    gains_dir: Path = CONFIG_DIR / "gains"
    case1_gains: str = "case"
    paper_reference: bool = True
    out: Path = REPO / "runs" / "compare"
    montecarlo: MonteCarloSettings = field(default_factory=MonteCarloSettings)


# ---- strict validation (fjr_rt.validate; ranges documented in configs/compare.yaml) ------
@dataclass(frozen=True)
class CostWeights:
    w_u2: float = 1.0e-4  # rad^2 per V^2
    w_du: float = 1.0e-2  # rad^2 per V


@dataclass(frozen=True)
class PSOBudget:
    particles: int = 20
    iterations: int = 100
    seed: int = 1


@dataclass(frozen=True)
class CompareSection:
    """The ``compare:`` section as written in configs/compare.yaml."""

    costs: tuple[str, ...] = COSTS
    weights: CostWeights = field(default_factory=CostWeights)
    pso: PSOBudget = field(default_factory=PSOBudget)
    gains_dir: str = "configs/gains"
    controllers: dict[str, Any] = field(default_factory=dict)
    case1_gains: str = "case"
    paper_reference: bool = True
    out: str = "runs/compare"
    montecarlo: MonteCarloSettings = field(default_factory=MonteCarloSettings)
    robust: RobustSettings = field(default_factory=RobustSettings)


@dataclass(frozen=True)
class ControllerEntry:
    kind: str = ""
    bounds: dict[str, Any] = field(default_factory=dict)
    base: str = ""  # overlay with the controller's fixed settings ("" = none)


limits(CostWeights, w_u2="[0, 1e3]", w_du="[0, 1e3]")
limits(PSOBudget, particles="[1, 1000]", iterations="[1, 1e5]", seed="[0, 1e18]")
limits(MonteCarloSettings, draws="[1, 1e5]", seed="[0, 1e18]", spread="[0, 1)", lost_tracking_rad="(0, 1e3]")
choices(CompareSection, costs=COMPARE_COSTS, case1_gains=("case", "tuned"))
choices(ControllerEntry, kind=KIND_NAMES)
#: range of each end of a tuned parameter's search box
PARAMETER_BOX_RANGE = "[0, 1e6]"


def _path(value: str, path: str) -> Path:
    if not value:
        fail(path, "expected a path, got an empty string")
    p = Path(value)
    return p if p.is_absolute() else REPO / p


def parse_settings(data: Mapping) -> CompareSettings:
    """Strictly validate a ``compare:`` mapping (see configs/compare.yaml)."""
    sec = build(CompareSection, data, "compare")
    controllers = {}
    for name, spec in sec.controllers.items():
        path = f"compare.controllers.{name}"
        if not isinstance(spec, Mapping):
            fail(path, f"expected a mapping, got {type(spec).__name__}")
        entry = build(ControllerEntry, {"kind": name, **spec}, path)
        bounds = {}
        for pname, b in entry.bounds.items():
            if pname not in PARAMETERS:
                fail(f"{path}.bounds.{pname}", f"unknown parameter (expected one of: {', '.join(PARAMETERS)})")
            bounds[pname] = bounds_pair(b, f"{path}.bounds.{pname}", PARAMETER_BOX_RANGE)
        if not bounds:
            fail(f"{path}.bounds", "at least one parameter to tune")
        base = _path(entry.base, f"{path}.base") if entry.base else None
        controllers[name] = ControllerSpec(name, entry.kind, bounds, base)
    if not controllers:
        fail("compare.controllers", "at least one controller")
    mc = sec.montecarlo
    factor_columns(mc.parameters)  # validates the names
    return CompareSettings(
        controllers=controllers,
        costs=sec.costs,
        robust=sec.robust,
        weights=weights_from({"w_u2": sec.weights.w_u2, "w_du": sec.weights.w_du}),
        particles=sec.pso.particles,
        iterations=sec.pso.iterations,
        seed=sec.pso.seed,
        gains_dir=_path(sec.gains_dir, "compare.gains_dir"),
        case1_gains=sec.case1_gains,
        paper_reference=sec.paper_reference,
        out=_path(sec.out, "compare.out"),
        montecarlo=mc,
    )


def load_settings(*paths: str | Path | None) -> CompareSettings:
    """configs/compare.yaml overlaid by each path (their ``compare:`` sections)."""
    merged: dict = {}
    for p in (DEFAULT_CONFIG, *[q for q in paths if q]):
        data = read_yaml(p)
        extra = sorted(set(data) - {"compare"})
        if extra:
            raise ConfigError(f"{p}: {extra[0]}: unknown section (fjr-compare reads only compare:)")
        merged = deep_merge(merged, data.get("compare") or {})
    return parse_settings(merged)


def base_config(kind: str, case: int = 2, duration: float | None = None,
                base: Path | None = None) -> Config:
    """The case's configuration (overlaid by ``base``) with controller ``kind`` (and an optional
    shorter horizon)."""
    cfg = load_config(base, case=case)
    cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, kind=kind))
    if duration is not None:
        cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, duration=duration))
    return cfg


# ---- tuning ---------------------------------------------------------------------------
@dataclass(frozen=True)
class TuneOutcome:
    controller: str
    kind: str
    cost: str
    params: dict[str, float]
    fun: float
    metrics: dict[str, float]
    nfev: int
    seconds: float
    history: list[float]


def tune_controller(spec: ControllerSpec, cost: str, settings: CompareSettings,
                    duration: float | None = None,
                    progress: Callable[[str], None] | None = None) -> TuneOutcome:
    """PSO over ``spec.bounds`` minimizing ``cost`` on the nominal plant (case-2 conditions)."""
    from .tuning import minimize_pso

    cfg = base_config(spec.kind, 2, duration, spec.base)
    names = spec.names
    bounds = [spec.bounds[n] for n in names]
    weights = settings.weights

    fun: Callable[[Any], Any]
    if cost == "robust":  # seeded ensembles: call c of this run uses ensemble c of the PSO seed
        fun = RobustObjective(cfg, names, settings.robust, seed=settings.seed)
    else:
        def fun(X):
            return cost_of_params(cfg, names, X, cost, weights)

    def callback(res):
        if progress and (res.nit % 10 == 0):
            progress(f"    {spec.name}/{cost}: iter {res.nit:3d}  best {res.fun:.6g}  x "
                     + " ".join(f"{n}={v:.4g}" for n, v in zip(names, res.x)))

    t0 = time.perf_counter()
    res = minimize_pso(fun, bounds, n_particles=settings.particles, iter_max=settings.iterations,
                       rng=settings.seed, callback=callback)
    seconds = time.perf_counter() - t0
    best = with_params(cfg, names, res.x)
    m = sequential_metrics(best)
    metrics = _metric_dict(m, weights)
    return TuneOutcome(spec.name, spec.kind, cost, dict(zip(names, map(float, res.x))), float(res.fun),
                       metrics, int(res.nfev), seconds, [float(v) for v in res.history_fun])


def _metric_dict(m: np.ndarray, weights) -> dict[str, float]:
    return {
        "cf": float(m[M_CF]),
        "effort_cost": float(effort_cost(m, weights)[0]),
        "mean_u2": float(m[M_MEAN_U2]),
        "mean_du": float(m[M_MEAN_DU]),
        "max_e1": float(m[M_MAX_E1]),
        "max_e2": float(m[M_MAX_E2]),
        "saturation": float(m[M_SAT]),
        "diverged": bool(m[M_DIVERGED] > 0),
    }


def gains_path(settings: CompareSettings, controller: str, cost: str) -> Path:
    return settings.gains_dir / f"{controller}_{cost}.yaml"


def gains_overlay(kind: str, params: Mapping[str, float]) -> dict:
    """Config overlay (``controller:`` section) setting ``kind`` and the named parameters."""
    ctrl: dict[str, Any] = {"kind": kind}
    for name, value in params.items():
        path = PARAMETERS[name][1]
        if len(path) == 2:
            ctrl.setdefault("gains", {})[path[1]] = float(value)
        else:
            ctrl[path[0]] = float(value)
    return {"controller": ctrl}


def write_gains(outcome: TuneOutcome, settings: CompareSettings, path: Path | None = None) -> Path:
    path = path or gains_path(settings, outcome.controller, outcome.cost)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = outcome.metrics
    w = settings.weights
    cost_text = {"cf": "CF", "robust": "robust (fjr_rt.robust, compare.robust settings)"}.get(
        outcome.cost, f"effort (w_u2={w[0]:g}, w_du={w[1]:g})")
    header = (
        f"# {outcome.controller} ({outcome.kind}) tuned by `fjr-compare --tune`: PSO "
        f"{settings.particles} particles x {settings.iterations} iterations (nfev {outcome.nfev}), "
        f"seed {settings.seed},\n# cost {cost_text} on the nominal plant, 20 s reference.\n"
        f"# Result: cost {outcome.fun:.6g}; CF {m['cf']:.6g}, max|E| {m['max_e1']:.4f} / {m['max_e2']:.4f} rad, "
        f"saturated {100 * m['saturation']:.1f} %, mean|du| {m['mean_du']:.3g} V/period.\n"
        f"# Use: fjr-sim --case 2 --gains {path.relative_to(REPO) if path.is_relative_to(REPO) else path}\n"
    )
    overlay = gains_overlay(outcome.kind, outcome.params)
    spec = settings.controllers.get(outcome.controller)
    if spec is not None and spec.base is not None:  # a complete overlay: the base's fixed settings too
        base = {k: v for k, v in read_yaml(spec.base).items() if k in ("controller", "simulation")}
        overlay = deep_merge(base, overlay)
    body = yaml.safe_dump(overlay, sort_keys=False, default_flow_style=False)
    path.write_text(header + body)
    return path


# ---- comparison on cases 1-3 ------------------------------------------------------------
@dataclass(frozen=True)
class Entry:
    """One row group of the comparison: a label and a gains/config overlay file."""

    label: str
    gains: Path


def default_entries(settings: CompareSettings) -> list[Entry]:
    entries = []
    for cost in settings.costs:
        for name in settings.controllers:
            p = gains_path(settings, name, cost)
            if p.exists():
                entries.append(Entry(f"{name} ({cost}-tuned)", p))
    if settings.paper_reference:
        entries.append(Entry("afc (paper gains)", CONFIG_DIR / "gains" / "paper.yaml"))
    return entries


def case_config(entry: Entry, case: int, settings: CompareSettings,
                duration: float | None = None) -> Config:
    """The entry's configuration in ``case``; in case 1 (case1_gains: case) the outer gains are the case's."""
    cfg = load_config(entry.gains, case=case)
    if case == 1 and settings.case1_gains == "case":
        cfg = dataclasses.replace(
            cfg, controller=dataclasses.replace(cfg.controller, gains=load_config(case=1).controller.gains))
    if duration is not None:
        cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, duration=duration))
    return cfg


def run_comparison(entries: Sequence[Entry], settings: CompareSettings, out: Path,
                   duration: float | None = None, figures: bool = True,
                   progress: Callable[[str], None] | None = None) -> dict:
    """Run every entry on cases 1-3; write compare.md, compare.json and the figures into ``out``."""
    from .sim import simulate, summarize_trace

    out.mkdir(parents=True, exist_ok=True)
    rows = []
    traces: dict[tuple[str, int], Any] = {}
    for entry in entries:
        for case in (1, 2, 3):
            cfg = case_config(entry, case, settings, duration)
            tr = simulate(cfg)
            s = summarize_trace(tr)
            m = sequential_metrics(cfg)
            traces[(entry.label, case)] = tr
            c = cfg.controller
            row = {
                "entry": entry.label, "gains_file": _rel(entry.gains), "case": case,
                "kind": c.kind, "params": params_of(cfg, reported_parameters(c.kind)),
                "max_abs_error": list(s.max_abs_error), "cf": s.cost,
                "effort_cost": float(effort_cost(m, settings.weights)[0]),
                "max_abs_voltage": list(s.max_abs_voltage),
                "saturation_fraction": list(s.saturation_fraction),
                "chattering": list(s.chattering), "diverged": s.diverged,
                "duration": s.duration,
            }
            rows.append(row)
            if progress:
                progress(f"  {entry.label:28s} case {case}: CF {s.cost:.5f}  max|E| "
                         f"{max(s.max_abs_error):.4f} rad  sat {100 * max(s.saturation_fraction):.1f} %")
    for row in rows:  # case-3 degradation relative to nominal (case 2, same gains)
        if row["case"] == 3:
            nominal = next(r for r in rows if r["entry"] == row["entry"] and r["case"] == 2)
            row["degradation"] = {
                "cf_ratio": row["cf"] / nominal["cf"] if nominal["cf"] > 0 else math.inf,
                "max_error_increase": max(row["max_abs_error"]) - max(nominal["max_abs_error"]),
            }
    result: dict[str, Any] = {
        "weights": {"w_u2": settings.weights[0], "w_du": settings.weights[1]},
        "case1_gains": settings.case1_gains,
        "duration": duration,
        "rows": rows,
    }
    (out / "compare.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / "compare.md").write_text(comparison_markdown(result) + "\n")
    if figures:
        result["figures"] = [str(p) for p in comparison_figures(traces, entries, out)]
    return result


def _rel(p: Path) -> str:
    p = Path(p).resolve()
    return str(p.relative_to(REPO)) if p.is_relative_to(REPO) else str(p)


def _fmt_params(params: Mapping[str, float]) -> str:
    return ", ".join(f"{k} {v:.4g}" for k, v in params.items())


def comparison_markdown(result: Mapping) -> str:
    rows = result["rows"]
    lines = [
        "| controller (gains) | case | max \\|E1\\| rad | max \\|E2\\| rad | CF rad² | effort J | "
        "max \\|u\\| V | saturated % | chattering V/s | case 3 vs 2 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        deg = ""
        if "degradation" in r:
            d = r["degradation"]
            deg = f"CF ×{d['cf_ratio']:.2f}, max\\|E\\| {d['max_error_increase']:+.3f} rad"
        div = " (diverged)" if r["diverged"] else ""
        lines.append(
            f"| {r['entry']} | {r['case']} | {r['max_abs_error'][0]:.4f} | {r['max_abs_error'][1]:.4f} | "
            f"{r['cf']:.4g}{div} | {r['effort_cost']:.4g} | {max(r['max_abs_voltage']):.1f} | "
            f"{100 * r['saturation_fraction'][0]:.1f} / {100 * r['saturation_fraction'][1]:.1f} | "
            f"{r['chattering'][0]:.0f} / {r['chattering'][1]:.0f} | {deg} |"
        )
    lines += ["", "Parameters per entry (case 2; case 1 uses kp 20, kd 2, ki 10 when case1_gains is case):", ""]
    seen = set()
    for r in rows:
        if r["case"] == 2 and r["entry"] not in seen:
            seen.add(r["entry"])
            lines.append(f"- {r['entry']} (`{r['gains_file']}`): {_fmt_params(r['params'])}")
    return "\n".join(lines)


def comparison_figures(traces: Mapping, entries: Sequence[Entry], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    for ci, case in enumerate((1, 2, 3)):
        for j in (1, 2):
            ax = axes[j - 1, ci]
            for ei, entry in enumerate(entries):
                tr = traces[(entry.label, case)]
                ax.plot(tr["t"], tr[f"E{j}"], lw=0.8, color=colors[ei % len(colors)], label=entry.label)
            ax.set(title=f"case {case}, joint {j}", ylabel="E = θd − θ [rad]" if ci == 0 else None)
            ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle("Tracking errors per controller and case")
    fig.tight_layout()
    p = out / "tracking_errors.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    paths.append(p)
    for case in (1, 2, 3):
        n = len(entries)
        fig, axes = plt.subplots(n, 1, figsize=(9, 1.6 * n + 0.6), sharex=True, squeeze=False)
        for ei, entry in enumerate(entries):
            tr = traces[(entry.label, case)]
            ax = axes[ei, 0]
            ax.plot(tr["t"], tr["u1"], lw=0.4, color="tab:blue", label="u1")
            ax.plot(tr["t"], tr["u2"], lw=0.4, color="tab:red", label="u2")
            umax = tr.config.controller.u_max
            ax.axhline(umax, color="k", lw=0.5, ls=":")
            ax.axhline(-umax, color="k", lw=0.5, ls=":")
            ax.set_ylim(-1.15 * umax, 1.15 * umax)
            ax.set_ylabel("V")
            ax.set_title(entry.label, fontsize=9)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7, loc="upper right", ncol=2)
        axes[-1, 0].set_xlabel("t [s]")
        fig.suptitle(f"Motor voltages, case {case}")
        fig.tight_layout()
        p = out / f"voltages_case{case}.png"
        fig.savefig(p, dpi=80)
        plt.close(fig)
        paths.append(p)
    return paths


# ---- Monte Carlo ---------------------------------------------------------------------
def montecarlo_config(entry: Entry, settings: CompareSettings, duration: float | None = None) -> Config:
    """Nominal plant (case 2), or the case-3 disturbances without its 80 % scaling."""
    cfg = load_config(entry.gains, case=3 if settings.montecarlo.disturbances else 2)
    if settings.montecarlo.disturbances:
        cfg = dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, scale={}))
    if duration is not None:
        cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, duration=duration))
    return cfg


def run_montecarlo(entries: Sequence[Entry], settings: CompareSettings, out: Path,
                   draws: int | None = None, seed: int | None = None, duration: float | None = None,
                   figures: bool = True, progress: Callable[[str], None] | None = None) -> dict:
    """Every entry on the same random plants; writes montecarlo.md/.json and montecarlo_box.png."""
    mc = settings.montecarlo
    draws = mc.draws if draws is None else draws
    seed = mc.seed if seed is None else seed
    factors = draw_factors(draws, seed, mc.spread, mc.parameters)
    out.mkdir(parents=True, exist_ok=True)
    per_entry = []
    samples = {}
    for entry in entries:
        cfg = montecarlo_config(entry, settings, duration)
        t0 = time.perf_counter()
        res = montecarlo(cfg, factors, mc.parameters)
        seconds = time.perf_counter() - t0
        ok = ~res.diverged
        cf = res.cf[ok]
        me = res.max_error[ok]
        samples[entry.label] = (cf, me)
        stats: dict[str, Any] = {
            "entry": entry.label, "gains_file": _rel(entry.gains), "kind": cfg.controller.kind,
            "draws": int(draws), "unstable": int(res.diverged.sum()),
            "unstable_fraction": float(res.diverged.mean()),
            "lost_tracking": int((me > mc.lost_tracking_rad).sum()),
            "cf": _quantiles(cf), "max_error": _quantiles(me),
            "cf_all": [float(v) for v in res.cf], "max_error_all": [float(v) for v in res.max_error],
            "diverged_all": [bool(v) for v in res.diverged], "seconds": seconds,
        }
        per_entry.append(stats)
        if progress:
            progress(f"  {entry.label:28s} unstable {stats['unstable']}/{draws}  lost tracking "
                     f"{stats['lost_tracking']}/{draws}  CF median "
                     f"{stats['cf'].get('median', float('nan')):.5f}  max|E| median "
                     f"{stats['max_error'].get('median', float('nan')):.4f} rad  ({seconds:.1f} s)")
    result = {
        "draws": int(draws), "seed": int(seed), "spread": mc.spread,
        "parameters": list(mc.parameters), "columns": list(factor_columns(mc.parameters)),
        "disturbances": mc.disturbances, "duration": duration,
        "lost_tracking_rad": mc.lost_tracking_rad,
        "factor_min": float(factors.min()), "factor_max": float(factors.max()),
        "entries": per_entry,
    }
    (out / "montecarlo.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "montecarlo.md").write_text(montecarlo_markdown(result) + "\n")
    if figures:
        result["figures"] = [str(montecarlo_figure(samples, result, out / "montecarlo_box.png"))]
    return result


def _quantiles(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {}
    q = np.quantile(x, [0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0])
    return dict(zip(("min", "p05", "p25", "median", "p75", "p95", "max"), map(float, q)))


def montecarlo_markdown(result: Mapping) -> str:
    lines = [
        f"{result['draws']} plants, every parameter of {', '.join(result['parameters'])} "
        f"uniform in ±{100 * result['spread']:g} % (motor parameters independently per joint), "
        f"seed {result['seed']}; {'with' if result['disturbances'] else 'without'} the case-3 disturbances.",
        "",
        "| controller (gains) | unstable (diverged) | stable, max\\|E\\| > "
        f"{result['lost_tracking_rad']:g} rad | CF median | CF p95 | CF max | max\\|E\\| median rad | "
        "max\\|E\\| p95 rad | max\\|E\\| max rad |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for e in result["entries"]:
        cf, me = e["cf"], e["max_error"]
        g = lambda d, k: f"{d[k]:.4g}" if k in d else "–"  # noqa: E731
        lines.append(
            f"| {e['entry']} | {e['unstable']}/{e['draws']} | {e['lost_tracking']}/{e['draws']} | "
            f"{g(cf, 'median')} | {g(cf, 'p95')} | {g(cf, 'max')} | {g(me, 'median')} | "
            f"{g(me, 'p95')} | {g(me, 'max')} |"
        )
    lines.append("")
    lines.append("Unstable: the run left the envelope or became non-finite. Statistics of CF and "
                 "max|E| are over the stable (not diverged) draws.")
    return "\n".join(lines)


def montecarlo_figure(samples: Mapping[str, tuple[np.ndarray, np.ndarray]], result: Mapping,
                      path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(samples)
    unstable = {e["entry"]: (e["unstable"], e["lost_tracking"]) for e in result["entries"]}
    ticks = [f"{lab}\n{unstable[lab][0]} unstable, {unstable[lab][1]} lost" for lab in labels]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for ax, k, title, unit in ((axes[0], 0, "CF", "rad²"), (axes[1], 1, "max |E| (both joints)", "rad")):
        data = [samples[lab][k] if samples[lab][k].size else np.array([np.nan]) for lab in labels]
        ax.boxplot(data, whis=(5, 95), showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), ticks, rotation=30, ha="right", fontsize=7)
        ax.set(title=f"{title} over {result['draws']} perturbed plants (±{100 * result['spread']:g} %)",
               ylabel=unit)
        if k == 0:
            ax.set_yscale("log")
        else:
            ax.axhline(result["lost_tracking_rad"], color="tab:red", lw=0.8, ls="--",
                       label=f"lost tracking ({result['lost_tracking_rad']:g} rad)")
            ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
