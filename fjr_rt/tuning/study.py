"""The tuning study of docs/model.md §5–6 (case 2): trials, seeds, resume, outputs.

A *study* tunes the outer-loop gains (kp, kd, ki) on the nominal plant (the
case-2 configuration; its own gains are ignored) by minimizing the cost CF of
§5 over the simulation horizon (20 s by default), with PSO and/or the GA
baseline, ``trials`` independent times per algorithm.

Settings
--------
Every optimizer constant comes from the ``tuning:`` section of the run
configuration (``configs/tuning.yaml`` holds the defaults = the paper's values;
``fjr-tune --config FILE`` overlays it). :func:`parse_tuning` validates that
section strictly: an unknown key, a wrong type, NaN/inf or a value out of range
is a :class:`~fjr_rt.config.ConfigError` naming the key path, e.g.
``tuning.pso.w1: must be finite, got nan``.

Seeds
-----
Trial ``k`` (0-based) of algorithm ``a`` uses the integer seed

    trial_seed(seed, a, k) = SeedSequence(seed, spawn_key=(A[a], k)).generate_state(1, uint64)[0]

with ``A = {"pso": 0, "ga": 1}``; the optimizer's generator is
``numpy.random.default_rng(trial_seed)``. The streams are statistically
independent (SeedSequence spawning), a trial does not depend on which other
trials or algorithms run, and one trial can be replayed alone from the seed
recorded in ``results.json``.

Determinism
-----------
All randomness is drawn by the optimizer in the parent process; the objective
is the compiled closed loop, deterministic per candidate. So the results are
bit-identical whatever ``--workers`` (numba threads over the particles) or
``--cluster`` (Dask) evaluates them; only the wall times differ.

Files (``out`` directory)
-------------------------
``results.json`` is rewritten atomically (temporary file + ``os.replace``)
after every finished trial, so an interrupted study loses at most the trial in
progress; ``resume=True`` skips the trials already there after checking the
study *fingerprint* (configuration, settings except the trial count, seed).
The reports (``table2.md``, ``fig7_convergence.png``, ``fig8_gains.png``,
``best_gains*.yaml``) are written by :mod:`fjr_rt.tuning.report`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from ..config import (
    CONFIG_DIR, Config, ConfigError, bounds_pair, build, check_run_length, choices, fail, limits,
    load_config, read_yaml, to_mapping,
)
from ..files import atomic_write_text
from ..robust import RobustObjective, RobustSettings, parse_robust
from .backends import DaskBackend
from .ga import CROSSOVERS, MUTATIONS, minimize_ga
from .pso import BOUNDARY_RULES, minimize_pso
from .report import summary_stats

__all__ = [
    "ALGORITHMS", "PSOSettings", "GASettings", "TuningSettings", "StudyError",
    "parse_tuning", "trial_seed", "study_config", "LocalObjective", "DaskObjective",
    "Study", "RESULTS_FORMAT", "TUNING_DEFAULTS_FILE", "GAIN_NAMES",
]

ALGORITHMS = ("pso", "ga")
_ALGO_KEY = {"pso": 0, "ga": 1}
GAIN_NAMES = ("kp", "kd", "ki")
COSTS = ("cf", "robust")
RESULTS_FORMAT = "fjr-tune/1"
TUNING_DEFAULTS_FILE = CONFIG_DIR / "tuning.yaml"
#: the case whose configuration (nominal plant) the study tunes on
BASE_CASE = 2


class StudyError(RuntimeError):
    """A study-level problem (existing results, resume mismatch); one line."""


# ---- settings ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PSOSettings:
    """minimize_pso constants (docs/model.md §5; the paper's values)."""

    particles: int = 20
    iterations: int = 100
    w1: float = 0.9
    w2: float = 0.4
    n: float = 1.0  # modulation index of the inertia schedule (not given by the paper)
    c1i: float = 2.5
    c1f: float = 0.5
    c2i: float = 0.5
    c2f: float = 2.5
    boundary: str = "clamp_zero_velocity"
    v_max_fraction: float | None = None
    init_velocity_fraction: float = 0.0

    def kwargs(self) -> dict:
        return dict(n_particles=self.particles, iter_max=self.iterations, w1=self.w1,
                    w2=self.w2, n_mod=self.n, c1i=self.c1i, c1f=self.c1f, c2i=self.c2i,
                    c2f=self.c2f, boundary=self.boundary, v_max_fraction=self.v_max_fraction,
                    init_velocity_fraction=self.init_velocity_fraction)


@dataclass(frozen=True)
class GASettings:
    """minimize_ga constants (real-coded, MATLAB-ga-like; docs/tuning_algorithms.md)."""

    population: int = 20
    generations: int = 100
    elite: int = 2
    tournament: int = 3
    crossover: str = "sbx"
    crossover_prob: float = 0.9
    eta_c: float = 15.0
    blend_alpha: float = 0.5
    mutation: str = "polynomial"
    mutation_prob: float | None = None  # None: 1/d
    eta_m: float = 20.0
    mutation_scale: float = 0.1

    def kwargs(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TuningSettings:
    """The ``tuning:`` section."""

    trials: int = 20
    seed: int = 1
    horizon: float | None = None  # s; None: simulation.duration (20 s)
    bounds: dict = field(default_factory=lambda: {"kp": (0.0, 600.0), "kd": (0.0, 600.0),
                                                  "ki": (0.0, 20.0)})
    pso: PSOSettings = field(default_factory=PSOSettings)
    ga: GASettings = field(default_factory=GASettings)
    cost: str = "cf"  # cf (the paper's (44)) | robust (fjr_rt.robust, ours)
    robust: RobustSettings = field(default_factory=RobustSettings)

    def box(self) -> list[tuple[float, float]]:
        return [tuple(self.bounds[k]) for k in GAIN_NAMES]

    def budget(self, algo: str) -> int:
        """Evaluations of one trial: n (iterations + 1)."""
        if algo == "pso":
            return self.pso.particles * (self.pso.iterations + 1)
        return self.ga.population * (self.ga.generations + 1)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["bounds"] = {k: list(v) for k, v in self.bounds.items()}
        return d


# ---- strict validation ------------------------------------------------------------------
# one validator (fjr_rt.validate) with the ranges documented in configs/tuning.yaml
limits(PSOSettings, particles="[1, 1000]", iterations="[1, 1e5]", w1="[-10, 10]", w2="[-10, 10]",
       n="(0, 100]", c1i="[0, 100]", c1f="[0, 100]", c2i="[0, 100]", c2f="[0, 100]",
       v_max_fraction="(0, 10]", init_velocity_fraction="[0, 10]")
choices(PSOSettings, boundary=BOUNDARY_RULES)
limits(GASettings, population="[2, 1000]", generations="[1, 1e5]", elite="[0, 1000]",
       tournament="[1, 1000]", crossover_prob="[0, 1]", eta_c="[0, 1e3]", blend_alpha="[0, 10]",
       mutation_prob="[0, 1]", eta_m="[0, 1e3]", mutation_scale="(0, 10]")
choices(GASettings, crossover=CROSSOVERS, mutation=MUTATIONS)
limits(TuningSettings, trials="[1, 1e4]", seed="[0, 1e18]", horizon="(0, 1e5]")
choices(TuningSettings, cost=COSTS)
#: search box of every gain (each end); the controller.gains range
GAIN_BOX_RANGE = "[0, 1e6]"
#: most closed loops one trial may evaluate (particles x (iterations + 1)): the optimizer's
#: history of positions and costs is kept per evaluation
MAX_EVALUATIONS = 10_000_000


def _fail(path: str, problem: str):
    fail(path, problem)


def _mapping(v, path) -> Mapping:
    if not isinstance(v, Mapping):
        _fail(path, f"expected a mapping, got {type(v).__name__}")
    for k in v:
        if not isinstance(k, str):
            _fail(path, f"keys must be strings, got {k!r}")
    return v


def _bounds(data, path, base: dict) -> dict:
    data = _mapping(data, path)
    out = dict(base)
    for k, v in data.items():
        kp = f"{path}.{k}"
        if k not in GAIN_NAMES:
            _fail(kp, f"unknown key (expected one of: {', '.join(GAIN_NAMES)})")
        out[k] = bounds_pair(v, kp, GAIN_BOX_RANGE)
    return out


def parse_tuning(data: Mapping | None, path: str = "tuning",
                 base: TuningSettings | None = None) -> TuningSettings:
    """Validate a ``tuning:`` mapping strictly and overlay it on ``base`` (default: built-ins)."""
    base = base or TuningSettings()
    if data is None:
        return base
    data = dict(_mapping(data, path))
    kw: dict[str, Any] = {}
    if "bounds" in data:
        kw["bounds"] = _bounds(data.pop("bounds"), f"{path}.bounds", base.bounds)
    if "robust" in data:
        kw["robust"] = parse_robust(data.pop("robust"), f"{path}.robust", base.robust)
    for k in ("pso", "ga"):
        if k in data:
            sub = data.pop(k)
            kw[k] = build(type(getattr(base, k)), _mapping(sub, f"{path}.{k}"), f"{path}.{k}",
                          base=getattr(base, k))
    settings = dataclasses.replace(build(TuningSettings, data, path, base=base), **kw)
    check_settings(settings, path)
    return settings


def check_settings(s: TuningSettings, path: str = "tuning", algos: Sequence[str] = ALGORITHMS) -> None:
    """Cross-field checks of the algorithms that run (also after command-line overrides)."""
    if "ga" in algos and not s.ga.elite < s.ga.population:
        _fail(f"{path}.ga.elite", f"must be < ga.population ({s.ga.population}), got {s.ga.elite}")
    for algo in algos:
        if s.budget(algo) > MAX_EVALUATIONS:
            what = "pso.particles x (pso.iterations + 1)" if algo == "pso" else \
                "ga.population x (ga.generations + 1)"
            _fail(f"{path}.{algo}", f"{what} = {s.budget(algo)} closed loops per trial exceeds the "
                  f"budget of {MAX_EVALUATIONS}")


# ---- configuration of a study -----------------------------------------------------------
def study_config(config_path: str | Path | None = None, *, defaults: str | Path | None = None,
                 horizon: float | None = None, algos: Sequence[str] = ALGORITHMS,
                 **overrides) -> tuple[Config, TuningSettings]:
    """The run configuration and validated tuning settings of a study.

    Sources in order: built-in defaults, ``configs/cases/case2.yaml`` (the nominal
    plant; its gains are ignored), ``defaults`` (``configs/tuning.yaml`` if it
    exists), ``config_path``; then the keyword ``overrides`` (command line:
    ``trials``, ``seed``, ``particles``, ``iterations`` -- the last two set both
    the PSO swarm / iterations and the GA population / generations) and
    ``horizon``, which replaces ``simulation.duration`` for the CF.
    """
    if defaults is None and TUNING_DEFAULTS_FILE.exists():
        defaults = TUNING_DEFAULTS_FILE
    sources = [p for p in (defaults, config_path) if p]
    settings = TuningSettings()
    for src in sources:  # validate each file's section on its own, to name the file
        section = read_yaml(src).get("tuning")
        try:
            settings = parse_tuning(section, base=settings)
        except ConfigError as exc:
            raise ConfigError(f"{src}: {exc}") from None
    cfg = load_config(*sources, case=BASE_CASE)
    over = {k: v for k, v in overrides.items() if v is not None}
    if "particles" in over:
        settings = dataclasses.replace(
            settings, pso=dataclasses.replace(settings.pso, particles=over["particles"]),
            ga=dataclasses.replace(settings.ga, population=over["particles"]))
    if "iterations" in over:
        settings = dataclasses.replace(
            settings, pso=dataclasses.replace(settings.pso, iterations=over["iterations"]),
            ga=dataclasses.replace(settings.ga, generations=over["iterations"]))
    for k in ("trials", "seed"):
        if k in over:
            settings = dataclasses.replace(settings, **{k: over[k]})
    if horizon is not None:
        settings = dataclasses.replace(settings, horizon=float(horizon))
    if "ga" in algos and settings.ga.population < 2:
        _fail("--particles", "the GA needs a population of at least 2")
    check_settings(settings, algos=algos)
    if settings.horizon is not None:
        check_run_length(settings.horizon, cfg.controller.ts,
                         "--horizon" if horizon is not None else "tuning.horizon", cfg.simulation.substeps)
        cfg = dataclasses.replace(
            cfg, simulation=dataclasses.replace(cfg.simulation, duration=settings.horizon))
    return cfg, settings


def trial_seed(seed: int, algo: str, trial: int) -> int:
    """Integer seed of trial ``trial`` (0-based) of ``algo`` (see the module docstring)."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(_ALGO_KEY[algo], int(trial)))
    return int(ss.generate_state(1, dtype=np.uint64)[0])


def _plain_config(cfg: Config) -> dict:
    """The physical configuration the CF depends on (no gains, no free-form sections)."""
    m = {k: to_mapping(getattr(cfg, k)) for k in ("plant", "controller", "simulation")}
    m["controller"].pop("gains", None)
    return json.loads(json.dumps(m))  # tuples -> lists, exactly as stored


def fingerprint_of(cfg: Config, settings: TuningSettings) -> tuple[str, dict]:
    """Hash (and the hashed content) identifying a study; the trial count is not part of it."""
    s = settings.as_dict()
    s.pop("trials")
    content = {"config": _plain_config(cfg), "tuning": s}
    blob = json.dumps(content, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16], content


def _flatten(d, prefix=""):
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def _differences(old: dict, new: dict, limit: int = 3) -> str:
    a, b = _flatten(old), _flatten(new)
    diffs = [f"{k}: {a.get(k, '<absent>')!r} there, {b.get(k, '<absent>')!r} now"
             for k in sorted(set(a) | set(b)) if a.get(k, "<absent>") != b.get(k, "<absent>")]
    more = f" (+{len(diffs) - limit} more)" if len(diffs) > limit else ""
    return "; ".join(diffs[:limit]) + more


# ---- objectives -----------------------------------------------------------------------
def _numba_threads_available() -> int:
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]


class LocalObjective:
    """CF of a population on this machine: the compiled closed loop, ``threads`` numba threads.

    ``threads=1`` is a true serial baseline. Rows are scheduled dynamically
    (parallel chunk size 1) since a diverging candidate finishes early.
    """

    def __init__(self, cfg: Config, threads: int | None = None):
        self.cfg = cfg
        avail = _numba_threads_available()
        self.threads = max(1, min(int(threads or avail), avail))
        self.requested = int(threads or avail)
        self.n_diverged = 0

    @property
    def workers(self) -> int:
        return self.threads

    def warmup(self) -> None:
        """Load / compile the kernel once, so trial wall times exclude the JIT."""
        import dataclasses as dc

        from ..sim import cost_of_gains

        sim = dc.replace(self.cfg.simulation, duration=self.cfg.controller.ts * 2)
        cost_of_gains(dc.replace(self.cfg, simulation=sim), np.array([[1.0, 1.0, 1.0]]))

    def __enter__(self):
        self.warmup()
        return self

    def __exit__(self, *exc):
        return False

    def __call__(self, X) -> np.ndarray:
        import numba

        from ..sim import DIVERGED_COST, cost_of_gains

        numba.set_num_threads(self.threads)
        old = numba.get_parallel_chunksize()
        numba.set_parallel_chunksize(1)
        try:
            c = cost_of_gains(self.cfg, np.asarray(X, dtype=float))
        finally:
            numba.set_parallel_chunksize(old)
        self.n_diverged += int(np.count_nonzero(c >= DIVERGED_COST))
        return c


class LocalRobustObjective(RobustObjective):
    """The robust cost (:mod:`fjr_rt.robust`) of a population on this machine, ``threads`` numba threads."""

    def __init__(self, cfg: Config, settings: RobustSettings, threads: int | None = None):
        super().__init__(cfg, GAIN_NAMES, settings)
        avail = _numba_threads_available()
        self.threads = max(1, min(int(threads or avail), avail))
        self.requested = int(threads or avail)

    @property
    def workers(self) -> int:
        return self.threads

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def __call__(self, X) -> np.ndarray:
        import numba

        numba.set_num_threads(self.threads)
        return super().__call__(X)


class DaskRobustObjective(RobustObjective):
    """The robust cost on a ``dask.distributed`` scheduler (same numbers as local)."""

    def __init__(self, cfg: Config, settings: RobustSettings, address: str, n_chunks: int | None = None):
        from .backends import _import_distributed

        super().__init__(cfg, GAIN_NAMES, settings, mapper=self._map)
        self._dd = _import_distributed()
        self.address = address
        self._client = None
        self._n_chunks = n_chunks

    def _ensure(self):
        if self._client is None:
            self._client = self._dd.Client(self.address)
            self.chunks = self._n_chunks or max(1, sum(self._client.nthreads().values()))
        return self._client

    def _map(self, args):
        from ..robust import _robust_task

        client = self._ensure()
        return client.gather(client.map(_robust_task, args, pure=False))

    @property
    def workers(self) -> int:
        self._ensure()
        return self.chunks

    def __enter__(self):
        self._ensure()
        return self

    def __exit__(self, *exc):
        if self._client is not None:
            self._client.close()
            self._client = None
        return False


def make_objective(cfg: Config, settings: TuningSettings, workers: int | None = None,
                   cluster: str | None = None):
    """The population objective of ``settings.cost``: local numba threads or a Dask scheduler."""
    if settings.cost == "robust":
        if cluster:
            return DaskRobustObjective(cfg, settings.robust, cluster)
        return LocalRobustObjective(cfg, settings.robust, workers)
    if cluster:
        return DaskObjective(cfg, cluster)
    return LocalObjective(cfg, workers)


def _dask_chunk(cfg: Config, X: np.ndarray) -> np.ndarray:
    """One Dask task: a contiguous chunk of candidates, one numba thread (module level: pickles)."""
    import numba

    from ..sim import cost_of_gains

    numba.set_num_threads(1)
    return cost_of_gains(cfg, np.asarray(X, dtype=float))


class DaskObjective:
    """CF of a population on a ``dask.distributed`` scheduler (same numbers as local)."""

    def __init__(self, cfg: Config, address: str, n_chunks: int | None = None):
        import functools

        self.cfg = cfg
        self.address = address
        self._backend = DaskBackend(functools.partial(_dask_chunk, cfg), address,
                                    n_chunks=n_chunks, batch=True)
        self.n_diverged = 0

    @property
    def workers(self) -> int:
        return self._backend.workers

    def __enter__(self):
        self._backend.__enter__()
        return self

    def __exit__(self, *exc):
        self._backend.close()
        return False

    def __call__(self, X) -> np.ndarray:
        from ..sim import DIVERGED_COST

        c = self._backend(X)
        self.n_diverged += int(np.count_nonzero(c >= DIVERGED_COST))
        return c


# ---- the study ----------------------------------------------------------------------------
def run_trial(algo: str, trial: int, settings: TuningSettings, objective,
              callback: Callable | None = None) -> dict:
    """One optimizer run; returns its ``results.json`` record."""
    seed = trial_seed(settings.seed, algo, trial)
    if hasattr(objective, "begin"):  # the robust cost: ensembles of this trial's seed
        objective.begin(seed % (2**62))
    before = objective.n_diverged
    t0 = time.perf_counter()
    if algo == "pso":
        res = minimize_pso(objective, settings.box(), rng=seed, callback=callback,
                           **settings.pso.kwargs())
    elif algo == "ga":
        res = minimize_ga(objective, settings.box(), rng=seed, callback=callback,
                          **settings.ga.kwargs())
    else:  # pragma: no cover - validated by the CLI
        raise ValueError(algo)
    wall = time.perf_counter() - t0
    hist_cf = [float(res.initial_fun)] + [float(v) for v in res.history_fun]
    hist_x = [list(map(float, res.initial_x))] + [list(map(float, r)) for r in res.history_x]
    return {
        "algo": algo,
        "trial": int(trial),
        "seed": seed,
        "best_gains": dict(zip(GAIN_NAMES, map(float, res.x))),
        "best_cf": float(res.fun),  # the tuning cost (CF, or J of the robust cost)
        "cost": settings.cost,
        "nfev": int(res.nfev),
        "nit": int(res.nit),
        "n_diverged": int(objective.n_diverged - before),
        "success": bool(res.success),
        "message": res.message,
        # index k = 0..nit: global best after iteration k (k = 0: the initial swarm)
        "history_cf": hist_cf,
        "history_gains": hist_x,
        "wall_time_s": wall,
        "evals_per_s": res.nfev / wall if wall > 0 else None,
        "workers": int(objective.workers),
    }


#: fields of a trial record that depend on the machine, not on the seed
NONDETERMINISTIC_FIELDS = ("wall_time_s", "evals_per_s", "workers", "side_by_side")


class Study:
    """A tuning study writing into ``out``; see the module docstring."""

    def __init__(self, cfg: Config, settings: TuningSettings, out: str | Path,
                 algos: Sequence[str] = ALGORITHMS, *, command: str | None = None):
        self.cfg = cfg
        self.settings = settings
        self.out = Path(out)
        self.algos = tuple(a for a in ALGORITHMS if a in algos)
        self.command = command
        self.fingerprint, self.content = fingerprint_of(cfg, settings)
        self.results_path = self.out / "results.json"
        self.trials: list[dict] = []
        self.started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        self.session_wall = 0.0
        self.sessions: list[dict] = []
        self._session_new: list[dict] = []  # records of the running session
        self._session_t0 = 0.0  # its start, perf_counter s

    # -- persistence ------------------------------------------------------------------
    def load(self, resume: bool, force: bool = False) -> int:
        """Prepare ``out``; with ``resume`` read the finished trials. Returns how many were kept."""
        self.out.mkdir(parents=True, exist_ok=True)
        if not self.results_path.exists():
            return 0
        try:
            old = json.loads(self.results_path.read_text())
        except (OSError, ValueError) as exc:
            raise StudyError(f"{self.results_path}: unreadable ({exc}); remove it or use another --out") from None
        if not resume:
            if force or not old.get("trials"):
                return 0
            raise StudyError(
                f"{self.results_path} already holds {len(old['trials'])} finished trial(s); "
                "pass --resume to continue that study, --force to start over, or another --out")
        if old.get("format") != RESULTS_FORMAT:
            raise StudyError(f"{self.results_path}: not a {RESULTS_FORMAT} file "
                             f"(format {old.get('format')!r})")
        if old.get("fingerprint") != self.fingerprint:
            diff = _differences(old.get("study", {}), self.content)
            raise StudyError(f"cannot resume {self.results_path}: it was made with a different "
                             f"configuration or seed ({diff}); use the same settings or another --out")
        self.trials = [t for t in old.get("trials", [])]
        self.started = old.get("started", self.started)
        self.command = old.get("command") or self.command  # the command that began the study
        self.sessions = list(old.get("sessions", []))
        return len(self.trials)

    def done(self) -> set[tuple[str, int]]:
        return {(t["algo"], int(t["trial"])) for t in self.trials}

    def plan(self) -> list[tuple[str, int]]:
        done = self.done()
        # interleaved (pso 0, ga 0, pso 1, ...): an interrupted study has both algorithms
        return [(a, k) for k in range(self.settings.trials) for a in self.algos if (a, k) not in done]

    def sorted_trials(self) -> list[dict]:
        order = {a: i for i, a in enumerate(ALGORITHMS)}
        return sorted(self.trials, key=lambda t: (order[t["algo"]], int(t["trial"])))

    def document(self) -> dict:

        trials = self.sorted_trials()
        return {
            "format": RESULTS_FORMAT,
            "fingerprint": self.fingerprint,
            "started": self.started,
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "command": self.command,
            "settings": self.settings.as_dict(),
            "base_case": BASE_CASE,
            "horizon_s": self.cfg.simulation.duration,
            "study": self.content,
            "seeds": "trial_seed(seed, algo, k) = SeedSequence(seed, spawn_key=(0 for pso | 1 for ga, k))"
                     ".generate_state(1, uint64)[0]; rng = numpy.random.default_rng(trial_seed)",
            "history_note": "history_cf[k], history_gains[k]: global best after iteration k "
                            "(k = 0: the initial swarm/population), k = 0..nit",
            "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                        "numpy": np.__version__, "numba": _numba_version()},
            "sessions": self.sessions,
            "summary": summary_stats(trials),
            "trials": trials,
        }

    def save(self) -> None:
        atomic_write_text(self.results_path, json.dumps(self.document(), indent=1) + "\n")

    # -- running --------------------------------------------------------------------------
    def run(self, objective, progress=None, command: str | None = None,
            concurrent: bool = False) -> list[dict]:
        """Run the planned trials (each saved as soon as it ends); returns the new records.

        ``concurrent``: all planned trials side by side, their populations evaluated as one
        batch (:mod:`fjr_rt.tuning.pool`; same results as one after the other). Not for an
        objective with per-trial state (the robust cost's ensembles)."""
        if concurrent and not hasattr(objective, "begin"):
            return self._run_concurrent(objective, progress, command)
        plan = self.plan()
        session = self._begin_session(plan, objective, type(objective).__name__, progress, command)
        try:
            for algo, k in plan:
                iters = self.settings.pso.iterations if algo == "pso" else self.settings.ga.generations
                cb = None
                if progress is not None:
                    progress.begin_trial(algo, k, iters, self.settings.budget(algo))
                    cb = progress.callback
                self._trial_done(session, run_trial(algo, k, self.settings, objective, cb), progress)
        finally:
            self._end_session(session, progress)
        return self._session_new

    def _run_concurrent(self, objective, progress=None, command: str | None = None) -> list[dict]:
        from .pool import PooledObjective

        plan = self.plan()
        pool = PooledObjective(objective)
        session = self._begin_session(plan, objective, type(objective).__name__ + " (concurrent trials)",
                                      progress, command)
        nfev = [0] * len(plan)
        finished = [False] * len(plan)

        def job(i: int, algo: str, k: int):
            def callback(partial) -> None:
                nfev[i] = int(partial.nfev)
                if progress is not None and i == finished.index(False):
                    progress.concurrent(sum(n for n, f in zip(nfev, finished) if not f),
                                        finished.count(False))
                return None

            def run(trial_objective) -> dict:
                rec = run_trial(algo, k, self.settings, trial_objective, callback)
                # the trials shared the machine: each record gets its share of the wall time
                # (the study's wall time is the session's), so the report's totals add up
                rec["side_by_side"] = len(plan)
                rec["wall_time_s"] = rec["wall_time_s"] / len(plan)
                rec["evals_per_s"] = (rec["nfev"] / rec["wall_time_s"]) if rec["wall_time_s"] > 0 else None
                return rec
            return run

        def on_done(i: int, rec: dict) -> None:
            finished[i] = True
            self._trial_done(session, rec, progress)

        try:
            pool.serve([job(i, a, k) for i, (a, k) in enumerate(plan)], on_done)
        finally:
            self._end_session(session, progress)
        return self._session_new

    # -- one session of runs: its record in results.json, saved after every trial ----------
    def _begin_session(self, plan, objective, backend: str, progress, command: str | None) -> dict:
        session = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "workers": objective.workers,
                   "backend": backend, "command": command or self.command,
                   "planned": [f"{a}:{k}" for a, k in plan], "trials_run": 0, "wall_time_s": 0.0}
        self.sessions.append(session)
        self.save()  # the header (and any kept trials) is on disk from the start
        if progress is not None:
            progress.start([(a, k, self.settings.budget(a)) for a, k in plan])
        self._session_new = []
        self._session_t0 = time.perf_counter()
        return session

    def _trial_done(self, session: dict, rec: dict, progress) -> None:
        self.trials.append(rec)
        self._session_new.append(rec)
        session["trials_run"] += 1
        session["wall_time_s"] = time.perf_counter() - self._session_t0
        self.save()
        if progress is not None:
            progress.end_trial(rec)

    def _end_session(self, session: dict, progress) -> None:
        session["wall_time_s"] = time.perf_counter() - self._session_t0
        self.session_wall = session["wall_time_s"]
        if progress is not None:
            progress.close()
        self.save()

def _numba_version() -> str:
    try:
        import numba

        return numba.__version__
    except Exception:  # pragma: no cover
        return "?"


def load_results(path: str | Path) -> dict:
    """Read a ``results.json`` written by a study."""
    data = json.loads(Path(path).read_text())
    if data.get("format") != RESULTS_FORMAT:
        raise StudyError(f"{path}: not a {RESULTS_FORMAT} file")
    return data
