"""Verification of the fixed-step closed loop against a tight-tolerance stiff reference.

The reference closed loop is the offline loop of :mod:`fjr_rt.sim` with the plant kernel
replaced by scipy ``solve_ivp`` (:func:`plant_emulator.reference.integrate_period`, an
independent numpy formulation of docs/model.md §1) over every control period. Everything else is
the very same code: the controller (:func:`fjr_rt.controller.controller_step`), the sensor
model (:func:`fjr_rt.sim.measure`), the command on the bus (:func:`fjr_rt.sim.command_on_bus`)
and the zero-order hold. The cost is accumulated exactly as the kernel does (rectangle rule on
the samples t_0 .. t_{N-1}).

    python -m fjr_rt.verify                      # open loop + cases 1 and 2, 20 s (~15 min)
    python -m fjr_rt.verify --duration 1 --cases 1 --no-open-loop

Prints max |dtheta|, max |du| and relative dCF per case, with and without the quantization.
The closed-loop reference defaults to LSODA (rtol 1e-9, atol 1e-12; docs/model.md §1 asks for Radau
or LSODA at rtol <= 1e-9): it agrees with Radau to ~1e-9 rad here and is ~10x faster. The open
loop uses Radau at rtol 1e-10 as the issue asks.
Not a test (a 20 s reference run is 20 000 solver calls); tests/test_closed_loop.py runs a
short horizon of the same comparison.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from dataclasses import dataclass

import numpy as np

from plant_emulator.reference import integrate_period
from plant_emulator.sensors import command_on_bus, measure, quantization_table

from .config import Config, load_config
from .controller import initial_state, trajectory
from .kinds import kind_code
from .sim import n_steps, pack_controller, simulate


@dataclass(frozen=True)
class ReferenceRun:
    """Samples at t_k of the reference closed loop (same layout as the kernel's trace)."""

    t: np.ndarray  # (n,)
    theta: np.ndarray  # (n, 2) true link angles
    u: np.ndarray  # (n, 2) command as on the bus
    cost: float  # CF, same rule as the kernel
    seconds: float  # wall time


def with_duration(cfg: Config, duration: float | None = None, quantize: bool | None = None) -> Config:
    sim = cfg.simulation
    if duration is not None:
        sim = dataclasses.replace(sim, duration=duration)
    if quantize is not None:
        sim = dataclasses.replace(sim, quantize=quantize)
    return dataclasses.replace(cfg, simulation=sim)


def reference_closed_loop(cfg: Config, method: str = "LSODA", rtol: float = 1e-9,
                          atol: float = 1e-12, advance=None) -> ReferenceRun:
    """Closed loop of ``cfg`` with solve_ivp per control period (zero-order hold).

    ``advance(x, u_bus, t, ts) -> x`` replaces the plant step (default: solve_ivp with
    ``method``, ``rtol``, ``atol``); with the kernel's RK4 it must reproduce
    :func:`fjr_rt.sim.simulate` exactly, which shows the loop around the plant is the same.
    """
    if advance is None:
        def advance(x, u, t, dt):
            return integrate_period(plant, x, u, t, dt, method=method, rtol=rtol, atol=atol)
    start = time.perf_counter()
    plant = cfg.plant
    cp = pack_controller(cfg)
    kind = kind_code(cfg.controller.kind)
    ts = cfg.controller.ts
    steps = n_steps(cfg)
    q = quantization_table()
    quant = cfg.simulation.quantize
    amp = np.array(cfg.simulation.trajectory.amplitude, dtype=float)
    hp = cfg.simulation.trajectory.half_period
    x = plant.x0().astype(float).copy()
    st = initial_state()
    theta, theta_m, ia = np.empty(2), np.empty(2), np.empty(2)
    theta_d = np.empty(2)
    u_bus = np.empty(2)
    t_out = np.empty(steps + 1)
    th_out = np.empty((steps + 1, 2))
    u_out = np.empty((steps + 1, 2))
    acc = 0.0
    for k in range(steps + 1):
        t = k * ts
        theta_d[0] = trajectory(t, amp[0], hp)
        theta_d[1] = trajectory(t, amp[1], hp)
        measure(x, q, quant, theta, theta_m, ia)
        u, st, _ = controller_step(kind, st, theta, theta_m, ia, theta_d, cp)
        command_on_bus(u, q, quant, u_bus)
        t_out[k] = t
        th_out[k] = x[0:2]
        u_out[k] = u_bus
        if k == steps:
            break
        e1 = float(theta_d[0] - x[0])
        e2 = float(theta_d[1] - x[1])
        acc += ts * (e1 * e1 + e2 * e2)  # same expression and order as the kernel
        x = advance(x, u_bus.copy(), t, ts)
    return ReferenceRun(t_out, th_out, u_out, acc / (steps * ts), time.perf_counter() - start)


# the controller step is imported late so that ``controller_step`` is the compiled function
from .controller import controller_step  # noqa: E402


@dataclass(frozen=True)
class Agreement:
    case: int
    duration: float
    quantize: bool
    max_dtheta: float  # rad
    max_du: float  # V
    cf_kernel: float
    cf_reference: float
    first_diverging_t: float  # first sample where |du| > 1e-6 V (nan if none)
    reference_seconds: float

    @property
    def rel_dcf(self) -> float:
        return abs(self.cf_kernel - self.cf_reference) / abs(self.cf_reference)


def compare_closed_loop(cfg: Config, case: int = 0, method: str = "LSODA", rtol: float = 1e-9,
                        atol: float = 1e-12) -> Agreement:
    """Run ``cfg`` with the kernel and with the reference; pointwise and cost agreement."""
    tr = simulate(cfg)
    if tr.diverged:
        raise RuntimeError("kernel run diverged")
    ref = reference_closed_loop(cfg, method=method, rtol=rtol, atol=atol)
    d_theta = np.abs(tr.pair("theta") - ref.theta)
    d_u = np.abs(tr.pair("u") - ref.u)
    off = np.nonzero(d_u.max(axis=1) > 1e-6)[0]
    return Agreement(
        case=case, duration=cfg.simulation.duration, quantize=cfg.simulation.quantize,
        max_dtheta=float(d_theta.max()), max_du=float(d_u.max()), cf_kernel=tr.cost,
        cf_reference=ref.cost, first_diverging_t=float(tr["t"][off[0]]) if off.size else float("nan"),
        reference_seconds=ref.seconds,
    )


def open_loop_agreement(segment: float = 1.0, duration: float = 20.0):
    """The open-loop comparison of tests/test_plant.py (nominal plant, steps and a sinusoid)."""
    from plant_emulator.dynamics import rk4_period
    from plant_emulator.params import PlantParams, pack_plant

    params = PlantParams()
    ts = Config().controller.ts
    substeps = Config().simulation.substeps
    p = pack_plant(params)
    x = params.x0().copy()
    xr = x.copy()
    worst_theta = worst_ia = 0.0
    for k in range(int(round(duration / segment))):
        t = k * segment
        step = 8.0 if t < 5.0 else (-4.0 if t < 10.0 else (45.0 if t < 11.0 else 3.0))
        u = np.array([step, 6.0 * np.sin(2.0 * np.pi * t / 8.0) + 2.0])
        for i in range(int(round(segment / ts))):
            rk4_period(x, u, t + i * ts, ts, substeps, p)
        xr = integrate_period(params, xr, u, t, segment, method="Radau", rtol=1e-10, atol=1e-12)
        worst_theta = max(worst_theta, float(np.abs(x[0:2] - xr[0:2]).max()))
        worst_ia = max(worst_ia, float(np.abs(x[8:10] - xr[8:10]).max()))
    return worst_theta, worst_ia


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fjr_rt.verify", description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, nargs="+", default=[1, 2], choices=(1, 2, 3))
    ap.add_argument("--duration", type=float, default=20.0, help="closed-loop horizon, s")
    ap.add_argument("--method", default="LSODA", choices=("Radau", "LSODA", "BDF"))
    ap.add_argument("--rtol", type=float, default=1e-9)
    ap.add_argument("--atol", type=float, default=1e-12)
    ap.add_argument("--no-open-loop", action="store_true")
    ap.add_argument("--no-unquantized", action="store_true",
                    help="skip the second run without sensor/command quantization")
    args = ap.parse_args(argv)
    if not args.no_open_loop:
        t0 = time.perf_counter()
        d_theta, d_ia = open_loop_agreement()
        print(f"open loop, 20 s, Radau rtol 1e-10: max |dtheta| = {d_theta:.2e} rad, "
              f"max |dIa| = {d_ia:.2e} A   ({time.perf_counter() - t0:.0f} s)")
    print(f"closed loop, {args.duration:g} s, reference {args.method} rtol {args.rtol:g} "
          f"atol {args.atol:g} per control period")
    print(f"{'case':>4} {'quant':>5} {'max|dtheta| rad':>16} {'max|du| V':>10} {'CF kernel':>11} "
          f"{'CF ref':>11} {'rel dCF':>9} {'first du>1uV':>12} {'ref time':>9}")
    for case in args.cases:
        for quant in (True,) if args.no_unquantized else (True, False):
            cfg = with_duration(load_config(case=case), args.duration, quant)
            a = compare_closed_loop(cfg, case, method=args.method, rtol=args.rtol, atol=args.atol)
            print(f"{case:>4} {'yes' if quant else 'no':>5} {a.max_dtheta:16.2e} {a.max_du:10.3g} "
                  f"{a.cf_kernel:11.6f} {a.cf_reference:11.6f} {a.rel_dcf:9.2e} "
                  f"{a.first_diverging_t:11.3f}s {a.reference_seconds:8.0f}s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
