"""PNG figures equivalent to the paper's (Figs. 3-6, 9, 10-11), from a trace."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .sim import Trace  # noqa: E402

JOINT_COLORS = ("tab:blue", "tab:red")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def reference_figure(tr: Trace, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for j in (1, 2):
        ax.plot(tr["t"], tr[f"theta_d{j}"], color=JOINT_COLORS[j - 1], ls="--" if j == 2 else "-",
                label=f"θd{j}")
    ax.set(xlabel="t [s]", ylabel="rad", title="Desired trajectory (Fig. 3)")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


def tracking_figure(tr: Trace, path: Path, title: str) -> Path:
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for j in (1, 2):
        ax = axes[0, j - 1]
        ax.plot(tr["t"], tr[f"theta_d{j}"], "k--", lw=1, label="θd")
        ax.plot(tr["t"], tr[f"theta{j}"], color=JOINT_COLORS[j - 1], label="θ")
        ax.set(ylabel="rad", title=f"joint {j}")
        ax.legend(loc="upper left")
        ax.grid(alpha=0.3)
        ax = axes[1, j - 1]
        ax.plot(tr["t"], tr[f"E{j}"], color=JOINT_COLORS[j - 1])
        ax.set(xlabel="t [s]", ylabel="E = θd − θ [rad]")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def voltage_figure(tr: Trace, path: Path, title: str, zoom: tuple[float, float] = (10.0, 10.1)) -> Path:
    """Motor voltages over the run (left) and over a short window (right) where chattering shows."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 5), sharex="col", gridspec_kw={"width_ratios": [3, 1]})
    t = tr["t"]
    window = (t >= zoom[0]) & (t <= zoom[1])
    for j in (1, 2):
        for col, mask in ((0, slice(None)), (1, window)):
            ax = axes[j - 1, col]
            ax.plot(t[mask], tr[f"u{j}"][mask], color=JOINT_COLORS[j - 1], lw=0.6,
                    drawstyle="steps-post" if col else "default")
            ax.axhline(tr.config.controller.u_max, color="k", lw=0.6, ls=":")
            ax.axhline(-tr.config.controller.u_max, color="k", lw=0.6, ls=":")
            ax.grid(alpha=0.3)
        axes[j - 1, 0].set(ylabel=f"u{j} [V]")
    axes[0, 1].set_title(f"zoom {zoom[0]:g}–{zoom[1]:g} s")
    axes[1, 0].set_xlabel("t [s]")
    axes[1, 1].set_xlabel("t [s]")
    fig.suptitle(title)
    return _save(fig, path)


def adaptation_figure(tr: Trace, path: Path, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for j in (1, 2):
        ax.plot(tr["t"], tr[f"Theta_norm{j}"], color=JOINT_COLORS[j - 1], label=f"‖Θ{j}‖")
    ax.set(xlabel="t [s]", ylabel="‖Θ‖ [V]", title=title)
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


#: the paper's published case-2 gains (kp, kd, ki), the default of cases 2 and 3
PAPER_GAINS = (408.89, 246.98, 13.87)


def gains_label(tr: Trace) -> str:
    """Which gains a run used, for a figure title: the paper's, or the values themselves."""
    g = tr.config.controller.gains
    values = f"kp={g.kp:.5g} kd={g.kd:.5g} ki={g.ki:.5g}"
    return f"paper's gains {values}" if (g.kp, g.kd, g.ki) == PAPER_GAINS else f"gains {values}"


def case_figures(tr: Trace, case: int | None, out: Path) -> list[Path]:
    """The figure set of a case, named after the paper's figures; titles say which gains ran."""
    out.mkdir(parents=True, exist_ok=True)
    if case == 2:
        label = gains_label(tr)
        return [
            tracking_figure(tr, out / "fig9_tracking.png", f"Tracking, {label} (Fig. 9)"),
            voltage_figure(tr, out / "fig9b_voltages.png", f"Motor voltages, {label}"),
            adaptation_figure(tr, out / "fig9c_adaptation.png", f"Adaptive parameters, {label}"),
        ]
    if case == 3:
        label = gains_label(tr)
        return [
            tracking_figure(tr, out / "fig10_tracking.png", f"Tracking under disturbance, {label} (Fig. 10)"),
            voltage_figure(tr, out / "fig11_voltages.png", f"Motor voltages under disturbance, {label} (Fig. 11)"),
            adaptation_figure(tr, out / "fig11b_adaptation.png", f"Adaptive parameters under disturbance, {label}"),
        ]
    return [
        reference_figure(tr, out / "fig3_reference.png"),
        tracking_figure(tr, out / "fig4_tracking.png", "Tracking (Fig. 4)"),
        voltage_figure(tr, out / "fig5_voltages.png", "Motor voltages (Fig. 5)"),
        adaptation_figure(tr, out / "fig6_adaptation.png", "Adaptation of parameters (Fig. 6)"),
    ]
