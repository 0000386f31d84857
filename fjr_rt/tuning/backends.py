"""Evaluation backends: turn a per-candidate cost function into a population objective.

Every backend is a context manager and a callable ``backend(X) -> costs`` with
``X`` of shape ``(n, d)`` and ``costs`` of shape ``(n,)``, in the order of the
rows of ``X``; it can be passed directly as ``fun`` to
:func:`~fjr_rt.tuning.minimize_pso` / :func:`~fjr_rt.tuning.minimize_ga`.

``fn`` is either a per-candidate function ``fn(x: (d,)) -> float`` (default) or,
with ``batch=True``, a chunk function ``fn(X: (k, d)) -> (k,)`` (e.g. a
numba-parallel simulator). Backends draw no random numbers and preserve order,
so an optimizer run is bit-identical whatever backend evaluates it, provided
``fn`` itself is deterministic (same input -> same float, in any process).

* :class:`SerialBackend` — in this process.
* :class:`ProcessPoolBackend` — ``concurrent.futures.ProcessPoolExecutor``; the
  population is split into ``workers`` contiguous chunks (``numpy.array_split``),
  one task per chunk. ``fn`` must be picklable (a module-level function, or a
  ``functools.partial`` of one, or an instance of a module-level class).
* :class:`DaskBackend` — ``dask.distributed``; optional extra
  (``pip install 'fjr[cluster]'``), imported lazily.

Note on ``fork``: on Linux the default start method forks the parent. If the
parent has already started a threaded runtime (e.g. a numba ``parallel=True``
kernel with the ``omp``/``workqueue`` threading layer), forked children can
hang; pass ``mp_context="forkserver"`` (or ``"spawn"``) in that case.
"""
from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np

__all__ = ["SerialBackend", "ProcessPoolBackend", "DaskBackend", "make_backend"]


def _eval_chunk(fn, X, batch):
    """Evaluate one contiguous chunk (module level, so it pickles)."""
    X = np.asarray(X, dtype=float)
    if batch:
        out = np.asarray(fn(X), dtype=float).reshape(-1)
        if out.shape[0] != X.shape[0]:
            raise ValueError(f"batch fn returned {out.shape[0]} costs for {X.shape[0]} rows")
        return out
    return np.array([float(fn(x)) for x in X], dtype=float)


def _split(X, n_chunks):
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D (n, d), got shape {X.shape}")
    n_chunks = max(1, min(int(n_chunks), X.shape[0]))
    return [c for c in np.array_split(X, n_chunks) if c.shape[0] > 0]


class _Backend:
    def __init__(self, fn: Callable, *, batch: bool = False):
        if not callable(fn):
            raise TypeError("fn must be callable")
        self.fn = fn
        self.batch = bool(batch)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):  # pragma: no cover - trivial
        pass

    def _empty(self, X):
        X = np.asarray(X)
        if X.ndim == 2 and X.shape[0] == 0:
            return np.zeros(0)
        return None


class SerialBackend(_Backend):
    """Evaluate every candidate in the calling process, in row order."""

    workers = 1

    def __call__(self, X) -> np.ndarray:
        e = self._empty(X)
        if e is not None:
            return e
        (chunk,) = _split(X, 1)
        return _eval_chunk(self.fn, chunk, self.batch)


class ProcessPoolBackend(_Backend):
    """Evaluate the population in ``workers`` local processes.

    Parameters
    ----------
    fn : picklable callable
    workers : int or None
        Number of processes and of chunks per call; default ``os.cpu_count()``.
    batch : bool
        ``fn`` evaluates a whole chunk at once.
    mp_context : str or multiprocessing context, optional
        E.g. ``"spawn"``, ``"forkserver"``; default: the platform default.
    initializer, initargs
        Passed to the executor (e.g. to warm up a JIT once per process).

    The executor is created on first use (or on ``__enter__``) and reused
    across calls; ``close()`` / leaving the ``with`` block shuts it down.
    """

    def __init__(self, fn, workers: int | None = None, *, batch: bool = False,
                 mp_context=None, initializer=None, initargs=()):
        super().__init__(fn, batch=batch)
        self.workers = int(workers) if workers else (os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError("workers must be >= 1")
        self._mp_context = mp_context
        self._initializer = initializer
        self._initargs = tuple(initargs)
        self._executor = None

    def _ensure(self):
        if self._executor is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            ctx = self._mp_context
            if isinstance(ctx, str):
                ctx = multiprocessing.get_context(ctx)
            self._executor = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=ctx,
                initializer=self._initializer, initargs=self._initargs,
            )
        return self._executor

    def __enter__(self):
        self._ensure()
        return self

    def __call__(self, X) -> np.ndarray:
        e = self._empty(X)
        if e is not None:
            return e
        chunks = _split(X, self.workers)
        ex = self._ensure()
        futures = [ex.submit(_eval_chunk, self.fn, c, self.batch) for c in chunks]
        return np.concatenate([fut.result() for fut in futures])

    def close(self):
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None


def _import_distributed():
    try:
        import dask.distributed as dd  # noqa: F401
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "DaskBackend needs the optional 'cluster' extra: "
            "pip install 'fjr[cluster]'  (i.e. dask[distributed])"
        ) from exc
    return dd


class DaskBackend(_Backend):
    """Evaluate the population on a ``dask.distributed`` cluster.

    Parameters
    ----------
    fn : picklable callable (cloudpickle is used, so closures work too)
    address : str or None
        Scheduler address (``"tcp://host:8786"``); ``None`` starts a local
        cluster (``dask.distributed.Client()`` default). Ignored if ``client``
        is given.
    client : dask.distributed.Client, optional
        An existing client; it is not closed by this backend.
    n_chunks : int or None
        Tasks per call (contiguous chunks); default: the number of worker
        threads the scheduler reports at connection time (at least 1).
    batch : bool
        ``fn`` evaluates a whole chunk at once.
    """

    def __init__(self, fn, address: str | None = None, *, client=None,
                 n_chunks: int | None = None, batch: bool = False):
        super().__init__(fn, batch=batch)
        self._dd = _import_distributed()  # fail early, with a clear message
        self.address = address
        self._client = client
        self._own_client = client is None
        self.n_chunks = n_chunks

    def _ensure(self):
        if self._client is None:
            self._client = self._dd.Client(self.address)
        if self.n_chunks is None:
            try:
                threads = sum(self._client.nthreads().values())
            except Exception:  # pragma: no cover - defensive
                threads = 1
            self.n_chunks = max(1, int(threads))
        return self._client

    @property
    def workers(self) -> int:
        self._ensure()
        assert self.n_chunks is not None  # set by _ensure()
        return int(self.n_chunks)

    def __enter__(self):
        self._ensure()
        return self

    def __call__(self, X) -> np.ndarray:
        e = self._empty(X)
        if e is not None:
            return e
        client = self._ensure()
        chunks = _split(X, self.n_chunks)
        futures = [client.submit(_eval_chunk, self.fn, c, self.batch, pure=False)
                   for c in chunks]
        return np.concatenate(client.gather(futures))

    def close(self):
        if self._client is not None and self._own_client:
            self._client.close()
            self._client = None


def make_backend(fn, *, workers: int | None = 1, cluster: str | None = None,
                 batch: bool = False, **kwargs):
    """Pick a backend the way a CLI would: ``cluster`` address -> Dask,
    ``workers > 1`` (or ``None`` = all cores) -> process pool, else serial."""
    if cluster:
        return DaskBackend(fn, cluster, batch=batch, **kwargs)
    if workers is None or int(workers) > 1:
        return ProcessPoolBackend(fn, workers, batch=batch, **kwargs)
    return SerialBackend(fn, batch=batch)
