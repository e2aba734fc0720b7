"""Backstepping that knows f_i and g_i exactly: the ideal the fuzzy law is compared with.

With z_1 = x_1 - y_m, z_i = x_i - alpha_{i-1} (Krstic, Kanellakopoulos & Kokotovic 1995):

    alpha_i = [ -f_i - k_i z_i - g_{i-1} z_{i-1} + alpha_{i-1}' ] / g_i,     u = alpha_n

where alpha_{i-1}' = sum_l d alpha_{i-1}/d x_l (f_l + g_l x_{l+1}) + sum_k d alpha_{i-1}/d
y_m^(k) y_m^(k+1) is computed exactly with jets over (x, y_m, ..., y_m^(n-1)). Then
V = sum z_i^2 / 2 has V' = -sum k_i z_i^2 without disturbances. It does not know D(t, x).

:func:`ideal` is the one implementation (numba, on the plant's own compiled f_i, g_i:
:func:`fuzzyctl.plants.analytic.plant_fg`); the class packs an :class:`IdealKernel`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core import taylor as tj
from fuzzyctl.core.taylor import JIT, JetSpace
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.protocol import LawOutput, check_inputs
from fuzzyctl.laws.registry import register_law
from fuzzyctl.plants.analytic import PlantKernel, StrictFeedbackPlant, plant_fg


class IdealKernel(NamedTuple):
    """Exact-model backstepping packed for :func:`ideal`: jets over (x, y_m..y_m^(n-1))."""

    space: JetSpace
    seed: np.ndarray
    gains: np.ndarray
    plant: PlantKernel


@njit(**JIT)
def ideal(p, x, ref, z):
    """u = alpha_n of exact-model backstepping at x, ref = [y_m, ..., y_m^(n)]; writes
    z_1..z_n into z."""
    n = x.shape[0]
    space = p.space
    point = np.empty(2 * n)
    point[:n] = x
    point[n:] = ref[:n]
    v = tj.variables_like(p.seed, point)  # x_1..x_n, then y_m..y_m^(n-1)
    alpha_prev = tj.const_like(space, v[0], 0.0)
    z_prev = tj.const_like(space, v[0], 0.0)
    for i in range(n):
        if i == 0:
            zi = tj.sub(space, v[0], v[n])
            rate = v[n + 1] if n > 1 else tj.const_like(space, v[0], ref[1])  # y_m'
        else:
            zi = tj.sub(space, v[i], alpha_prev)
            rate = tj.const_like(space, v[0], 0.0)  # alpha_{i-1}' along the exact model
            for l in range(i):
                f, g = plant_fg(space, p.plant, l, v)
                drift = tj.add(space, f, tj.mul(space, g, v[l + 1]))
                rate = tj.add(space, rate, tj.mul(space, tj.deriv(space, alpha_prev, l), drift))
            for k in range(i + 1):  # alpha_{i-1} depends on y_m..y_m^(i)
                nxt = v[n + k + 1] if k + 1 < n else tj.const_like(space, v[0], ref[k + 1])
                rate = tj.add(space, rate, tj.mul(space, tj.deriv(space, alpha_prev, n + k), nxt))
        f, g = plant_fg(space, p.plant, i, v)
        rhs = tj.add(space, tj.sub(space, tj.scale(space, zi, -p.gains[i]), f), rate)
        if i > 0:
            _, g_prev = plant_fg(space, p.plant, i - 1, v)
            rhs = tj.sub(space, rhs, tj.mul(space, g_prev, z_prev))
        alpha_prev = tj.mul(space, rhs, tj.reciprocal(space, g))
        z[i] = tj.value(zi)
        z_prev = zi
    return tj.value(alpha_prev)


class IdealBackstepping:
    """Exact-model backstepping for a :class:`StrictFeedbackPlant`; no adaptive state."""

    def __init__(self, plant: StrictFeedbackPlant, gains: Sequence[float]):
        if len(gains) != plant.order:
            raise ConfigError(f"need {plant.order} gains (one per step), got {len(gains)}")
        if any(not np.isfinite(k) or k <= 0 for k in gains):
            raise ConfigError(f"backstepping gains must be finite and > 0, got {tuple(gains)}")
        self.plant = plant
        self.gains = tuple(float(k) for k in gains)
        n = plant.order
        space = tj.private_space(tj.jet_space(2 * n, max(n - 1, 0)))
        self._kernel = IdealKernel(space, tj.variables(space, np.zeros(2 * n)),
                                   np.array(self.gains), plant.kernel())

    @property
    def order(self) -> int:
        return self.plant.order

    @property
    def n_adapted(self) -> int:
        return 0

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)

    def kernel(self) -> IdealKernel:
        return self._kernel

    def __call__(
        self, t: float, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray
    ) -> LawOutput:
        x, adaptive, ref = check_inputs(self, x, adaptive, ref, ref_entries=self.order + 1)
        z = np.empty(self.order)
        from fuzzyctl.laws.kernel import python_call  # the laws' one compiled interface

        u = python_call(self, t, x, adaptive, ref, np.zeros(0), z)
        return LawOutput(float(u), np.zeros(0), z)


def _ideal_unavailable(config) -> str | None:
    if config.multi:
        return "ideal backstepping is a law of one joint; this spec has several"
    if config.plant is None:
        return (f"experiment {config.name!r} has no ideal controller: ideal backstepping "
                "cancels the exact analytic model (f_i, g_i), and this MuJoCo-only "
                "experiment has none (plant is not set); use afbc, or iafc with an "
                "[iafc] table")
    if config.ideal is None:
        return f"experiment {config.name!r} has no [ideal] table"
    return None


def ideal_from_config(config) -> IdealBackstepping:
    """Exact-model backstepping of an experiment (its analytic plant, ``[ideal]``); the
    registry checks :func:`_ideal_unavailable` first."""
    return IdealBackstepping(config.build_plant(), config.ideal.gains)


register_law("ideal", ideal_from_config, table="ideal", available=_ideal_unavailable,
             builtin=True, description="exact-model backstepping (knows f_i and g_i)")
