"""Progress display of a tuning study.

On a terminal: one line rewritten in place (``\\r``) at most every
``refresh`` seconds::

    pso trial 3/20  iter  45/100  best 0.1234 (study 0.1199)  96.1 ev/s  ETA 4m12s

Otherwise (a pipe, a log file, CI): a plain line every ``log_every`` seconds
and one per finished trial. Everything goes to ``stream`` (stderr by default)
so stdout keeps only the final summary.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds) or seconds < 0:
        return "--"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


class Progress:
    """Receives the study's events; renders a live line or periodic log lines."""

    def __init__(self, stream: TextIO | None = None, *, tty: bool | None = None,
                 refresh: float = 0.2, log_every: float = 5.0, clock=time.monotonic):
        self.stream = stream if stream is not None else sys.stderr
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty and isatty())
        self.tty = tty
        self.refresh = refresh
        self.log_every = log_every
        self.clock = clock
        self.total_evals = 0
        self.done_evals = 0
        self.trials_total: dict[str, int] = {}
        self.best: dict[str, Any] = {}
        self._width = 0
        self._last_draw = -math.inf
        self._t0: float | None = None
        self._trial: dict[str, Any] | None = None
        self._running_evals = 0  # evaluations of unfinished concurrent trials

    # -- study events -------------------------------------------------------------------
    def start(self, plan) -> None:
        """``plan``: list of ``(algo, trial, evaluations)`` still to run."""
        self.total_evals = sum(n for _, _, n in plan)
        self.done_evals = 0
        self._t0 = self.clock()
        self._last_draw = self._t0
        if not plan:
            self._write_line("nothing to run: every requested trial is already finished")
            return
        counts: dict[str, int] = {}
        for a, _, _ in plan:
            counts[a] = counts.get(a, 0) + 1
        what = ", ".join(f"{n} {a.upper()} trial(s)" for a, n in counts.items())
        self._write_line(f"running {what}: {self.total_evals} closed-loop evaluations")

    def set_trial_counts(self, counts: dict) -> None:
        self.trials_total = dict(counts)

    def begin_trial(self, algo: str, trial: int, iterations: int, budget: int) -> None:
        self._trial = dict(algo=algo, trial=trial, iterations=iterations, budget=budget,
                           nit=0, nfev=0, best=math.inf)

    def callback(self, partial) -> None:
        """Optimizer callback (after every iteration): never stops the run."""
        t = self._trial
        if t is None:
            return None
        t["nit"] = int(partial.nit)
        t["nfev"] = int(partial.nfev)
        t["best"] = float(partial.fun)
        self._show(self.clock())
        return None

    def concurrent(self, evals_running: int, trials_running: int) -> None:
        """Trials running side by side (:mod:`fjr_rt.tuning.pool`): ``evals_running``
        evaluations done so far by the unfinished ones."""
        self._trial = None
        self._running_evals = int(evals_running)
        self._show(self.clock(), f"{trials_running} trials running side by side  ")

    def end_trial(self, rec: dict) -> None:
        self.done_evals += int(rec["nfev"])
        self._running_evals = max(0, self._running_evals - int(rec["nfev"]))
        a = rec["algo"]
        self.best[a] = min(self.best.get(a, math.inf), float(rec["best_cf"]))
        self._trial = None
        g = rec["best_gains"]
        n = self.trials_total.get(a)
        of = f"/{n}" if n else ""
        self._write_line(
            f"{a} trial {rec['trial'] + 1}{of} done: CF {rec['best_cf']:.6g}  "
            f"kp={g['kp']:.6g} kd={g['kd']:.6g} ki={g['ki']:.6g}  "
            f"{rec['nfev']} evals in {rec['wall_time_s']:.1f} s "
            f"({rec['nfev'] / max(rec['wall_time_s'], 1e-9):.1f} ev/s)  "
            f"ETA {format_duration(self._eta(self.clock()))}")

    def close(self) -> None:
        self._clear()

    # -- rendering -------------------------------------------------------------------------
    def _evals_now(self) -> int:
        return self.done_evals + (self._trial["nfev"] if self._trial else self._running_evals)

    def _rate(self, now) -> float | None:
        el = now - self._t0 if self._t0 is not None else 0.0
        n = self._evals_now()
        return n / el if el > 0 and n > 0 else None

    def _eta(self, now) -> float | None:
        r = self._rate(now)
        if r is None:
            return None
        return max(0, self.total_evals - self._evals_now()) / r

    def _status(self, now) -> str:
        t = self._trial
        r = self._rate(now)
        rate = f"{r:.1f} ev/s" if r else "-- ev/s"
        if t is None:
            return f"{rate}  ETA {format_duration(self._eta(now))}"
        n = self.trials_total.get(t["algo"])
        of = f"/{n}" if n else ""
        study = self.best.get(t["algo"], math.inf)
        sb = f" (study {study:.6g})" if math.isfinite(study) else ""
        return (f"{t['algo']} trial {t['trial'] + 1}{of}  iter {t['nit']:>3d}/{t['iterations']}  "
                f"best {t['best']:.6g}{sb}  {rate}  ETA {format_duration(self._eta(now))}")

    def _show(self, now, prefix: str = "") -> None:
        """The status line, rewritten in place on a terminal (at most every ``refresh`` s),
        else a plain line every ``log_every`` s."""
        if self.tty:
            if now - self._last_draw >= self.refresh:
                self._draw(now, prefix)
        elif now - self._last_draw >= self.log_every:
            self._write_line(prefix + self._status(now))
            self._last_draw = now

    def _draw(self, now, prefix: str = "") -> None:
        line = prefix + self._status(now)
        pad = max(0, self._width - len(line))
        self.stream.write("\r" + line + " " * pad)
        self.stream.flush()
        self._width = len(line)
        self._last_draw = now

    def _clear(self) -> None:
        if self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0

    def _write_line(self, text: str) -> None:
        self._clear()
        self.stream.write(text + "\n")
        self.stream.flush()
