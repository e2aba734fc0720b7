"""Reference adaptive fuzzy backstepping law (Ho, Wong & Rad 2008), written for clarity.

Steps i = 1..n (EQUATIONS.md, Eqs. 27, 44, 52, 61), z_1 = x_1 - y_m, z_i = x_i - alpha_{i-1}:

    alpha_i = - c_i z_{i-1} - k_i z_i - psi_i / (4 gamma_i^p) ||xi_i||^2 z_i
              - thetahat_i phi_i tanh(thetahat_i phi_i z_i / lambda_i),         u = alpha_n
    phi_i   = 1 + ||xi_i|| + varphi_i + sum_{l<i} |d alpha_{i-1} / d x_l| varphi_l
    psi_i'      = Gamma_i1 [ ||xi_i||^2 z_i^2 / (4 gamma_i^2) - delta_i1 (psi_i - psi_i^0) ]
    thetahat_i' = Gamma_i2 [ phi_i |z_i| - delta_i2 (thetahat_i - theta_i^0) ]

with varphi_l = constant_l + gain_l |x_{state_l}| (state_l = l unless given). A step with
``fuzzy = False`` is alpha_i = -c_i z_{i-1} - k_i z_i and adapts nothing.

Every alpha_i is a jet in (x_1..x_n) of order n - 1 (or more), so d alpha_{i-1}/d x_l is
exact. The sum over l is always taken: where every varphi_l = 0 it adds exactly 0.
``steps`` are the library's StepDesign values, read as plain data (fields k, coupling,
fuzzy, gamma, lam, rate_psi, rate_theta, sigma_psi, sigma_theta, psi_nominal,
theta_nominal, psi_init, theta_init, memberships, bound.{constant, gain, state}).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .fuzzy import norm_sq_jet
from .jet import Jet, JetSpace


class Output(NamedTuple):
    u: float
    adaptive_rate: np.ndarray
    z: np.ndarray


class ReferenceAFBC:
    def __init__(self, steps, *, gamma_power: int = 2, feedforward: bool = False):
        self.steps = tuple(steps)
        self.gamma_power = gamma_power
        self.feedforward = feedforward

    @property
    def order(self) -> int:
        return len(self.steps)

    def initial_adaptive_state(self) -> np.ndarray:
        out = []
        for s in self.steps:
            out.append(s.psi_nominal if s.psi_init is None else s.psi_init)
            out.append(s.theta_nominal if s.theta_init is None else s.theta_init)
        return np.array(out, dtype=float)

    def varphi(self, l: int, xs: list[Jet]) -> Jet:
        """The known disturbance bound function of step l (0-based), a jet in x."""
        bound = self.steps[l].bound
        state = l if bound.state is None else bound.state
        return xs[state].abs() * bound.gain + bound.constant

    def virtual_controls(self, x, adaptive, ref, *, order: int | None = None):
        """alpha_1..alpha_n, z_1..z_n, and per step ||xi_i||^2 and phi_i (None for a step
        that is not fuzzy): jets in x of ``order`` (default n - 1)."""
        n = self.order
        x = np.asarray(x, dtype=float)
        space = JetSpace(n, max(n - 1, 0) if order is None else order)
        xs = space.variables(x)
        alphas, zs, xi_sq, phis = [], [], [], []
        for i, step in enumerate(self.steps):
            z = xs[0] - ref[0] if i == 0 else xs[i] - alphas[i - 1]  # z_1, z_i
            alpha = z * (-step.k)
            if i > 0:
                alpha = alpha - zs[i - 1] * step.coupling
            elif self.feedforward:
                alpha = alpha + ref[1]
            if step.fuzzy:
                psi, theta = adaptive[2 * i], adaptive[2 * i + 1]
                sq = norm_sq_jet(step.memberships, xs[: i + 1])  # ||xi_i||^2
                phi = sq.sqrt() + 1.0 + self.varphi(i, xs)  # 1 + ||xi_i|| + varphi_i
                for l in range(i):  # + sum_{l<i} |d alpha_{i-1}/d x_l| varphi_l
                    phi = phi + alphas[i - 1].deriv(l).abs() * self.varphi(l, xs)
                s = phi * theta  # thetahat_i phi_i
                alpha = (alpha
                         - sq * z * (psi / (4.0 * step.gamma ** self.gamma_power))
                         - s * (s * z * (1.0 / step.lam)).tanh())
                xi_sq.append(sq)
                phis.append(phi)
            else:
                xi_sq.append(None)
                phis.append(None)
            alphas.append(alpha)
            zs.append(z)
        return alphas, zs, xi_sq, phis

    def rate_jets(self, x, adaptive, ref, *, order: int | None = None) -> list[Jet | None]:
        """psi_i' and thetahat_i' (Eqs. 28-29) as jets in x, None for a step that adapts
        nothing. __call__ returns their values; the tests also use their gradients (how
        much a rate amplifies a round-off error in z_i)."""
        adaptive = np.asarray(adaptive, dtype=float)
        _, zs, xi_sq, phis = self.virtual_controls(x, adaptive, ref, order=order)
        rates: list[Jet | None] = []
        for i, step in enumerate(self.steps):
            if not step.fuzzy:
                rates += [None, None]
                continue
            psi, theta, z = adaptive[2 * i], adaptive[2 * i + 1], zs[i]
            rates.append((xi_sq[i] * z * z * (1.0 / (4.0 * step.gamma ** 2))
                          - step.sigma_psi * (psi - step.psi_nominal)) * step.rate_psi)
            rates.append((phis[i] * z.abs() - step.sigma_theta * (theta - step.theta_nominal))
                         * step.rate_theta)
        return rates

    def __call__(self, t, x, adaptive, ref) -> Output:
        alphas, zs, _, _ = self.virtual_controls(x, adaptive, ref)
        rates = self.rate_jets(x, adaptive, ref)
        rate = np.array([0.0 if r is None else float(r.value) for r in rates])
        z = np.array([float(zj.value) for zj in zs])
        return Output(float(alphas[-1].value), rate, z)
