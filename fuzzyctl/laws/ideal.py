"""Backstepping that knows f_i and g_i exactly: the ideal the fuzzy law is compared with.

With z_1 = x_1 - y_m, z_i = x_i - alpha_{i-1} (Krstic, Kanellakopoulos & Kokotovic 1995):

    alpha_i = [ -f_i - k_i z_i - g_{i-1} z_{i-1} + alpha_{i-1}' ] / g_i,     u = alpha_n

where alpha_{i-1}' = sum_l d alpha_{i-1}/d x_l (f_l + g_l x_{l+1}) + sum_k d alpha_{i-1}/d
y_m^(k) y_m^(k+1) is computed exactly with jets over (x, y_m, ..., y_m^(n-1)). Then
V = sum z_i^2 / 2 has V' = -sum k_i z_i^2 without disturbances. It does not know D(t, x).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fuzzyctl.control import LawOutput
from fuzzyctl.errors import ConfigError
from fuzzyctl.jet import JetSpace
from fuzzyctl.plants import StrictFeedbackPlant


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
        self._space = JetSpace(2 * n, max(n - 1, 0))

    @property
    def order(self) -> int:
        return self.plant.order

    @property
    def n_adapted(self) -> int:
        return 0

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)

    def __call__(
        self, t: float, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray
    ) -> LawOutput:
        n = self.order
        ref = np.asarray(ref, dtype=float)
        if ref.shape[0] < n + 1:
            raise ValueError(f"ref must hold y_m..y_m^({n}), got {ref.shape[0]} entries")
        v = self._space.variables(np.concatenate([np.asarray(x, dtype=float), ref[:n]]))
        xs, rs = v[:n], v[n:]
        plant = self.plant
        alphas, zs = [], []
        for i in range(n):
            if i == 0:
                z = xs[0] - rs[0]
                prev_rate = rs[1] if n > 1 else ref[1]
            else:
                z = xs[i] - alphas[i - 1]
                prev = alphas[i - 1]
                prev_rate = 0.0
                for l in range(i):
                    drift = plant.f(l, xs) + plant.g(l, xs) * xs[l + 1]
                    prev_rate = prev.deriv(l) * drift + prev_rate
                for k in range(i + 1):  # alpha_{i-1} depends on y_m..y_m^(i)
                    nxt = rs[k + 1] if k + 1 < n else ref[k + 1]
                    prev_rate = prev.deriv(n + k) * nxt + prev_rate
            rhs = z * (-self.gains[i]) - plant.f(i, xs) + prev_rate
            if i > 0:
                rhs = rhs - plant.g(i - 1, xs) * zs[i - 1]
            alphas.append(rhs / plant.g(i, xs))
            zs.append(z)
        z = np.array([float(zj.value) for zj in zs])
        return LawOutput(float(alphas[-1].value), np.zeros(0), z)
