"""Optimizers for the offline gain tuning (docs/model.md §5), in the style of scipy.optimize.

An *objective* is a population function ``f(X: (n, d)) -> (n,)``; the optimizers
draw all randomness themselves from one ``numpy.random.Generator`` so a run is
reproducible from its seed however the objective is evaluated (see
:mod:`fjr_rt.tuning.backends` for serial / process-pool / Dask evaluation).

Caller contract: the objective returns finite costs, a large finite penalty for
a diverging or failed candidate, and never raises. The optimizers map any
NaN/±inf they still receive to ``nonfinite_penalty`` (default 1e300).

See ``docs/tuning_algorithms.md`` for the algorithms exactly as implemented.
"""
from .backends import DaskBackend, ProcessPoolBackend, SerialBackend, make_backend
from .ga import minimize_ga
from .pso import BOUNDARY_RULES, acceleration_coefficients, inertia_weight, minimize_pso
from .result import DEFAULT_NONFINITE_PENALTY, OptimizeResult

__all__ = [
    "minimize_pso",
    "minimize_ga",
    "inertia_weight",
    "acceleration_coefficients",
    "BOUNDARY_RULES",
    "OptimizeResult",
    "DEFAULT_NONFINITE_PENALTY",
    "SerialBackend",
    "ProcessPoolBackend",
    "DaskBackend",
    "make_backend",
]
