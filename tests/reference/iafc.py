"""Reference of Wang's indirect adaptive fuzzy control (IAFC), Example 1's comparison.

For x_2' = f(x) + g(x) u, with e = y_m - x_1, E = (e, e') and k = (k_1, k_2) the
coefficients of s^2 + k_1 s + k_2 (the paper's k = (2, 1): s^2 + 2 s + 1):

    u        = ( -theta_f . xi(x) + y_m'' + k_2 e + k_1 e' ) / ( theta_g . xi(x) )
    theta_f' = -gamma_f (E . P b) xi(x),     theta_g' = -gamma_g (E . P b) xi(x) u

with b = (0, 1), so P b is P's second column. Optional projection: an entry of theta_g at
or below epsilon does not decrease further. The adaptive state is (theta_f, theta_g).
"""

from __future__ import annotations

import numpy as np

from .afbc import Output
from .fuzzy import basis


class ReferenceIAFC:
    def __init__(self, memberships, *, gamma_f=50.0, gamma_g=1.0, k=(2.0, 1.0),
                 p_matrix=((15.0, 5.0), (5.0, 5.0)), projection=False, epsilon=0.1,
                 init_range=2.0, seed=0):
        self.memberships = tuple(memberships)
        self.gamma_f, self.gamma_g = gamma_f, gamma_g
        self.k1, self.k2 = k
        self.pb = np.array([p_matrix[0][1], p_matrix[1][1]], dtype=float)
        self.projection, self.epsilon = projection, epsilon
        self.init_range, self.seed = init_range, seed
        self.n_rules = int(np.prod([len(m.centres) for m in self.memberships]))

    def initial_adaptive_state(self) -> np.ndarray:
        theta = np.random.default_rng(self.seed).uniform(
            -self.init_range, self.init_range, 2 * self.n_rules)
        if self.projection:
            theta[self.n_rules:] = np.maximum(theta[self.n_rules:], self.epsilon)
        return theta

    def __call__(self, t, x, adaptive, ref) -> Output:
        adaptive = np.asarray(adaptive, dtype=float)
        xi = basis(self.memberships, x)
        theta_f, theta_g = adaptive[: self.n_rules], adaptive[self.n_rules:]
        e, de = ref[0] - x[0], ref[1] - x[1]
        u = (-(theta_f @ xi) + ref[2] + self.k2 * e + self.k1 * de) / (theta_g @ xi)
        s = e * self.pb[0] + de * self.pb[1]  # E^T P b
        rate_f = -self.gamma_f * s * xi
        rate_g = -self.gamma_g * s * u * xi
        if self.projection:
            stuck = (theta_g <= self.epsilon) & (rate_g < 0)
            rate_g = np.where(stuck, 0.0, rate_g)
        return Output(float(u), np.concatenate([rate_f, rate_g]), np.array([-e, -de]))
