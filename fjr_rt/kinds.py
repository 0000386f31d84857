"""The controller kinds and the controller parameter vector: the one definition.

Everything else derives from the two tables here: the config's choice of ``controller.kind``
(:mod:`fjr_rt.config`), the kernel's integer codes and vector layout (:mod:`fjr_rt.controller`),
the packing of a config into that vector (:func:`fjr_rt.sim.pack_controller`), the tunable
parameter names of :mod:`fjr_rt.batch` and the parameters :mod:`fjr_rt.compare` reports per kind.

Adding a controller kind: one :class:`Kind` row in :data:`KINDS` (and a :class:`Param` row per
new parameter, with its field in :class:`fjr_rt.config.ControllerConfig`), then the law's branch
in :func:`fjr_rt.controller.controller_step_inplace`. Pure data: no numba, no numpy.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Kind:
    """One controller kind: its config name, the kernel's integer code, its own parameters."""

    name: str
    code: int
    own: tuple[str, ...]  # parameters of this law beyond the outer PID (tuned/reported by fjr-compare)
    summary: str


@dataclass(frozen=True)
class Param:
    """One entry of the controller parameter vector.

    ``path``: the field in ControllerConfig (``("gains", "kp")`` for nested); None for a
    derived entry (the low-pass coefficients, packed from a cut-off frequency).
    ``tunable``: may be set per row by :mod:`fjr_rt.batch` (and so tuned by fjr-compare).
    """

    name: str
    index: int
    path: tuple[str, ...] | None
    tunable: bool = False
    unit: str = ""


# ---- kinds (codes are what the compiled law branches on) ----------------------------------
KIND_AFC = 0
KIND_CASCADE_PD = 1
KIND_FBL = 2
KIND_AFC_FF = 3

KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("afc", KIND_AFC, ("gamma1",),
         "adaptive fuzzy inner loop (docs/model.md §3), the paper's controller"),
    Kind("cascade_pd", KIND_CASCADE_PD, ("inner_kp", "inner_kd"),
         "PD voltage loop on the rotor-angle error"),
    Kind("fbl", KIND_FBL, ("fbl_alpha",),
         "feedback-linearizing law (12) with the nominal motor model"),
    Kind("afc_ff", KIND_AFC_FF, ("gamma1", "leakage", "theta_box"),
         "ours: adaptive fuzzy inner loop, link-unit outer PID with reference (and optional gravity) "
         "feed-forward through the nominal gear, bounded adaptation, anti-windup"),
)}
KIND_NAMES: tuple[str, ...] = tuple(KINDS)
#: config name -> kernel code
CONTROLLER_KINDS: dict[str, int] = {k.name: k.code for k in KINDS.values()}

# ---- parameter vector layout ----------------------------------------------------------------
C_TS, C_KP, C_KD, C_KI, C_GAMMA1, C_KB, C_SIGMA, C_UMAX = range(8)
C_ALPHA_OUTER, C_ALPHA_INNER = 8, 9  # derivative low-pass coefficients exp(-2 pi fc Ts), 0 = raw
C_INNER_KP, C_INNER_KD = 10, 11  # cascade PD voltage loop gains, V/rad and V s/rad
C_R_NOM, C_L_NOM, C_FBL_ALPHA = 12, 13, 14  # feedback-linearizing law (12)
C_DELAY = 15  # extra periods of command latency (0 or 1), every kind (from simulation.command_delay)
# afc_ff: nominal gear ratio, sigma-modification (1/s), projection box (V, 0 = none),
# slew-rate limit (V/s, 0 = none), anti-windup flag (1 = conditional integration)
C_GEAR_NOM, C_LEAK, C_THETA_BOX, C_SLEW, C_ANTI_WINDUP = 16, 17, 18, 19, 20
# afc_ff gravity feed-forward with the nominal model: g1 = A cos(q1 + q2) + B cos q1,
# g2 = A cos(q1 + q2) (N m), spring stiffness K per joint (derived from the plant section); flag
C_GRAV_A, C_GRAV_B, C_K_NOM1, C_K_NOM2, C_GRAV_FF = 21, 22, 23, 24, 25
N_CONTROLLER_PARAMS = 26

PARAMS: tuple[Param, ...] = (
    Param("ts", C_TS, ("ts",), unit="s"),
    Param("kp", C_KP, ("gains", "kp"), True, "rotor rad per link rad"),
    Param("kd", C_KD, ("gains", "kd"), True, "rotor rad s per link rad"),
    Param("ki", C_KI, ("gains", "ki"), True, "rotor rad per link rad s"),
    Param("gamma1", C_GAMMA1, ("gamma1",), True),
    Param("kb_nominal", C_KB, ("kb_nominal",), unit="V s/rad"),
    Param("sigma", C_SIGMA, ("sigma",), True, "rad"),
    Param("u_max", C_UMAX, ("u_max",), unit="V"),
    Param("alpha_outer", C_ALPHA_OUTER, None),  # from derivative_cutoff_hz
    Param("alpha_inner", C_ALPHA_INNER, None),  # from inner_derivative_cutoff_hz
    Param("inner_kp", C_INNER_KP, ("inner_kp",), True, "V/rad"),
    Param("inner_kd", C_INNER_KD, ("inner_kd",), True, "V s/rad"),
    Param("r_nominal", C_R_NOM, ("r_nominal",), True, "ohm"),
    Param("l_nominal", C_L_NOM, ("l_nominal",), True, "H"),
    Param("fbl_alpha", C_FBL_ALPHA, ("fbl_alpha",), True, "1/s"),
    Param("command_delay", C_DELAY, None),  # from simulation.command_delay
    Param("gear_nominal", C_GEAR_NOM, ("gear_nominal",)),
    Param("leakage", C_LEAK, ("leakage",), True, "1/s"),
    Param("theta_box", C_THETA_BOX, ("theta_box",), True, "V"),
    Param("slew_rate", C_SLEW, ("slew_rate",), True, "V/s"),
    Param("anti_windup", C_ANTI_WINDUP, None),  # 1.0 if controller.anti_windup
    Param("gravity_a", C_GRAV_A, None),  # m2 l2 g of the nominal plant
    Param("gravity_b", C_GRAV_B, None),  # (m1 + m2) l1 g of the nominal plant
    Param("k_nominal1", C_K_NOM1, None),  # K of the nominal plant, joint 1
    Param("k_nominal2", C_K_NOM2, None),
    Param("gravity_feedforward", C_GRAV_FF, None),  # 1.0 if controller.gravity_feedforward
)
PARAMS_BY_NAME: dict[str, Param] = {p.name: p for p in PARAMS}

#: the outer PID's gains, common to every kind
OUTER_GAINS: tuple[str, ...] = ("kp", "kd", "ki")


def kind_code(name: str) -> int:
    """The kernel's integer code of controller kind ``name`` (KeyError names the kinds)."""
    try:
        return CONTROLLER_KINDS[name]
    except KeyError:
        raise KeyError(f"unknown controller kind {name!r} (expected one of: {', '.join(KIND_NAMES)})") from None


def reported_parameters(kind: str) -> tuple[str, ...]:
    """The parameters fjr-compare reports (and tunes by default) for ``kind``: the outer PID, then its own."""
    return OUTER_GAINS + KINDS[kind].own


def _check() -> None:
    indices = [p.index for p in PARAMS]
    assert len(set(indices)) == len(indices) and max(indices) < N_CONTROLLER_PARAMS
    assert len({k.code for k in KINDS.values()}) == len(KINDS)
    for k in KINDS.values():
        assert all(PARAMS_BY_NAME[n].tunable for n in k.own), k.name


_check()
