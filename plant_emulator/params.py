"""Plant parameters: frozen dataclasses (SI units) and their flat float64 layout for the kernel.

The compiled kernel takes one flat ``np.ndarray`` built by :func:`pack_plant`; the
index constants below are its layout. Nothing is frozen at module level: every
simulation passes its own parameter vector in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

#: Motor/joint parameters, each either one value for both joints or one per joint.
MOTOR_PARAMETERS = ("R", "Kb", "L", "J", "B", "r", "K", "Km")
LINK_PARAMETERS = ("l1", "l2", "m1", "m2", "g")


@dataclass(frozen=True)
class MotorParams:
    """Per-joint actuator and joint-spring parameters (index 0 = joint 1)."""

    R: tuple[float, float] = (1.26, 1.26)  # armature resistance, ohm
    Kb: tuple[float, float] = (0.26, 0.26)  # back-emf constant, V s/rad
    L: tuple[float, float] = (0.001, 0.001)  # armature inductance, H
    J: tuple[float, float] = (0.0002, 0.0002)  # rotor inertia, kg m^2
    B: tuple[float, float] = (0.001, 0.001)  # rotor viscous friction, N m s/rad
    r: tuple[float, float] = (0.01, 0.01)  # gear ratio (link/rotor)
    K: tuple[float, float] = (500.0, 500.0)  # joint stiffness, N m/rad
    Km: tuple[float, float] = (0.26, 0.26)  # torque constant, N m/A


@dataclass(frozen=True)
class LinkParams:
    """Two-link arm with point masses at the link ends."""

    l1: float = 1.0  # m
    l2: float = 1.0  # m
    m1: float = 10.0  # kg
    m2: float = 8.0  # kg
    g: float = 9.8  # m/s^2


@dataclass(frozen=True)
class VoltagePulse:
    """Periodic pulse added to each motor voltage (after the drive saturation)."""

    amplitude: float = 0.0  # V
    period: float = 2.0  # s
    delay: float = 0.7  # s
    width: float = 0.3  # fraction of the period


@dataclass(frozen=True)
class TorqueDisturbance:
    """tau_d_i = cos_amplitude_i cos(omega t) + sin_amplitude_i sin(omega t), N m."""

    cos_amplitude: tuple[float, float] = (0.0, 0.0)
    sin_amplitude: tuple[float, float] = (0.0, 0.0)
    omega: float = 5.0  # rad/s


@dataclass(frozen=True)
class Envelope:
    """Operating envelope: a state outside it ends a run as diverged (tuning penalty)."""

    theta_abs_max: float = 8.0  # rad
    theta_m_abs_max: float = 2048.0  # rad
    current_abs_max: float = 500.0  # A (the sensor saturates at +-64 A before this)


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant kernel needs, in SI units."""

    motor: MotorParams = field(default_factory=MotorParams)
    links: LinkParams = field(default_factory=LinkParams)
    u_max: float = 40.0  # drive voltage saturation, V
    voltage_pulse: VoltagePulse = field(default_factory=VoltagePulse)
    tau_d: TorqueDisturbance = field(default_factory=TorqueDisturbance)
    envelope: Envelope = field(default_factory=Envelope)
    #: factors applied to the true plant only (case 3): parameter name -> factor
    scale: dict[str, float] = field(default_factory=dict)
    #: "zero", "equilibrium" (static equilibrium at theta = 0) or 10 explicit state values
    initial_state: str | tuple[float, ...] = "zero"

    def effective(self) -> PlantParams:
        """The plant actually simulated: ``scale`` applied (and then cleared)."""
        if not self.scale:
            return self
        return replace(self.scaled(self.scale), scale={})

    def x0(self) -> np.ndarray:
        """Initial state (10,) of the effective plant."""
        eff = self.effective()
        if isinstance(self.initial_state, str):
            if self.initial_state == "zero":
                return np.zeros(N_STATES)
            if self.initial_state == "equilibrium":
                return static_equilibrium(eff, (0.0, 0.0))
            raise ValueError(f"initial_state: unknown value {self.initial_state!r}")
        x = np.asarray(self.initial_state, dtype=float)
        if x.shape != (N_STATES,):
            raise ValueError(f"initial_state: needs {N_STATES} values, got {x.size}")
        return x

    def scaled(self, factors: dict[str, float]) -> PlantParams:
        """Return a copy with the named motor/link parameters multiplied by their factor."""
        motor = {}
        links = {}
        for name, factor in factors.items():
            if name in MOTOR_PARAMETERS:
                value = getattr(self.motor, name)
                motor[name] = (value[0] * factor, value[1] * factor)
            elif name in LINK_PARAMETERS:
                links[name] = getattr(self.links, name) * factor
            else:
                raise KeyError(name)
        return replace(
            self, motor=replace(self.motor, **motor), links=replace(self.links, **links)
        )


# ---- flat layout ---------------------------------------------------------------------
_MOTOR_BASE = {name: 2 * i for i, name in enumerate(MOTOR_PARAMETERS)}
P_R, P_KB, P_L, P_J, P_B, P_GEAR, P_K, P_KM = (_MOTOR_BASE[n] for n in MOTOR_PARAMETERS)
P_L1, P_L2, P_M1, P_M2, P_G = range(16, 21)
P_UMAX = 21
P_PULSE_AMP, P_PULSE_PERIOD, P_PULSE_DELAY, P_PULSE_WIDTH = range(22, 26)
P_TAU_COS = 26  # two entries
P_TAU_SIN = 28  # two entries
P_TAU_OMEGA = 30
P_ENV_THETA, P_ENV_THETA_M, P_ENV_CURRENT = range(31, 34)
N_PLANT_PARAMS = 34

#: State layout: [theta1, theta2, dtheta1, dtheta2, theta_m1, theta_m2, dtheta_m1, dtheta_m2, Ia1, Ia2]
X_THETA, X_DTHETA, X_THETA_M, X_DTHETA_M, X_IA = 0, 2, 4, 6, 8
N_STATES = 10
STATE_NAMES = (
    "theta1", "theta2", "dtheta1", "dtheta2", "theta_m1", "theta_m2",
    "dtheta_m1", "dtheta_m2", "ia1", "ia2",
)


def pack_plant(params: PlantParams) -> np.ndarray:
    """Flatten the effective (scaled) ``params`` into the kernel's float64 parameter vector."""
    params = params.effective()
    p = np.zeros(N_PLANT_PARAMS)
    for name in MOTOR_PARAMETERS:
        p[_MOTOR_BASE[name] : _MOTOR_BASE[name] + 2] = getattr(params.motor, name)
    lk = params.links
    p[P_L1], p[P_L2], p[P_M1], p[P_M2], p[P_G] = lk.l1, lk.l2, lk.m1, lk.m2, lk.g
    p[P_UMAX] = params.u_max
    vp = params.voltage_pulse
    p[P_PULSE_AMP], p[P_PULSE_PERIOD] = vp.amplitude, vp.period
    p[P_PULSE_DELAY], p[P_PULSE_WIDTH] = vp.delay, vp.width
    p[P_TAU_COS : P_TAU_COS + 2] = params.tau_d.cos_amplitude
    p[P_TAU_SIN : P_TAU_SIN + 2] = params.tau_d.sin_amplitude
    p[P_TAU_OMEGA] = params.tau_d.omega
    env = params.envelope
    p[P_ENV_THETA], p[P_ENV_THETA_M], p[P_ENV_CURRENT] = (
        env.theta_abs_max, env.theta_m_abs_max, env.current_abs_max,
    )
    return p


def gravity(params: PlantParams, theta: np.ndarray) -> np.ndarray:
    """Gravity torque g(theta), N m."""
    lk = params.links
    c1 = math.cos(theta[0])
    c12 = math.cos(theta[0] + theta[1])
    return np.array(
        [
            lk.m2 * lk.l2 * lk.g * c12 + (lk.m1 + lk.m2) * lk.l1 * lk.g * c1,
            lk.m2 * lk.l2 * lk.g * c12,
        ]
    )


def static_equilibrium(params: PlantParams, theta: tuple[float, float]) -> np.ndarray:
    """State at rest at link angles ``theta``: r theta_m = theta + K^-1 g, Ia = r K (r theta_m - theta)/Km.

    Holding it needs the constant voltage u = R Ia (see :func:`equilibrium_voltage`).
    """
    th = np.asarray(theta, dtype=float)
    m = params.motor
    r, K, Km = np.array(m.r), np.array(m.K), np.array(m.Km)
    g = gravity(params, th)
    theta_m = (th + g / K) / r
    ia = r * g / Km
    x = np.zeros(N_STATES)
    x[X_THETA : X_THETA + 2] = th
    x[X_THETA_M : X_THETA_M + 2] = theta_m
    x[X_IA : X_IA + 2] = ia
    return x


def equilibrium_voltage(params: PlantParams, x_eq: np.ndarray) -> np.ndarray:
    """Voltage that holds the static equilibrium ``x_eq``, V."""
    return np.array(params.motor.R) * x_eq[X_IA : X_IA + 2]


def plant_field_names() -> list[str]:
    return [f.name for f in fields(PlantParams)]
