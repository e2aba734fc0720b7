"""Wang's indirect adaptive fuzzy control (IAFC), the paper's comparison in Example 1.

From L.-X. Wang, Adaptive Fuzzy Systems and Control (1994), for x_2' = f(x) + g(x) u:

    u = ( -fhat(x) + y_m'' + k_2 e + k_1 e' ) / ghat(x),     e = y_m - x_1
    theta_f' = -gamma_1 E^T P b xi(x),     theta_g' = -gamma_2 E^T P b xi(x) u

with k = (k_1, k_2) the coefficients of the Hurwitz polynomial s^2 + k_1 s + k_2 (Wang's
convention). The paper prints k = (2, 1) and P = [[15, 5], [5, 5]]: that P solves the
Lyapunov equation with Q = 10 I exactly for s^2 + 2 s + 1 (and is only semidefinite for the
other reading, s^2 + s + 2), so we read k as (k_1, k_2), E = (e, e'), P b = (5, 5).

fhat = theta_f . xi and ghat = theta_g . xi on a 25-rule grid (5 x 5): 50 adapted
parameters, drawn uniformly in [-init_range, init_range] from ``seed``. Wang's projection
(keep every theta_g entry >= epsilon, hence ghat >= epsilon) is optional: without it
ghat can cross zero and u becomes singular, the weakness Ho, Wong & Rad remove.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fuzzyctl.control import LawOutput
from fuzzyctl.errors import ConfigError
from fuzzyctl.fuzzy import FuzzyBasis, GaussianMemberships


class IndirectAdaptiveFuzzy:
    """Wang's IAFC for second-order plants; adaptive state = (theta_f, theta_g)."""

    def __init__(
        self,
        memberships: Sequence[GaussianMemberships],
        *,
        gamma_f: float = 50.0,
        gamma_g: float = 1.0,
        k: tuple[float, float] = (2.0, 1.0),
        p_matrix: tuple[tuple[float, float], tuple[float, float]] = ((15.0, 5.0), (5.0, 5.0)),
        projection: bool = False,
        epsilon: float = 0.1,
        init_range: float = 2.0,
        seed: int = 0,
    ):
        if len(memberships) != 2:
            raise ConfigError(f"IAFC is for second-order plants: 2 inputs, got {len(memberships)}")
        for name, value in (("gamma_f", gamma_f), ("gamma_g", gamma_g), ("epsilon", epsilon)):
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be finite and > 0, got {value}")
        self.basis = FuzzyBasis(memberships)
        self.gamma_f, self.gamma_g = float(gamma_f), float(gamma_g)
        self.k = np.asarray(k, dtype=float)
        p = np.asarray(p_matrix, dtype=float)
        if p.shape != (2, 2):
            raise ConfigError(f"p_matrix must be 2 x 2, got shape {p.shape}")
        self.pb = p[:, 1]  # P b with b = (0, 1)
        self.projection = projection
        self.epsilon = float(epsilon)
        self.init_range = float(init_range)
        self.seed = seed

    @property
    def order(self) -> int:
        return 2

    @property
    def n_adapted(self) -> int:
        return 2 * self.basis.n_rules

    def initial_adaptive_state(self) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        theta = rng.uniform(-self.init_range, self.init_range, self.n_adapted)
        if self.projection:
            theta[self.basis.n_rules :] = np.maximum(theta[self.basis.n_rules :], self.epsilon)
        return theta

    def __call__(
        self, t: float, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray
    ) -> LawOutput:
        m = self.basis.n_rules
        adaptive = np.asarray(adaptive, dtype=float)
        if adaptive.shape != (2 * m,):
            raise ValueError(f"adaptive state must have shape ({2 * m},), got {adaptive.shape}")
        xi = self.basis(np.asarray(x, dtype=float))
        theta_f, theta_g = adaptive[:m], adaptive[m:]
        e = np.array([ref[0] - x[0], ref[1] - x[1]])
        ghat = float(theta_g @ xi)
        u = (-float(theta_f @ xi) + ref[2] + float(self.k[::-1] @ e)) / ghat  # k_2 e + k_1 e'
        s = float(e @ self.pb)
        rate_g = -self.gamma_g * s * u * xi
        if self.projection:
            rate_g = np.where((theta_g <= self.epsilon) & (rate_g < 0), 0.0, rate_g)
        rate = np.concatenate([-self.gamma_f * s * xi, rate_g])
        return LawOutput(u, rate, -e)
