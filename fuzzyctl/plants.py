"""Analytic strict-feedback plants of the paper's Section 6 (Eq. 18).

    x_i' = f_i(x_1..x_i) + g_i(x_1..x_i) x_{i+1} + D_i(t, x),   x_n' = f_n + g_n u + D_n

Each plant defines f_i and g_i once, with :mod:`fuzzyctl.jet`'s sin/cos/exp, so the same
code gives the simulator's vector field and, on jets, the exact model that the ideal
backstepping controller differentiates. Indices i are 0-based in code (paper's i - 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fuzzyctl.jet import cos, exp, sin


class StrictFeedbackPlant:
    """Base class: subclasses set ``state_names`` and define f, g and disturbance."""

    state_names: tuple[str, ...] = ()

    @property
    def order(self) -> int:
        return len(self.state_names)

    def f(self, i: int, x):
        """f_i(x_1..x_i) (x may be floats or jets)."""
        raise NotImplementedError

    def g(self, i: int, x):
        """g_i(x_1..x_i) (x may be floats or jets); 0 < b_i0 <= g_i."""
        raise NotImplementedError

    def disturbance(self, t: float, x: np.ndarray) -> np.ndarray:
        """D(t, x), one entry per state (the part the controller does not know)."""
        return np.zeros(self.order)

    def dynamics(self, t: float, x: np.ndarray, u: float) -> np.ndarray:
        """x' = f + g (x_{i+1} or u) + D, Eq. (18)."""
        n = self.order
        xdot = np.empty(n)
        for i in range(n):
            drive = x[i + 1] if i < n - 1 else u
            xdot[i] = self.f(i, x) + self.g(i, x) * drive
        return xdot + self.disturbance(t, x)


@dataclass(frozen=True)
class CartPole(StrictFeedbackPlant):
    """Example 1: Wang's inverted pendulum on a cart.

    x_1 = pole angle from upright (rad, positive in the direction the cart force tips it
    back), x_2 = its rate (rad/s); u = horizontal force on the cart (N). The disturbance
    enters with the force: D_2 = g_2(x) * amplitude * sin(frequency t).
    """

    gravity: float = 9.8  # m/s^2
    cart_mass: float = 1.0  # kg, m_c
    pole_mass: float = 0.1  # kg, m
    half_length: float = 0.5  # m, l (half the pole length)
    disturbance_amplitude: float = 0.01  # N
    disturbance_frequency: float = 5.0  # rad/s
    state_names = ("pole_angle", "pole_rate")

    def _denominator(self, x):
        total = self.cart_mass + self.pole_mass
        c = cos(x[0])
        return (4.0 / 3.0 - c * c * (self.pole_mass / total)) * self.half_length

    def f(self, i: int, x):
        if i == 0:
            return 0.0 * x[0]
        total = self.cart_mass + self.pole_mass
        s, c = sin(x[0]), cos(x[0])
        numerator = s * self.gravity - x[1] * x[1] * c * s * (
            self.pole_mass * self.half_length / total
        )
        return numerator / self._denominator(x)

    def g(self, i: int, x):
        if i == 0:
            return 1.0 + 0.0 * x[0]
        total = self.cart_mass + self.pole_mass
        return cos(x[0]) * (1.0 / total) / self._denominator(x)

    def disturbance(self, t: float, x: np.ndarray) -> np.ndarray:
        force = self.disturbance_amplitude * np.sin(self.disturbance_frequency * t)
        return np.array([0.0, self.g(1, x) * force])


@dataclass(frozen=True)
class SecondOrderSystem(StrictFeedbackPlant):
    """Example 2: x_1' = x_1 e^{-0.5 x_1} + (1 + x_1^2) x_2 + D_1,
    x_2' = x_1 x_2^2 + (3 + cos(x_1 x_2)) u + D_2, with D_1 = sin x_1, D_2 = 2 x_1 sin t."""

    disturbance_scale: float = 1.0  # 0 removes the printed disturbances
    state_names = ("x1", "x2")

    def f(self, i: int, x):
        if i == 0:
            return x[0] * exp(x[0] * -0.5)
        return x[0] * x[1] * x[1]

    def g(self, i: int, x):
        if i == 0:
            return x[0] * x[0] + 1.0
        return cos(x[0] * x[1]) + 3.0

    def disturbance(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.disturbance_scale * np.array([np.sin(x[0]), 2.0 * x[0] * np.sin(t)])


@dataclass(frozen=True)
class OneLinkArm(StrictFeedbackPlant):
    """Example 3: one-link robot with DC-motor dynamics (x = (q, q', tau)).

        D q'' + B q' + N sin q = tau + tau_d,      M tau' + H tau = u - K_m q'

    q in rad from hanging straight down, tau the motor torque (N m), u the armature
    voltage (V). ``load_torque`` is a constant tau_d (0 in the paper).
    """

    inertia: float = 1.0  # D, kg m^2
    damping: float = 1.0  # B, N m s / rad
    gravity_torque: float = 10.0  # N, N m (= m g l_c)
    inductance: float = 0.05  # M, armature inductance
    resistance: float = 0.5  # H, armature resistance
    back_emf: float = 10.0  # K_m
    load_torque: float = 0.0  # tau_d, N m
    state_names = ("q", "q_rate", "torque")

    def f(self, i: int, x):
        if i == 0:
            return 0.0 * x[0]
        if i == 1:
            return (x[1] * -self.damping - sin(x[0]) * self.gravity_torque) * (1.0 / self.inertia)
        return (x[2] * -self.resistance - x[1] * self.back_emf) * (1.0 / self.inductance)

    def g(self, i: int, x):
        gains = (1.0, 1.0 / self.inertia, 1.0 / self.inductance)
        return gains[i] + 0.0 * x[0]

    def disturbance(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.array([0.0, self.load_torque / self.inertia, 0.0])


PLANTS: dict[str, type[StrictFeedbackPlant]] = {
    "cartpole": CartPole,
    "second_order": SecondOrderSystem,
    "one_link_arm": OneLinkArm,
}
