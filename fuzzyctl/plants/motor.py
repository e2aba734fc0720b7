"""The armature-controlled DC motor of Example 3, in Python and as MuJoCo's dcmotor.

Paper (Section 6, Example 3), with tau the motor torque and u the armature voltage:

    M tau' + H tau = u - K_m q'        (M = 0.05, H = 0.5, K_m = 10)

:class:`DCMotor` is the Python layer: ``torque_rate`` is exactly the plant's x_3'
(:class:`fuzzyctl.plants.analytic.OneLinkArm`, the equation the analytic simulator integrates), and
``step`` advances tau over one physics step of length h holding u and q' at their
start-of-step values, exactly (no truncation error for that held input):

    tau_{k+1} = tau_k + (tau_inf - tau_k) (1 - exp(-h H / M)),   tau_inf = (u - K_m q') / H.

Its only error against the continuous equation is holding q' over the step (O(h)), as for
any zero-order-hold coupling to a physics step.

:func:`add_dcmotor` builds the equivalent built-in MuJoCo actuator. MuJoCo's dcmotor
(XMLreference, actuator/dcmotor) has winding current i as its activation,
L i' + R i = V - K l' and force K i. With tau = K i and V = u this is
(L/K) tau' + (R/K) tau = u - K q', i.e. the paper's model when

    K = K_m,   R = H K_m,   L = M K_m.

Measured in MuJoCo 4.0.1 (the XML reference does not spell it out; tests/test_motor.py
pins it), this actuator integrates i exactly as above (q' held at its start-of-step
value, time constant L / R = M / H) and is compiled with ``actearly``: the force applied
during step k is already K i_{k+1}. Stepping :class:`DCMotor` once per ``mj_step`` and
applying tau_{k+1} (not tau_k) through a torque actuator therefore reproduces MuJoCo's
dcmotor to round-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit

from fuzzyctl.core.taylor import INLINE, JIT
from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.plants.analytic import OneLinkArm


@njit(**INLINE)
def limited_voltage(params, voltage):
    """The armature voltage the amplifier delivers: ``voltage`` within +-its limit."""
    return min(max(voltage, -params[3]), params[3])


@njit(**INLINE)
def limited_torque(params, torque):
    """The torque the drive allows: within [params[4], params[5]] (its current limit
    times K_m, and what the actuator applies: its ctrlrange, forcerange / gain)."""
    return min(max(torque, params[4]), params[5])


@njit(**INLINE)
def motor_step(params, torque, voltage, velocity):
    """tau one physics step later, exact for u and q' held (module docstring), with the
    voltage and torque limits; params = [K_m, H, 1 - exp(-h H / M), V_max, tau_min,
    tau_max] (:meth:`DCMotor.kernel`)."""
    target = (limited_voltage(params, voltage) - params[0] * velocity) / params[1]
    return limited_torque(params, torque + (target - torque) * params[2])


@njit(**JIT)
def _motor_step(params, torque, voltage, velocity):
    return motor_step(params, torque, voltage, velocity)


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"DCMotor.{name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class DCMotor:
    """M tau' + H tau = u - K_m q' (Example 3); tau in N m, u in V, q' in rad/s.

    Limits, as a real drive has them (None: none, the paper's model): ``voltage_limit``
    (V): the amplifier delivers at most +-this armature voltage, u plus any input
    disturbance; ``torque_limit`` (N m): the drive's current limit times K_m, the motor
    torque (the state x_3 the law measures) stays within +-this. They act inside the
    motor model, so the state saturates; the law's u is not clipped.
    """

    inductance: float = 0.05  # M, armature inductance (V s / (N m))
    resistance: float = 0.5  # H, armature resistance (V / (N m))
    back_emf: float = 10.0  # K_m, back-EMF constant (V s / rad)
    voltage_limit: float | None = None  # V_max (V)
    torque_limit: float | None = None  # tau_max = K_m i_max (N m)

    def __post_init__(self) -> None:
        _positive("inductance", self.inductance)
        _positive("resistance", self.resistance)
        _positive("back_emf", self.back_emf)
        for name in ("voltage_limit", "torque_limit"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name))

    @classmethod
    def from_plant(cls, plant: OneLinkArm) -> DCMotor:
        """The motor of an Example 3 plant (its M, H, K_m)."""
        return cls(
            inductance=plant.inductance, resistance=plant.resistance, back_emf=plant.back_emf
        )

    @property
    def time_constant(self) -> float:
        """Electrical time constant M / H (s)."""
        return self.inductance / self.resistance

    def steady_torque(self, *, voltage: float, velocity: float) -> float:
        """tau_inf = (u - K_m q') / H, where tau settles for constant u and q'."""
        return (voltage - self.back_emf * velocity) / self.resistance

    def torque_rate(self, *, torque: float, voltage: float, velocity: float) -> float:
        """tau' = (u - H tau - K_m q') / M (Example 3's x_3')."""
        return (voltage - self.resistance * torque - self.back_emf * velocity) / self.inductance

    def step(self, *, torque: float, voltage: float, velocity: float, dt: float) -> float:
        """tau after ``dt`` s, exact for u and q' held constant over the step.

        Raises:
            ConfigError: ``dt`` is not a finite number >= 0.
        """
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ConfigError(f"dt must be a finite number >= 0 (seconds), got {dt!r}")
        return float(_motor_step(self.kernel(dt), float(torque), float(voltage),
                                 float(velocity)))

    def kernel(self, dt: float, torque_range: tuple[float, float] | None = None
               ) -> np.ndarray:
        """[K_m, H, 1 - exp(-dt H / M), V_max, tau_min, tau_max]: the motor over steps of
        ``dt`` s, for :func:`motor_step`; the torque range is +-``torque_limit`` narrowed
        to ``torque_range`` (what the actuator applies) when given; inf for none."""
        inf = math.inf
        volts = inf if self.voltage_limit is None else float(self.voltage_limit)
        top = inf if self.torque_limit is None else float(self.torque_limit)
        low, high = -top, top
        if torque_range is not None:
            low, high = max(low, float(torque_range[0])), min(high, float(torque_range[1]))
        if not low <= 0.0 <= high:
            raise ConfigError(f"the motor's torque range [{low}, {high}] must contain 0")
        return np.array([self.back_emf, self.resistance, -math.expm1(-dt / self.time_constant),
                         volts, low, high])

    def mujoco_parameters(self) -> dict[str, float]:
        """MuJoCo dcmotor parameters: K = K_m, R = H K_m, L = M K_m."""
        return {
            "motorconst": self.back_emf,
            "resistance": self.resistance * self.back_emf,
            "inductance": self.inductance * self.back_emf,
        }


def add_dcmotor(
    spec: mujoco.MjSpec,
    *,
    joint: str,
    motor: DCMotor,
    name: str = "joint_voltage",
) -> mujoco.MjsActuator:
    """Add MuJoCo's built-in dcmotor actuator ``name`` on hinge ``joint``, equal to ``motor``.

    ctrl is the armature voltage u (V), unlimited; the activation (``data.act``) is the
    winding current i = tau / K_m; ``data.actuator_force`` is tau. Gear 1.

    Raises:
        ModelError: the spec has no joint ``joint`` (the message lists its joints), or
            already has an actuator called ``name``.
    """
    if spec.joint(joint) is None:
        joints = [j.name for j in spec.joints]
        raise ModelError(f"spec has no joint named {joint!r}; its joints are {joints}")
    if spec.actuator(name) is not None:
        actuators = [a.name for a in spec.actuators]
        raise ModelError(
            f"spec already has an actuator named {name!r} (actuators {actuators}); pass another "
            "name, or delete it first with spec.delete(spec.actuator(name))"
        )
    params = motor.mujoco_parameters()
    actuator = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    actuator.set_to_dcmotor(
        motorconst=[params["motorconst"], params["motorconst"]],
        resistance=params["resistance"],
        inductance=[params["inductance"], 0.0],
    )
    return actuator
