"""Analytic strict-feedback plants of the paper's Section 6 (Eq. 18), compiled.

    x_i' = f_i(x_1..x_i) + g_i(x_1..x_i) x_{i+1} + D_i(t, x),   x_n' = f_n + g_n u + D_n

Each plant's f_i and g_i are written once, in :mod:`fuzzyctl.core.taylor` arithmetic
(:func:`plant_fg`), so the same code gives the simulator's vector field (jets of order 0,
i.e. numbers) and, on jets, the exact model that ideal backstepping differentiates. The
Python classes hold the parameters (units in their docstrings) and pack them into a
:class:`PlantKernel`. Indices i are 0-based in code (the paper's i - 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar, Literal, NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core import taylor as tj
from fuzzyctl.core.taylor import INLINE, JIT
from fuzzyctl.errors import ConfigError

CARTPOLE, SECOND_ORDER, ONE_LINK_ARM = 0, 1, 2


class PlantKernel(NamedTuple):
    """A plant for the compiled kernels: which one (``kind``) and its parameters, in the
    order of the dataclass fields of its Python class."""

    kind: int
    order: int
    params: np.ndarray
    space: tj.JetSpace  # order 0: for the numeric f, g


class StrictFeedbackPlant:
    """Base class: subclasses set ``state_names`` and ``kind`` (the kernel's plant)."""

    state_names: tuple[str, ...] = ()
    kind: int = -1

    @property
    def order(self) -> int:
        return len(self.state_names)

    #: string parameters and the numbers the kernel gets for them
    choices: ClassVar[dict[str, tuple[str, ...]]] = {}

    def kernel(self) -> PlantKernel:
        params = np.array([float(self.choices[f.name].index(getattr(self, f.name)))
                           if f.name in self.choices else float(getattr(self, f.name))
                           for f in fields(self)])
        return PlantKernel(self.kind, self.order, params, tj.jet_space(1, 0))

    def dynamics(self, t: float, x: np.ndarray, u: float) -> np.ndarray:
        """x' = f + g (x_{i+1} or u) + D, Eq. (18)."""
        x = np.ascontiguousarray(x, dtype=float)
        out = np.empty(self.order)
        dynamics(self.kernel(), float(t), x, float(u), out)
        return out

    def fg(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(f_1..f_n, g_1..g_n) at x, Eq. (18)."""
        x = np.ascontiguousarray(x, dtype=float)
        f, g = np.empty(self.order), np.empty(self.order)
        model(self.kernel(), x, f, g)
        return f, g


@dataclass(frozen=True)
class CartPole(StrictFeedbackPlant):
    """Example 1: Wang's inverted pendulum on a cart.

    x_1 = pole angle from upright (rad, positive in the direction the cart force tips it
    back), x_2 = its rate (rad/s); u = horizontal force on the cart (N). The disturbance
    Delta = amplitude * sin(frequency t) enters where ``disturbance_entry`` says, the two
    readings of Ex. 1's "u + Delta":

    * ``"force"`` (default, as this project always read it): with the cart force,
      D_2 = g_2(x) Delta (Delta in N; MuJoCo: ``mujoco.input_disturbance``);
    * ``"x2"``: added to x_2' directly, D_2 = Delta (Delta in rad/s^2), as other readings
      of the paper's Eq. (18) have it (D_i an additive term of x_i').
    """

    gravity: float = 9.8  # m/s^2
    cart_mass: float = 1.0  # kg, m_c
    pole_mass: float = 0.1  # kg, m
    half_length: float = 0.5  # m, l (half the pole length)
    disturbance_amplitude: float = 0.01  # N
    disturbance_frequency: float = 5.0  # rad/s
    disturbance_entry: Literal["force", "x2"] = "force"
    state_names = ("pole_angle", "pole_rate")
    kind = CARTPOLE
    choices: ClassVar[dict[str, tuple[str, ...]]] = {"disturbance_entry": ("force", "x2")}

    def __post_init__(self) -> None:
        if self.disturbance_entry not in self.choices["disturbance_entry"]:
            raise ConfigError(f"disturbance_entry must be one of "
                              f"{list(self.choices['disturbance_entry'])}, got "
                              f"{self.disturbance_entry!r}")


@dataclass(frozen=True)
class SecondOrderSystem(StrictFeedbackPlant):
    """Example 2: x_1' = x_1 e^{-0.5 x_1} + (1 + x_1^2) x_2 + D_1,
    x_2' = x_1 x_2^2 + (3 + cos(x_1 x_2)) u + D_2, with D_1 = sin x_1, D_2 = 2 x_1 sin t."""

    disturbance_scale: float = 1.0  # 0 removes the printed disturbances
    state_names = ("x1", "x2")
    kind = SECOND_ORDER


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
    kind = ONE_LINK_ARM


PLANTS: dict[str, type[StrictFeedbackPlant]] = {
    "cartpole": CartPole,
    "second_order": SecondOrderSystem,
    "one_link_arm": OneLinkArm,
}


# ------------------------------------------------------------------ the kernels


@njit(**JIT)
def plant_fg(space, plant, i, xs):
    """(f_i, g_i) of ``plant`` at the jets xs[0..i] (numbers at order 0)."""
    p = plant.params
    one = tj.const_like(space, xs[0], 1.0)
    zero = tj.const_like(space, xs[0], 0.0)
    if plant.kind == CARTPOLE:  # gravity, m_c, m, l, disturbance amplitude, frequency
        if i == 0:  # x_1' = x_2
            return zero, one
        total = p[1] + p[2]
        s, c = tj.sin(space, xs[0]), tj.cos(space, xs[0])
        cos_sq = tj.scale(space, tj.mul(space, c, c), p[2] / total)
        den = tj.scale(space, tj.shift(space, cos_sq, -4.0 / 3.0),
                       -p[3])  # l (4/3 - m cos^2 x_1 / (m_c + m))
        inv = tj.reciprocal(space, den)
        coriolis = tj.mul(space, tj.mul(space, tj.mul(space, xs[1], xs[1]), c), s)
        num = tj.sub(space, tj.scale(space, s, p[0]),
                     tj.scale(space, coriolis, p[2] * p[3] / total))
        return tj.mul(space, num, inv), tj.mul(space, tj.scale(space, c, 1.0 / total), inv)
    if plant.kind == SECOND_ORDER:
        if i == 0:  # x_1 exp(-x_1 / 2),  1 + x_1^2
            return (tj.mul(space, xs[0], tj.exp(space, tj.scale(space, xs[0], -0.5))),
                    tj.shift(space, tj.mul(space, xs[0], xs[0]), 1.0))
        # x_1 x_2^2,  3 + cos(x_1 x_2)
        return (tj.mul(space, xs[0], tj.mul(space, xs[1], xs[1])),
                tj.shift(space, tj.cos(space, tj.mul(space, xs[0], xs[1])), 3.0))
    # ONE_LINK_ARM: inertia D, damping B, N, inductance M, resistance H, back-EMF K_m
    if i == 0:
        return zero, one
    if i == 1:  # (-B q' - N sin q) / D,  1 / D
        return (tj.sub(space, tj.scale(space, tj.sin(space, xs[0]), -p[2] / p[0]),
                       tj.scale(space, xs[1], p[1] / p[0])),
                tj.scale(space, one, 1.0 / p[0]))
    # (-H tau - K_m q') / M,  1 / M
    return (tj.sub(space, tj.scale(space, xs[2], -p[4] / p[3]),
                   tj.scale(space, xs[1], p[5] / p[3])),
            tj.scale(space, one, 1.0 / p[3]))


@njit(**INLINE)
def disturbance(plant, t, x, g, i):
    """D_i(t, x): the part of the plant the controller does not know; ``g`` is g_i(x)."""
    p = plant.params
    if plant.kind == CARTPOLE:  # Delta with the cart force (p[6] = 0) or on x_2' itself
        if i != 1:
            return 0.0
        delta = p[4] * math.sin(p[5] * t)
        return g * delta if p[6] == 0.0 else delta
    if plant.kind == SECOND_ORDER:
        return p[0] * (math.sin(x[0]) if i == 0 else 2.0 * x[0] * math.sin(t))
    return p[6] / p[0] if i == 1 else 0.0


@njit(**INLINE)
def inertia(plant, x):
    """The inertia I(x) of the coordinate x_1 (kg m^2): a generalised force Q on it adds
    Q / I to x_2'. Cart-pole (free cart, uniform rod): m l^2 (4/3 - m cos^2 x_1 /
    (m_c + m)) (Wang's denominator times m l); arm: D; Ex. 2: 1 (Q is x_2'
    itself)."""
    p = plant.params
    if plant.kind == CARTPOLE:
        c = math.cos(x[0])
        return p[2] * p[3] * p[3] * (4.0 / 3.0 - p[2] * c * c / (p[1] + p[2]))
    if plant.kind == ONE_LINK_ARM:
        return p[0]
    return 1.0


@njit(**JIT)
def model(plant, x, f, g):
    """f_i(x) and g_i(x), i = 1..n, as numbers, into f and g."""
    for i in range(x.shape[0]):
        f[i], g[i] = plant_fg(plant.space, plant, i, x)


@njit(**INLINE)
def dynamics(plant, t, x, u, out):
    """x' = f + g (x_{i+1} or u) + D, Eq. (18), into out."""
    n = x.shape[0]
    for i in range(n):
        f, g = plant_fg(plant.space, plant, i, x)
        drive = x[i + 1] if i < n - 1 else u
        out[i] = f + g * drive + disturbance(plant, t, x, g, i)
