"""Reference Takagi-Sugeno basis on the full rule grid (Eqs. 12-16), numpy and jets.

``inputs`` is a sequence of membership descriptions with ``centres`` and ``widths``
(the library's GaussianMemberships, read as plain data). Rules are enumerated with
itertools.product over the memberships of each input, the same order as the library.
"""

from __future__ import annotations

import itertools

import numpy as np

from .jet import Jet


def rules(inputs) -> list[tuple[int, ...]]:
    """Rule l = (membership of input 1, ..., membership of input i)."""
    return list(itertools.product(*(range(len(m.centres)) for m in inputs)))


def grade(m, k: int, x):
    """mu_k(x) = exp(-((x - c_k) / w_k)^2 / 2) (x a float or a Jet)."""
    u = (x - m.centres[k]) * (1.0 / m.widths[k])
    return (u * u * -0.5).exp() if isinstance(u, Jet) else np.exp(-0.5 * u * u)


def basis(inputs, x) -> np.ndarray:
    """xi(x): one entry per rule, Eq. (14): prod_j mu_j^l(x_j) / sum_l prod_j mu_j^l(x_j)."""
    weights = np.array([np.prod([grade(m, r[j], x[j]) for j, m in enumerate(inputs)])
                        for r in rules(inputs)])
    return weights / weights.sum()


def basis_jet(inputs, xs: list[Jet]) -> list[Jet]:
    """xi as a list of jets (one per rule), from the input jets xs[j]."""
    weights = []
    for r in rules(inputs):
        w = None
        for j, m in enumerate(inputs):
            g = grade(m, r[j], xs[j])
            w = g if w is None else w * g
        weights.append(w)
    total = weights[0]
    for w in weights[1:]:
        total = total + w
    inv = total.reciprocal()
    return [w * inv for w in weights]


def norm_sq_jet(inputs, xs: list[Jet]) -> Jet:
    """||xi||^2 = sum_l xi_l^2 over the rule grid, as a jet."""
    out = None
    for xi in basis_jet(inputs, xs):
        out = xi * xi if out is None else out + xi * xi
    return out
