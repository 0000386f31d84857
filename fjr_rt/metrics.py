"""Run metrics (pure functions of a trace): tracking, cost, effort, saturation, chattering."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Summary:
    """One-screen summary of a closed-loop run; per-joint values are (joint 1, joint 2)."""

    max_abs_error: tuple[float, float]  # max |E| = max |theta_d - theta|, rad
    cost: float  # CF = (1/T) int (E1^2 + E2^2) dt, rad^2
    max_abs_voltage: tuple[float, float]  # max |u|, V
    saturation_fraction: tuple[float, float]  # fraction of control periods with |u| = u_max
    chattering: tuple[float, float]  # total variation of u per second, V/s
    duration: float  # simulated time, s
    diverged: bool

    def as_dict(self) -> dict:
        return asdict(self)


def _pair(a: np.ndarray) -> tuple[float, float]:
    return (float(a[0]), float(a[1]))


def summarize(t: np.ndarray, error: np.ndarray, u: np.ndarray, cost: float, u_max: float,
              diverged: bool = False) -> Summary:
    """Summary from sampled time t (n,), errors E (n, 2) and commanded voltages u (n, 2)."""
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    tv = np.abs(np.diff(u, axis=0)).sum(axis=0)
    return Summary(
        max_abs_error=_pair(np.abs(error).max(axis=0)),
        cost=float(cost),
        max_abs_voltage=_pair(np.abs(u).max(axis=0)),
        saturation_fraction=_pair((np.abs(u) >= u_max * (1.0 - 1e-12)).mean(axis=0)),
        chattering=_pair(tv / duration if duration > 0 else np.zeros(2)),
        duration=duration,
        diverged=diverged,
    )


def format_summary(s: Summary, title: str = "") -> str:
    """Fixed-width text block of a summary."""
    lines = [title] if title else []
    lines += [
        f"  max |E|           joint 1 {s.max_abs_error[0]:9.4f} rad   joint 2 {s.max_abs_error[1]:9.4f} rad",
        f"  CF                {s.cost:9.5f} rad^2" + ("   (DIVERGED: penalty)" if s.diverged else ""),
        f"  max |u|           motor 1 {s.max_abs_voltage[0]:9.3f} V     motor 2 {s.max_abs_voltage[1]:9.3f} V",
        f"  saturated         motor 1 {100 * s.saturation_fraction[0]:8.2f} %     "
        f"motor 2 {100 * s.saturation_fraction[1]:8.2f} %",
        f"  chattering TV(u)  motor 1 {s.chattering[0]:9.1f} V/s   motor 2 {s.chattering[1]:9.1f} V/s",
        f"  duration          {s.duration:9.3f} s",
    ]
    return "\n".join(lines)
