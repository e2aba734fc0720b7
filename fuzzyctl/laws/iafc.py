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

:func:`iafc` is the one implementation (numba); the class packs an :class:`IAFCKernel`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core.fuzzy import FuzzyBasis, GaussianMemberships, MembershipTable, basis
from fuzzyctl.core.taylor import INLINE
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.protocol import LawOutput, check_inputs
from fuzzyctl.laws.registry import register_law


class IAFCKernel(NamedTuple):
    """Wang's IAFC packed for :func:`iafc`."""

    memberships: MembershipTable
    rules: np.ndarray  # (R, 2) rule grid
    gamma_f: float
    gamma_g: float
    k1: float
    k2: float
    pb1: float  # P b = (pb1, pb2), b = (0, 1)
    pb2: float
    projection: bool
    epsilon: float
    grades: np.ndarray  # work space (2, memberships per input)
    xi: np.ndarray  # work space (R,)


@njit(**INLINE)
def iafc(p, x, adaptive, ref, rate, z):
    """u of Wang's IAFC at (x, adaptive = (theta_f, theta_g), ref = [y_m, y_m', y_m'']);
    writes the adaptive rates into rate and z = -e = (x_1 - y_m, x_2 - y_m')."""
    rules = p.rules.shape[0]
    xi = p.xi
    basis(p.memberships, 0, p.rules, x, p.grades, xi)  # xi(x), Eq. (14)
    e1, e2 = ref[0] - x[0], ref[1] - x[1]  # e = y_m - x_1, e'
    fhat, ghat = 0.0, 0.0
    for r in range(rules):
        fhat += adaptive[r] * xi[r]
        ghat += adaptive[rules + r] * xi[r]
    u = (-fhat + ref[2] + p.k2 * e1 + p.k1 * e2) / ghat  # k_2 e + k_1 e'
    s = e1 * p.pb1 + e2 * p.pb2  # E^T P b
    for r in range(rules):
        rate[r] = -p.gamma_f * s * xi[r]  # theta_f' = -gamma_1 E^T P b xi
        rate_g = -p.gamma_g * s * u * xi[r]  # theta_g' = -gamma_2 E^T P b xi u
        if p.projection and adaptive[rules + r] <= p.epsilon and rate_g < 0.0:
            rate_g = 0.0
        rate[rules + r] = rate_g
    z[0], z[1] = -e1, -e2
    return u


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

    def kernel(self) -> IAFCKernel:
        """The law packed for :func:`iafc` (with its own work space: one per rollout)."""
        b = self.basis
        return IAFCKernel(
            b.table, b.rule_index, self.gamma_f, self.gamma_g, float(self.k[0]),
            float(self.k[1]), float(self.pb[0]), float(self.pb[1]), bool(self.projection),
            self.epsilon, np.empty((2, int(b.table.count.max()))), np.empty(b.n_rules))

    def __call__(
        self, t: float, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray
    ) -> LawOutput:
        x, adaptive, ref = check_inputs(self, x, adaptive, ref, ref_entries=3)
        rate, z = np.empty(self.n_adapted), np.empty(2)
        from fuzzyctl.laws.kernel import python_call  # the laws' one compiled interface

        u = python_call(self, t, x, adaptive, ref, rate, z)
        return LawOutput(float(u), rate, z)


def _iafc_unavailable(config) -> str | None:
    if config.multi:
        return "IAFC is a law of one joint (x_1, x_2); this spec has several"
    if config.iafc is None:
        return f"experiment {config.name!r} has no [iafc] table"
    return None


def iafc_from_config(config) -> IndirectAdaptiveFuzzy:
    """Wang's IAFC of an experiment (its ``[iafc]`` table); the registry checks
    :func:`_iafc_unavailable` first."""
    fields = dataclasses.asdict(config.iafc)
    fields["memberships"] = config.iafc.memberships
    return IndirectAdaptiveFuzzy(**fields)


register_law("iafc", iafc_from_config, table="iafc", available=_iafc_unavailable,
             builtin=True, description="Wang's indirect adaptive fuzzy control (the "
                                       "paper's comparison; 50 adapted parameters)")
