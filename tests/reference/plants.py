"""Reference Section 6 plants (Eq. 18), f_i and g_i written once for floats and jets.

    x_i' = f_i(x_1..x_i) + g_i(x_1..x_i) x_{i+1} + D_i(t, x),   x_n' = f_n + g_n u + D_n

Indices i are 0-based (the paper's i - 1). The parameters and their names are the
library's (``reference_plant`` copies them from a library plant).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .jet import cos, exp, sin


class Plant:
    order: int = 0

    def f(self, i, x):
        raise NotImplementedError

    def g(self, i, x):
        raise NotImplementedError

    def disturbance(self, t, x) -> np.ndarray:
        return np.zeros(self.order)

    def dynamics(self, t, x, u) -> np.ndarray:
        n = self.order
        drive = [x[i + 1] for i in range(n - 1)] + [u]
        xdot = np.array([float(self.f(i, x) + self.g(i, x) * drive[i]) for i in range(n)])
        return xdot + self.disturbance(t, x)


@dataclass(frozen=True)
class CartPole(Plant):
    """Ex. 1: x_2' = [g sin x_1 - m l x_2^2 cos x_1 sin x_1 / (m_c + m)] / den
    + [cos x_1 / (m_c + m)] / den (u + D), den = l (4/3 - m cos^2 x_1 / (m_c + m))."""

    gravity: float = 9.8
    cart_mass: float = 1.0
    pole_mass: float = 0.1
    half_length: float = 0.5
    disturbance_amplitude: float = 0.01
    disturbance_frequency: float = 5.0
    order = 2

    def den(self, x):
        total = self.cart_mass + self.pole_mass
        return (4.0 / 3.0 - cos(x[0]) * cos(x[0]) * (self.pole_mass / total)) * self.half_length

    def f(self, i, x):
        if i == 0:
            return x[0] * 0.0
        total = self.cart_mass + self.pole_mass
        top = sin(x[0]) * self.gravity - x[1] * x[1] * cos(x[0]) * sin(x[0]) * (
            self.pole_mass * self.half_length / total)
        return top / self.den(x)

    def g(self, i, x):
        if i == 0:
            return x[0] * 0.0 + 1.0
        return cos(x[0]) * (1.0 / (self.cart_mass + self.pole_mass)) / self.den(x)

    def disturbance(self, t, x):
        d = self.disturbance_amplitude * np.sin(self.disturbance_frequency * t)
        return np.array([0.0, float(self.g(1, x)) * d])


@dataclass(frozen=True)
class SecondOrderSystem(Plant):
    """Ex. 2: x_1' = x_1 e^{-x_1/2} + (1 + x_1^2) x_2 + sin x_1,
    x_2' = x_1 x_2^2 + (3 + cos(x_1 x_2)) u + 2 x_1 sin t (disturbances times the scale)."""

    disturbance_scale: float = 1.0
    order = 2

    def f(self, i, x):
        return x[0] * exp(x[0] * -0.5) if i == 0 else x[0] * x[1] * x[1]

    def g(self, i, x):
        return x[0] * x[0] + 1.0 if i == 0 else cos(x[0] * x[1]) + 3.0

    def disturbance(self, t, x):
        return self.disturbance_scale * np.array([np.sin(x[0]), 2.0 * x[0] * np.sin(t)])


@dataclass(frozen=True)
class OneLinkArm(Plant):
    """Ex. 3: D q'' + B q' + N sin q = tau + tau_d,  M tau' + H tau = u - K_m q'."""

    inertia: float = 1.0
    damping: float = 1.0
    gravity_torque: float = 10.0
    inductance: float = 0.05
    resistance: float = 0.5
    back_emf: float = 10.0
    load_torque: float = 0.0
    order = 3

    def f(self, i, x):
        if i == 0:
            return x[0] * 0.0
        if i == 1:
            return (x[1] * -self.damping - sin(x[0]) * self.gravity_torque) * (1.0 / self.inertia)
        return (x[2] * -self.resistance - x[1] * self.back_emf) * (1.0 / self.inductance)

    def g(self, i, x):
        return x[0] * 0.0 + (1.0, 1.0 / self.inertia, 1.0 / self.inductance)[i]

    def disturbance(self, t, x):
        return np.array([0.0, self.load_torque / self.inertia, 0.0])


def reference_plant(plant) -> Plant:
    """The reference twin of a library plant: same class name, same parameter values."""
    cls = {"CartPole": CartPole, "SecondOrderSystem": SecondOrderSystem,
           "OneLinkArm": OneLinkArm}[type(plant).__name__]
    return cls(**{f.name: getattr(plant, f.name) for f in dataclasses.fields(cls)})
