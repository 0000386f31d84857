"""Concurrent trials: the populations of several optimizer runs evaluated as one batch.

One PSO iteration of the paper's study is 20 closed loops: on 2 cores that is two SIMD
blocks of 10 rows, each padded to :data:`fjr_rt.sim.SIMD_LANES` lanes. Running the trials of
a study side by side fills the blocks: every optimizer runs in its own thread (pure Python
between evaluations) and hands its population to the calling thread, which evaluates the
populations of all running trials in one call of the objective and hands each its slice.

A row's cost does not depend on the batch it is evaluated in (:func:`fjr_rt.sim.batch_kernel`),
and each trial keeps its own random generator, so every trial gets exactly the numbers it
gets when run alone (``tests/test_tune.py`` compares them).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np


class Aborted(Exception):
    """The study was interrupted (Ctrl-C, SIGTERM) or another trial failed."""


class TrialObjective:
    """One trial's view of the pooled objective (the optimizers call it like the objective)."""

    def __init__(self, pool: PooledObjective, tid: int) -> None:
        self._pool = pool
        self._tid = tid
        self.n_diverged = 0

    @property
    def workers(self) -> int:
        return self._pool.objective.workers

    def __call__(self, X) -> np.ndarray:
        from ..sim import DIVERGED_COST

        c = self._pool.request(self._tid, np.atleast_2d(np.asarray(X, dtype=float)))
        self.n_diverged += int(np.count_nonzero(c >= DIVERGED_COST))
        return c


class PooledObjective:
    """Runs ``jobs`` (callables taking a :class:`TrialObjective`) in threads; :meth:`serve`
    evaluates their requests in the calling thread, one batch per round."""

    def __init__(self, objective: Any) -> None:
        self.objective = objective
        self._cv = threading.Condition()
        self._requests: dict[int, np.ndarray] = {}
        self._results: dict[int, np.ndarray] = {}
        self._running = 0
        self._abort: BaseException | None = None
        self.batches = 0

    def request(self, tid: int, X: np.ndarray) -> np.ndarray:
        with self._cv:
            if self._abort is not None:
                raise Aborted(str(self._abort))
            self._requests[tid] = X
            self._cv.notify_all()
            while tid not in self._results:
                if self._abort is not None:
                    raise Aborted(str(self._abort))
                self._cv.wait(0.5)
            return self._results.pop(tid)

    def serve(self, jobs: list[Callable[[TrialObjective], Any]],
              on_done: Callable[[int, Any], None]) -> None:
        """Run every job to its end; ``on_done(i, result)`` is called in this thread as job i
        finishes. An exception in a job (or a KeyboardInterrupt here) stops every job and is
        raised after the finished ones were reported."""
        done: list[tuple[int, Any]] = []
        failed: list[BaseException] = []

        def run(i: int, job) -> None:
            try:
                result = job(TrialObjective(self, i))
            except Aborted:
                result = None
            except BaseException as exc:  # noqa: BLE001 - handed to the serving thread
                with self._cv:
                    failed.append(exc)
                    if self._abort is None:
                        self._abort = exc
                    self._running -= 1
                    self._cv.notify_all()
                return
            with self._cv:
                if result is not None:
                    done.append((i, result))
                self._running -= 1
                self._cv.notify_all()

        threads = [threading.Thread(target=run, args=(i, job), name=f"fjr-trial-{i}", daemon=True)
                   for i, job in enumerate(jobs)]
        self._running = len(threads)
        for t in threads:
            t.start()
        try:
            while True:
                with self._cv:
                    while not (done or (self._running and len(self._requests) == self._running)
                               or self._running == 0):
                        self._cv.wait(0.5)
                    finished, done[:] = list(done), []
                    batch = sorted(self._requests.items()) if (
                        self._running and len(self._requests) == self._running) else []
                    if batch:
                        self._requests.clear()
                    running = self._running
                for i, result in finished:
                    on_done(i, result)
                if failed:
                    raise failed[0]
                if batch:
                    X = np.vstack([x for _, x in batch])
                    c = np.asarray(self.objective(X), dtype=float)
                    self.batches += 1
                    with self._cv:
                        at = 0
                        for tid, x in batch:
                            self._results[tid] = c[at:at + len(x)]
                            at += len(x)
                        self._cv.notify_all()
                elif running == 0:
                    break
        except BaseException as exc:
            with self._cv:
                if self._abort is None:
                    self._abort = exc
                self._cv.notify_all()
            for t in threads:
                t.join(timeout=5.0)
            raise
