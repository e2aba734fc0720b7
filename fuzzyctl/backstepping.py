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
(:mod:`fuzzyctl.jet`) of order n - 1. The adaptive state is the flat vector
(psi_1, thetahat_1, ..., psi_n, thetahat_n); a step with a known model (``fuzzy=False``,
alpha_1 = -8 z_1 in Examples 1 and 3) keeps its two entries constant.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fuzzyctl.control import LawOutput
from fuzzyctl.errors import ConfigError
from fuzzyctl.fuzzy import FuzzyBasis, GaussianMemberships
from fuzzyctl.jet import Jet, JetSpace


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

    def evaluate(self, xs: Sequence[Jet], step: int) -> Jet | float:
        if self.gain == 0.0:
            return self.constant
        index = step if self.state is None else self.state
        if not 0 <= index < len(xs):
            raise ConfigError(f"disturbance bound state index {index} outside 0..{len(xs) - 1}")
        return xs[index].abs() * self.gain + self.constant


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
        self.bases: list[FuzzyBasis | None] = []
        for i, step in enumerate(self.steps):
            if not step.fuzzy:
                self.bases.append(None)
                continue
            if len(step.memberships) != i + 1:
                raise ConfigError(
                    f"step {i + 1} needs memberships for x_1..x_{i + 1} ({i + 1} inputs), "
                    f"got {len(step.memberships)}"
                )
            self.bases.append(FuzzyBasis(step.memberships))
        self._space = JetSpace(self.order, self.derivative_order)

    @property
    def order(self) -> int:
        """n, the plant order the law is designed for."""
        return len(self.steps)

    def _uses_derivatives(self, i: int) -> bool:
        """Does phi_i contain |d alpha_{i-1}/d x_l| varphi_l terms (some varphi_l != 0)?"""
        bounds = (self.steps[l].bound for l in range(i))
        return self.steps[i].fuzzy and any(b.constant != 0 or b.gain != 0 for b in bounds)

    @property
    def derivative_order(self) -> int:
        """Jet order needed for exact u: one per step whose phi_i uses d alpha_{i-1}/dx.

        n - 1 in general (every varphi_l != 0); 0 when every varphi_l = 0, since phi_i then
        needs no derivative of the previous virtual control.
        """
        return sum(self._uses_derivatives(i) for i in range(1, self.order))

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

    def _check(self, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray):
        x = np.asarray(x, dtype=float)
        adaptive = np.asarray(adaptive, dtype=float)
        ref = np.asarray(ref, dtype=float)
        if x.shape != (self.order,):
            raise ValueError(f"x must have shape ({self.order},), got {x.shape}")
        if adaptive.shape != (2 * self.order,):
            raise ValueError(
                f"adaptive state must have shape ({2 * self.order},), got {adaptive.shape}"
            )
        if ref.ndim != 1 or ref.shape[0] < 2:
            raise ValueError(f"ref must be [y_m, y_m', ...] with >= 2 entries, got {ref.shape}")
        return x, adaptive, ref

    def virtual_controls(
        self, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray, *, order: int | None = None
    ) -> tuple[list[Jet], list[Jet], list[dict]]:
        """alpha_1..alpha_n and z_1..z_n as jets in x, plus per-step internals.

        With the default jet order (:attr:`derivative_order`) u is exact; pass a larger
        ``order`` to get exact gradients of every alpha_i (tests do).
        """
        x, adaptive, ref = self._check(x, adaptive, ref)
        space = self._space if order is None else JetSpace(self.order, order)
        xs = space.variables(x)
        alphas: list[Jet] = []
        zs: list[Jet] = []
        internals: list[dict] = []
        for i, step in enumerate(self.steps):
            z = xs[0] - ref[0] if i == 0 else xs[i] - alphas[i - 1]
            alpha = z * (-step.k)
            if i > 0:
                alpha = alpha - zs[i - 1] * step.coupling
            elif self.feedforward:
                alpha = alpha + ref[1]
            info: dict = {}
            basis = self.bases[i]
            if basis is not None:
                psi, theta = adaptive[2 * i], adaptive[2 * i + 1]
                xi = basis.jet(xs[: i + 1])
                sq = (xi * xi).sum(axis=0)
                phi = sq.sqrt() + 1.0 + step.bound.evaluate(xs, i)
                if self._uses_derivatives(i):
                    for l in range(i):
                        varphi = self.steps[l].bound.evaluate(xs, l)
                        phi = phi + alphas[i - 1].deriv(l).abs() * varphi
                s = phi * theta
                alpha = (
                    alpha
                    - sq * z * (psi / (4.0 * step.gamma**self.gamma_power))
                    - s * (s * z * (1.0 / step.lam)).tanh()
                )
                info = {"xi_sq": float(sq.value), "phi": float(phi.value)}
            alphas.append(alpha)
            zs.append(z)
            internals.append(info)
        return alphas, zs, internals

    def __call__(
        self, t: float, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray
    ) -> LawOutput:
        """u = alpha_n and the adaptation laws' right-hand sides at (t, x)."""
        alphas, zs, internals = self.virtual_controls(x, adaptive, ref)
        adaptive = np.asarray(adaptive, dtype=float)
        z = np.array([float(zj.value) for zj in zs])
        rate = np.zeros(2 * self.order)
        for i, step in enumerate(self.steps):
            if self.bases[i] is None:
                continue
            psi, theta = adaptive[2 * i], adaptive[2 * i + 1]
            info = internals[i]
            rate[2 * i] = step.rate_psi * (
                info["xi_sq"] * z[i] ** 2 / (4.0 * step.gamma**2)
                - step.sigma_psi * (psi - step.psi_nominal)
            )
            rate[2 * i + 1] = step.rate_theta * (
                info["phi"] * abs(z[i]) - step.sigma_theta * (theta - step.theta_nominal)
            )
        return LawOutput(float(alphas[-1].value), rate, z)
