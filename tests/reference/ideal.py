"""Reference exact-model backstepping (Krstic, Kanellakopoulos & Kokotovic 1995).

z_1 = x_1 - y_m, z_i = x_i - alpha_{i-1}, and

    alpha_i = [ -f_i - k_i z_i - g_{i-1} z_{i-1} + alpha_{i-1}' ] / g_i,     u = alpha_n

with alpha_{i-1}' = sum_l d alpha_{i-1}/d x_l (f_l + g_l x_{l+1})
                  + sum_k d alpha_{i-1}/d y_m^(k) y_m^(k+1),
exact from jets over the 2n variables (x_1..x_n, y_m, .., y_m^(n-1)). Then
V = sum z_i^2 / 2 has V' = -sum k_i z_i^2 on the model (no disturbance).
"""

from __future__ import annotations

import numpy as np

from .afbc import Output
from .jet import JetSpace


class ReferenceIdeal:
    def __init__(self, plant, gains):
        self.plant = plant
        self.gains = tuple(float(k) for k in gains)

    def __call__(self, t, x, adaptive, ref) -> Output:
        n, plant = self.plant.order, self.plant
        ref = np.asarray(ref, dtype=float)
        space = JetSpace(2 * n, max(n - 1, 0))
        v = space.variables(np.concatenate([np.asarray(x, dtype=float), ref[:n]]))
        xs, rs = v[:n], v[n:]  # rs[k] = y_m^(k) as a variable

        def ref_rate(k):  # d/dt of y_m^(k): the next variable, or the last given number
            return rs[k + 1] if k + 1 < n else ref[k + 1]

        alphas, zs = [], []
        for i in range(n):
            if i == 0:
                z = xs[0] - rs[0]
                prev_rate = ref_rate(0)
            else:
                z = xs[i] - alphas[i - 1]
                prev_rate = 0.0
                for l in range(i):
                    xdot_l = plant.f(l, xs) + plant.g(l, xs) * xs[l + 1]
                    prev_rate = alphas[i - 1].deriv(l) * xdot_l + prev_rate
                for k in range(i + 1):
                    prev_rate = alphas[i - 1].deriv(n + k) * ref_rate(k) + prev_rate
            rhs = z * (-self.gains[i]) - plant.f(i, xs) + prev_rate
            if i > 0:
                rhs = rhs - plant.g(i - 1, xs) * zs[i - 1]
            alphas.append(rhs / plant.g(i, xs))
            zs.append(z)
        z = np.array([float(zj.value) for zj in zs])
        return Output(float(alphas[-1].value), np.zeros(0), z)
