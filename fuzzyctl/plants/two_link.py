"""The planar two-link arm of ``models/two_link_arm.xml`` in closed form.

    M(q) q'' + C(q, q') q' + G(q) + B q' = tau

with q = (shoulder, elbow), q = 0 hanging down, the elbow angle relative to link 1, and
(Spong, Hutchinson & Vidyasagar, Robot Modeling and Control, Sec. 7.4, with gravity along
-z and the angles measured from the downward vertical):

    M_11 = I_1 + I_2 + m_1 l_c1^2 + m_2 (l_1^2 + l_c2^2 + 2 l_1 l_c2 cos q_2)
    M_12 = M_21 = I_2 + m_2 (l_c2^2 + l_1 l_c2 cos q_2),    M_22 = I_2 + m_2 l_c2^2
    h    = -m_2 l_1 l_c2 sin q_2
    C    = [[h q_2', h (q_1' + q_2')], [-h q_1', 0]]
    G    = g [(m_1 l_c1 + m_2 l_1) sin q_1 + m_2 l_c2 sin(q_1 + q_2), m_2 l_c2 sin(q_1 + q_2)]

The decentralised controller sees, on joint j, everything of row j but M_jj q_j'' as its
unknown term: the off-diagonal inertia M_12 q_2'', the Coriolis and centrifugal terms
(growing as q'^2) and gravity (tests/test_multijoint_models.py checks MuJoCo's qacc
against this to round-off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TwoLinkArm:
    """The parameters of ``models/two_link_arm.xml`` (SI units; its comment lists them)."""

    l1: float = 0.5
    m1: float = 1.2
    lc1: float = 0.25
    i1: float = 0.025
    m2: float = 0.8
    lc2: float = 0.2
    i2: float = 0.012
    damping: tuple[float, float] = (0.3, 0.2)
    gravity: float = 9.81

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), 2 x 2."""
        c2 = math.cos(q[1])
        m22 = self.i2 + self.m2 * self.lc2**2
        m12 = m22 + self.m2 * self.l1 * self.lc2 * c2
        m11 = (self.i1 + self.m1 * self.lc1**2 + self.m2 * self.l1**2 + m22
               + 2 * self.m2 * self.l1 * self.lc2 * c2)
        return np.array([[m11, m12], [m12, m22]])

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q'), 2 x 2 (Christoffel form)."""
        h = -self.m2 * self.l1 * self.lc2 * math.sin(q[1])
        return np.array([[h * qd[1], h * (qd[0] + qd[1])], [-h * qd[0], 0.0]])

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """G(q) (N m)."""
        s1, s12 = math.sin(q[0]), math.sin(q[0] + q[1])
        g = self.gravity
        return np.array([g * ((self.m1 * self.lc1 + self.m2 * self.l1) * s1
                              + self.m2 * self.lc2 * s12), g * self.m2 * self.lc2 * s12])

    def acceleration(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' = M^-1 (tau - C q' - G - B q')."""
        q, qd, tau = (np.asarray(v, dtype=float) for v in (q, qd, tau))
        rhs = (tau - self.coriolis(q, qd) @ qd - self.gravity_torque(q)
               - np.asarray(self.damping) * qd)
        return np.linalg.solve(self.mass_matrix(q), rhs)
