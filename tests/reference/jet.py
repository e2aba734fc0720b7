"""Truncated multivariate Taylor polynomials ("jets") for exact derivatives.

The backstepping law needs d alpha_{i-1} / d x_l exactly (Eqs. 41, 51), and alpha_{i-1}
itself contains |d alpha_{i-2} / d x| through phi_{i-1}: for an order-n plant the first
virtual control must be differentiated n-1 times. A jet of order K carries every partial
derivative up to total order K; arithmetic and the few elementary functions the law uses
propagate them exactly (forward-mode automatic differentiation of any order).

A jet's coefficients are Taylor coefficients: f(x0 + h) = sum_a c_a h^a over the
multi-indices a with |a| <= K, so c_a = (d^a f)(x0) / a!. The first-order coefficients are
the gradient. Jets may carry leading batch dimensions (used for a vector of fuzzy rules).
"""

from __future__ import annotations

import itertools
import math
from functools import cache

import numpy as np


class JetSpace:
    """The monomials of total degree <= ``order`` in ``n_vars`` variables, and their algebra."""

    def __init__(self, n_vars: int, order: int):
        if n_vars < 1 or order < 0:
            raise ValueError(f"need n_vars >= 1 and order >= 0, got {n_vars}, {order}")
        self.n_vars = n_vars
        self.order = order
        monomials = [
            a
            for degree in range(order + 1)
            for a in itertools.product(range(degree + 1), repeat=n_vars)
            if sum(a) == degree
        ]
        # Graded order: constant first, then e_1..e_n (so coef[1:n+1] is the gradient).
        monomials.sort(key=lambda a: (sum(a), tuple(-ai for ai in a)))
        self.monomials = monomials
        index = {a: k for k, a in enumerate(monomials)}
        m = len(monomials)
        self.size = m
        product = np.zeros((m, m, m))
        for i, a in enumerate(monomials):
            for j, b in enumerate(monomials):
                c = tuple(ai + bi for ai, bi in zip(a, b, strict=True))
                if c in index:
                    product[i, j, index[c]] = 1.0
        self._product = product
        # Derivative maps: d/dh_l sends c_{b + e_l} (b_l + 1) to position b.
        self._deriv = []
        for var in range(n_vars):
            src = np.zeros(m, dtype=int)
            scale = np.zeros(m)
            for k, b in enumerate(monomials):
                up = tuple(bi + (1 if i == var else 0) for i, bi in enumerate(b))
                if up in index:
                    src[k] = index[up]
                    scale[k] = b[var] + 1
            self._deriv.append((src, scale))

    def variables(self, x0: np.ndarray) -> list[Jet]:
        """Jets of the coordinates x_l = x0_l + h_l."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n_vars,):
            raise ValueError(f"x0 must have shape ({self.n_vars},), got {x0.shape}")
        out = []
        for var in range(self.n_vars):
            coef = np.zeros(self.size)
            coef[0] = x0[var]
            if self.order >= 1:
                coef[1 + var] = 1.0
            out.append(Jet(self, coef))
        return out

    def constant(self, value: float | np.ndarray) -> Jet:
        value = np.asarray(value, dtype=float)
        coef = np.zeros(value.shape + (self.size,))
        coef[..., 0] = value
        return Jet(self, coef)


@cache
def _tanh_derivative_polys(order: int) -> tuple[np.polynomial.Polynomial, ...]:
    """P_k with d^k tanh(s)/ds^k = P_k(tanh s): P_0 = t, P_{k+1} = P_k'(t) (1 - t^2)."""
    t = np.polynomial.Polynomial([0.0, 1.0])
    polys = [t]
    for _ in range(order):
        polys.append(polys[-1].deriv() * (1 - t * t))
    return tuple(polys)


class Jet:
    """A truncated Taylor polynomial; supports +, -, *, /, and a few elementary functions."""

    __slots__ = ("space", "coef")
    __array_priority__ = 1000  # numpy scalars defer to Jet operators

    def __init__(self, space: JetSpace, coef: np.ndarray):
        self.space = space
        self.coef = coef

    # --- access ---------------------------------------------------------------------------
    @property
    def value(self) -> np.ndarray:
        return self.coef[..., 0]

    @property
    def gradient(self) -> np.ndarray:
        """First partial derivatives (valid while the jet's order is >= 1)."""
        return self.coef[..., 1 : 1 + self.space.n_vars]

    def __getitem__(self, key) -> Jet:
        return Jet(self.space, self.coef[key])

    # --- arithmetic -----------------------------------------------------------------------
    def _lift(self, other) -> Jet:
        return other if isinstance(other, Jet) else self.space.constant(other)

    def __add__(self, other) -> Jet:
        if isinstance(other, Jet):
            return Jet(self.space, self.coef + other.coef)
        if np.ndim(other) == 0:
            coef = self.coef.copy()
            coef[..., 0] += other
            return Jet(self.space, coef)
        return Jet(self.space, self.coef + self.space.constant(other).coef)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(self.space, -self.coef)

    def __sub__(self, other) -> Jet:
        return self + (-other)

    def __rsub__(self, other) -> Jet:
        return (-self) + other

    def __mul__(self, other) -> Jet:
        if isinstance(other, Jet):
            a, b = self.coef, other.coef
            order = self.space.order
            if order == 0:
                return Jet(self.space, a * b)
            if order == 1:  # dual numbers: (a0 + a'h)(b0 + b'h) = a0 b0 + (a0 b' + a' b0) h
                a0, b0 = a[..., :1], b[..., :1]
                coef = a0 * b + a * b0
                coef[..., 0] -= (a0 * b0)[..., 0]
                return Jet(self.space, coef)
            return Jet(self.space, np.einsum("...i,...j,ijk->...k", a, b, self.space._product))
        return Jet(self.space, self.coef * np.asarray(other)[..., None])

    __rmul__ = __mul__

    def __truediv__(self, other) -> Jet:
        if isinstance(other, Jet):
            return self * other.reciprocal()
        return Jet(self.space, self.coef / np.asarray(other)[..., None])

    def __rtruediv__(self, other) -> Jet:
        return self.reciprocal() * other

    def sum(self, axis: int = 0) -> Jet:
        """Sum over a batch axis (never the coefficient axis)."""
        if axis < 0:
            axis -= 1
        return Jet(self.space, self.coef.sum(axis=axis))

    def prod(self, axis: int = 0) -> Jet:
        """Product over a batch axis."""
        moved = np.moveaxis(self.coef, axis if axis >= 0 else axis - 1, 0)
        out = Jet(self.space, moved[0])
        for k in range(1, moved.shape[0]):
            out = out * Jet(self.space, moved[k])
        return out

    # --- elementary functions -------------------------------------------------------------
    def compose(self, derivatives: list[np.ndarray]) -> Jet:
        """f(self) from f^(k)(self.value), k = 0..order (Taylor composition)."""
        order = self.space.order
        if order == 0:
            return Jet(self.space, np.asarray(derivatives[0], dtype=float)[..., None] + 0.0)
        if order == 1:
            coef = self.coef * np.asarray(derivatives[1])[..., None]
            coef[..., 0] = derivatives[0]
            return Jet(self.space, coef)
        h = Jet(self.space, self.coef.copy())
        h.coef[..., 0] = 0.0
        out = self.space.constant(derivatives[0])
        power = None
        for k in range(1, order + 1):
            power = h if power is None else power * h
            out = out + power * (derivatives[k] / math.factorial(k))
        return out

    def exp(self) -> Jet:
        e = np.exp(self.value)
        return self.compose([e] * (self.space.order + 1))

    def tanh(self) -> Jet:
        t = np.tanh(self.value)
        return self.compose([p(t) for p in _tanh_derivative_polys(self.space.order)])

    def power(self, p: float) -> Jet:
        v = self.value
        derivs, falling = [], 1.0
        for k in range(self.space.order + 1):
            derivs.append(falling * v ** (p - k))
            falling *= p - k
        return self.compose(derivs)

    def sqrt(self) -> Jet:
        return self.power(0.5)

    def reciprocal(self) -> Jet:
        return self.power(-1.0)

    def abs(self) -> Jet:
        """|f|: exact wherever f != 0 (the subgradient 0 is used at f = 0)."""
        return self * np.sign(self.value)

    def deriv(self, var: int) -> Jet:
        """d/dx_var; the result is exact up to order ``order - 1`` (top terms become 0)."""
        src, scale = self.space._deriv[var]
        return Jet(self.space, self.coef[..., src] * scale)


def _sin_cos_derivatives(value: np.ndarray, order: int, start: int) -> list[np.ndarray]:
    """d^k/ds^k of sin (start=0) or cos (start=1) at ``value``, k = 0..order."""
    cycle = [np.sin(value), np.cos(value), -np.sin(value), -np.cos(value)]
    return [cycle[(start + k) % 4] for k in range(order + 1)]


def sin(x):
    """sin for floats, arrays and jets (so one plant definition serves both)."""
    if isinstance(x, Jet):
        return x.compose(_sin_cos_derivatives(x.value, x.space.order, 0))
    return np.sin(x)


def cos(x):
    """cos for floats, arrays and jets."""
    if isinstance(x, Jet):
        return x.compose(_sin_cos_derivatives(x.value, x.space.order, 1))
    return np.cos(x)


def exp(x):
    """exp for floats, arrays and jets."""
    return x.exp() if isinstance(x, Jet) else np.exp(x)
