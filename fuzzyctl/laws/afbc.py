"""The adaptive fuzzy backstepping law of Ho, Wong & Rad (2008), for any order n >= 1.

For steps i = 1..n (Eqs. 27, 44, 52, 61), with z_1 = x_1 - y_m and z_i = x_i - alpha_{i-1}:

    alpha_i = - c_i z_{i-1} - k_i z_i - psi_i / (4 gamma_i^p) ||xi_i||^2 z_i
              - thetahat_i phi_i tanh(thetahat_i phi_i z_i / lambda_i),        u = alpha_n
    phi_i   = 1 + ||xi_i|| + varphi_i + sum_{l<i} |d alpha_{i-1} / d x_l| varphi_l   (24, 41, 51)
    psi_i'      = Gamma_i1 [ ||xi_i||^2 z_i^2 / (4 gamma_i^2) - delta_i1 (psi_i - psi_i^0) ]
    thetahat_i' = Gamma_i2 [ phi_i |z_i| - delta_i2 (thetahat_i - theta_i^0) ]   (28-29, 45-46,
                                                                                   53-54, 62-63)

The theory has c_i = 1 and p = 2; the paper's examples print p = 1 ("psi/(4*0.8)") and, in
Example 3, c_3 = 4: both are parameters. d alpha_{i-1}/d x_l is exact, from jets
(:mod:`fuzzyctl.core.taylor`) of the order the law needs (:attr:`derivative_order`: 0 when
every varphi_l = 0, as in the paper's presets, and then the law is plain scalar code). The
adaptive state is the flat vector (psi_1, thetahat_1, ..., psi_n, thetahat_n); a step with
a known model (``fuzzy=False``, alpha_1 = -8 z_1 in Examples 1 and 3) keeps its two
entries constant.

:func:`afbc` is the one implementation (numba); :class:`AdaptiveFuzzyBackstepping` holds
the design and packs it into an :class:`AFBCKernel` for the simulators.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core import taylor as tj
from fuzzyctl.core.fuzzy import GaussianMemberships, MembershipTable, membership_table, norm_sq
from fuzzyctl.core.taylor import INLINE, JetSpace
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.protocol import LawOutput, check_inputs
from fuzzyctl.laws.registry import register_law


@dataclass(frozen=True)
class DisturbanceBound:
    """Known bound function varphi_i of Assumption 4.4: varphi = constant + gain |x_state|.

    ``state`` is the 0-based state index; None means the step's own x_i.
    """

    constant: float = 0.0
    gain: float = 0.0
    state: int | None = None

    def __post_init__(self) -> None:
        if self.constant < 0 or self.gain < 0:
            raise ConfigError(
                f"a disturbance bound must be nonnegative, got constant={self.constant}, "
                f"gain={self.gain}"
            )

    @property
    def zero(self) -> bool:
        return self.constant == 0.0 and self.gain == 0.0


@dataclass(frozen=True)
class StepDesign:
    """Design constants of one backstepping step (paper notation in brackets).

    Attributes:
        k: feedback gain on z_i [k_i] > 0.
        coupling: gain on z_{i-1} [1 in the theory; 4 printed in Ex. 3's u]; unused at i = 1.
        fuzzy: False for a step with a known model: alpha_i = -c z_{i-1} - k z_i only.
        gamma: attenuation level [gamma_i] > 0.
        lam: tanh smoothing width [lambda_i] > 0.
        rate_psi, rate_theta: adaptation gains [Gamma_i1, Gamma_i2] > 0.
        sigma_psi, sigma_theta: sigma-modification leakages [delta_i1, delta_i2] > 0.
        psi_nominal, theta_nominal: leakage targets [psi_i^0, theta_i^0] >= 0.
        psi_init, theta_init: initial estimates (not printed; default the nominal values).
        memberships: Gaussian memberships for x_1..x_i (one entry per input).
        bound: the known disturbance bound function [varphi_i].
    """

    k: float
    coupling: float = 1.0
    fuzzy: bool = True
    gamma: float = 0.8
    lam: float = 0.5
    rate_psi: float = 1.0
    rate_theta: float = 1.0
    sigma_psi: float = 0.03
    sigma_theta: float = 0.03
    psi_nominal: float = 0.0
    theta_nominal: float = 0.0
    psi_init: float | None = None
    theta_init: float | None = None
    memberships: tuple[GaussianMemberships, ...] = ()
    bound: DisturbanceBound = field(default_factory=DisturbanceBound)

    def __post_init__(self) -> None:
        positive = {"k": self.k, "gamma": self.gamma, "lam": self.lam}
        if self.fuzzy:
            positive |= {
                "rate_psi": self.rate_psi,
                "rate_theta": self.rate_theta,
                "sigma_psi": self.sigma_psi,
                "sigma_theta": self.sigma_theta,
            }
        for name, value in positive.items():
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be finite and > 0, got {value}")
        for name in ("psi_nominal", "theta_nominal", "coupling"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"{name} must be finite and >= 0, got {value}")


class AFBCKernel(NamedTuple):
    """The AFBC design packed for :func:`afbc`: one entry per step i = 1..n.

    ``seed`` selects the jet representation at compile time: a float array at order 0,
    an (n, size) array of jets otherwise (:func:`fuzzyctl.core.taylor.variables`).
    """

    space: JetSpace
    seed: np.ndarray
    memberships: MembershipTable  # basis i = step i's memberships over x_1..x_i
    k: np.ndarray
    coupling: np.ndarray
    psi_gain: np.ndarray  # 1 / (4 gamma_i^p) of the control law
    rate_gain: np.ndarray  # 1 / (4 gamma_i^2) of the adaptation law
    inv_lam: np.ndarray
    rate_psi: np.ndarray
    rate_theta: np.ndarray
    sigma_psi: np.ndarray
    sigma_theta: np.ndarray
    psi_nominal: np.ndarray
    theta_nominal: np.ndarray
    bound_constant: np.ndarray
    bound_gain: np.ndarray
    bound_state: np.ndarray
    fuzzy: np.ndarray
    uses_derivatives: np.ndarray
    feedforward: bool


@njit(**INLINE)
def _varphi(p, xs, i):
    """varphi_i = constant + gain |x_state| (Assumption 4.4), as a jet."""
    space = p.space
    bound = tj.const_like(space, xs[0], p.bound_constant[i])
    if p.bound_gain[i] != 0.0:
        gain = tj.scale(space, tj.abs_(space, xs[p.bound_state[i]]), p.bound_gain[i])
        bound = tj.add(space, bound, gain)
    return bound


@njit(**INLINE)
def afbc(p, x, adaptive, ref, rate, z, alphas):
    """u = alpha_n of the AFBC law at (x, adaptive, ref = [y_m, y_m', ...]).

    Writes the adaptive rates (2n) into rate, z_1..z_n into z and alpha_1..alpha_n as jets
    into alphas (shaped like ``p.seed``)."""
    space = p.space
    xs = tj.variables_like(p.seed, x)
    n = x.shape[0]
    z_prev = tj.const_like(space, xs[0], 0.0)
    alpha_prev = tj.const_like(space, xs[0], 0.0)
    for i in range(n):
        # z_1 = x_1 - y_m, z_i = x_i - alpha_{i-1}
        zi = tj.shift(space, xs[0], -ref[0]) if i == 0 else tj.sub(space, xs[i], alpha_prev)
        # alpha_i = -c_i z_{i-1} - k_i z_i ... (27), (44), (52), (61)
        alpha = tj.scale(space, zi, -p.k[i])
        if i > 0:
            alpha = tj.sub(space, alpha, tj.scale(space, z_prev, p.coupling[i]))
        elif p.feedforward:
            alpha = tj.shift(space, alpha, ref[1])
        rate[2 * i] = 0.0
        rate[2 * i + 1] = 0.0
        if p.fuzzy[i]:
            psi, theta = adaptive[2 * i], adaptive[2 * i + 1]
            sq = norm_sq(space, p.memberships, i, xs)  # ||xi_i||^2, (14)
            # phi_i = 1 + ||xi_i|| + varphi_i + sum_l |d alpha_{i-1}/d x_l| varphi_l  (24, 41, 51)
            phi = tj.add(space, tj.shift(space, tj.sqrt(space, sq), 1.0), _varphi(p, xs, i))
            if p.uses_derivatives[i]:
                for l in range(i):
                    slope = tj.abs_(space, tj.deriv(space, alpha_prev, l))
                    phi = tj.add(space, phi, tj.mul(space, slope, _varphi(p, xs, l)))
            # - psi_i / (4 gamma_i^p) ||xi_i||^2 z_i
            alpha = tj.sub(space, alpha,
                           tj.scale(space, tj.mul(space, sq, zi), psi * p.psi_gain[i]))
            # - thetahat_i phi_i tanh(thetahat_i phi_i z_i / lambda_i)
            s = tj.scale(space, phi, theta)
            smooth = tj.tanh(space, tj.scale(space, tj.mul(space, s, zi), p.inv_lam[i]))
            alpha = tj.sub(space, alpha, tj.mul(space, s, smooth))
            sq0, phi0, z0 = tj.value(sq), tj.value(phi), tj.value(zi)
            # psi_i' = Gamma_i1 [||xi_i||^2 z_i^2 / (4 gamma_i^2) - delta_i1 (psi_i - psi_i^0)]
            rate[2 * i] = p.rate_psi[i] * (
                sq0 * z0 * z0 * p.rate_gain[i] - p.sigma_psi[i] * (psi - p.psi_nominal[i]))
            # thetahat_i' = Gamma_i2 [phi_i |z_i| - delta_i2 (thetahat_i - theta_i^0)]
            # (28-29), (45-46), (53-54), (62-63)
            rate[2 * i + 1] = p.rate_theta[i] * (
                phi0 * abs(z0) - p.sigma_theta[i] * (theta - p.theta_nominal[i]))
        z[i] = tj.value(zi)
        alphas[i] = alpha
        z_prev, alpha_prev = zi, alpha
    return tj.value(alpha_prev)


class AdaptiveFuzzyBackstepping:
    """The paper's controller: ``law(t, x, adaptive, ref) -> LawOutput``.

    Args:
        steps: one :class:`StepDesign` per state, i = 1..n.
        gamma_power: p in psi/(4 gamma^p) of the control law (2 in theory, 1 as printed).
        feedforward: add y_m' to alpha_1 (beyond the paper; off in the paper presets).
    """

    def __init__(
        self, steps: Sequence[StepDesign], *, gamma_power: int = 2, feedforward: bool = False
    ):
        if len(steps) == 0:
            raise ConfigError("the backstepping law needs at least one step")
        if gamma_power not in (1, 2):
            raise ConfigError(f"gamma_power must be 1 or 2, got {gamma_power}")
        self.steps = tuple(steps)
        self.gamma_power = gamma_power
        self.feedforward = feedforward
        n = self.order
        for i, step in enumerate(self.steps):
            if step.fuzzy and len(step.memberships) != i + 1:
                raise ConfigError(
                    f"step {i + 1} needs memberships for x_1..x_{i + 1} ({i + 1} inputs), "
                    f"got {len(step.memberships)}"
                )
            index = i if step.bound.state is None else step.bound.state
            if step.bound.gain != 0.0 and not 0 <= index < n:
                raise ConfigError(f"disturbance bound state index {index} outside 0..{n - 1}")
        self._kernels: dict[int, AFBCKernel] = {}

    @property
    def order(self) -> int:
        """n, the plant order the law is designed for."""
        return len(self.steps)

    def uses_derivatives(self, i: int) -> bool:
        """Does phi_i contain |d alpha_{i-1}/d x_l| varphi_l terms (some varphi_l != 0)?"""
        return self.steps[i].fuzzy and any(not self.steps[l].bound.zero for l in range(i))

    @property
    def derivative_order(self) -> int:
        """Jet order needed for exact u: one per step whose phi_i uses d alpha_{i-1}/dx.

        n - 1 in general (every varphi_l != 0); 0 when every varphi_l = 0, since phi_i then
        needs no derivative of the previous virtual control.
        """
        return sum(self.uses_derivatives(i) for i in range(1, self.order))

    @property
    def n_adapted(self) -> int:
        """How many scalars adapt on line (two per fuzzy step)."""
        return 2 * sum(step.fuzzy for step in self.steps)

    def initial_adaptive_state(self) -> np.ndarray:
        """(psi_1(0), thetahat_1(0), ..., psi_n(0), thetahat_n(0))."""
        out = []
        for step in self.steps:
            psi = step.psi_nominal if step.psi_init is None else step.psi_init
            theta = step.theta_nominal if step.theta_init is None else step.theta_init
            out += [psi, theta]
        return np.array(out, dtype=float)

    def kernel(self, order: int | None = None) -> AFBCKernel:
        """The design packed for :func:`afbc`, with jets of ``order`` (default
        :attr:`derivative_order`)."""
        order = self.derivative_order if order is None else order
        if order not in self._kernels:
            self._kernels[order] = self._pack(order)
        return self._kernels[order]

    def _pack(self, order: int) -> AFBCKernel:
        n, steps = self.order, self.steps
        space = tj.private_space(tj.jet_space(n, order))

        def column(get, dtype=float) -> np.ndarray:
            return np.array([get(i, s) for i, s in enumerate(steps)], dtype=dtype)

        return AFBCKernel(
            space=space, seed=tj.variables(space, np.zeros(n)),
            memberships=membership_table(
                [s.memberships if s.fuzzy else None for s in steps], n_inputs=n),
            k=column(lambda i, s: s.k), coupling=column(lambda i, s: s.coupling),
            psi_gain=column(lambda i, s: 1.0 / (4.0 * s.gamma**self.gamma_power)),
            rate_gain=column(lambda i, s: 1.0 / (4.0 * s.gamma**2)),
            inv_lam=column(lambda i, s: 1.0 / s.lam),
            rate_psi=column(lambda i, s: s.rate_psi), rate_theta=column(lambda i, s: s.rate_theta),
            sigma_psi=column(lambda i, s: s.sigma_psi),
            sigma_theta=column(lambda i, s: s.sigma_theta),
            psi_nominal=column(lambda i, s: s.psi_nominal),
            theta_nominal=column(lambda i, s: s.theta_nominal),
            bound_constant=column(lambda i, s: s.bound.constant),
            bound_gain=column(lambda i, s: s.bound.gain),
            bound_state=column(lambda i, s: i if s.bound.state is None else s.bound.state,
                               np.int64),
            fuzzy=column(lambda i, s: s.fuzzy, np.int64),
            uses_derivatives=column(lambda i, s: self.uses_derivatives(i), np.int64),
            feedforward=bool(self.feedforward),
        )

    def virtual_controls(self, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray, *,
                         order: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """alpha_1..alpha_n as jets in x, shape (n, size) (layout
        :func:`fuzzyctl.core.taylor.monomials`), and z_1..z_n.

        With the default order (:attr:`derivative_order`) u is exact; pass a larger
        ``order`` to get exact gradients of every alpha_i (tests do).
        """
        x, adaptive, ref = check_inputs(self, x, adaptive, ref)
        if order is not None and order < self.derivative_order:
            raise ValueError(
                f"order {order} is below the law's derivative_order {self.derivative_order}: "
                "phi_i would lose its |d alpha_{i-1}/d x_l| varphi_l terms")
        kernel = self.kernel(order)
        rate, z, alphas = np.empty(2 * self.order), np.empty(self.order), kernel.seed.copy()
        _afbc_call(kernel, x, adaptive, ref, rate, z, alphas)
        return alphas.reshape(self.order, -1), z

    def __call__(
        self, t: float, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray
    ) -> LawOutput:
        """u = alpha_n and the adaptation laws' right-hand sides at (t, x)."""
        x, adaptive, ref = check_inputs(self, x, adaptive, ref)
        from fuzzyctl.laws.kernel import python_call  # the laws' one compiled interface

        rate, z = np.empty(2 * self.order), np.empty(self.order)
        u = python_call(self, t, x, adaptive, ref, rate, z)
        return LawOutput(float(u), rate, z)


@njit(**tj.JIT)
def _afbc_call(p, x, adaptive, ref, rate, z, alphas):
    return afbc(p, x, adaptive, ref, rate, z, alphas)


def afbc_from_config(config):
    """The AFBC of an experiment (its ``[afbc]`` table); for a multi-joint spec, the
    decentralised AFBC of its joints (each joint's own table)."""
    from fuzzyctl.laws.decentralised import DecentralisedAFBC

    def law(c):
        return AdaptiveFuzzyBackstepping(c.steps, gamma_power=c.gamma_power,
                                         feedforward=c.feedforward)

    if config.multi:
        return DecentralisedAFBC([law(j.afbc) for j in config.mujoco.joints],
                                 names=[j.name for j in config.mujoco.joints])
    return law(config.afbc)


register_law("afbc", afbc_from_config, table="afbc", builtin=True,
             description="adaptive fuzzy backstepping (the paper's law; decentralised on "
                         "several joints)")
