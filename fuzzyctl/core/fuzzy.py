"""Takagi-Sugeno fuzzy basis with Gaussian memberships (paper Sec. 3.2, Eqs. 12-16), compiled.

The rule base of a step is the full grid over its inputs x_1..x_i: with m_j
memberships on input j there are prod_j m_j rules. Singleton fuzzifier, product
inference and centre-average defuzzification give the normalised basis

    xi^l(x) = prod_j mu_j^l(x_j) / sum_l prod_j mu_j^l(x_j)          (Eq. 14)

so that sum_l xi^l(x) = 1 (a partition of unity). Grades are computed from log-grades
shifted by their maximum per input (a common factor that cancels), so states far outside
the memberships still give a valid partition.

On the full grid the squared norm factorises, since sum_l prod_j a_j^{l_j} =
prod_j sum_c a_{j,c}:

    ||xi(x)||^2 = prod_j ( sum_c mu_jc(x_j)^2 ) / ( sum_c mu_jc(x_j) )^2

which the AFBC law evaluates (on jets, with all its derivatives) at a cost linear in the
number of memberships instead of the number of rules (tests check it against the rules).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from numba import njit
from numba.extending import overload

from fuzzyctl.core import taylor as tj
from fuzzyctl.core.taylor import JIT
from fuzzyctl.errors import ConfigError

#: Default memberships per input: five Gaussians evenly spread over [-range, range].
DEFAULT_MEMBERSHIPS = 5


@dataclass(frozen=True)
class GaussianMemberships:
    """Gaussian membership functions of one input: mu_k(x) = exp(-((x - c_k) / w_k)^2 / 2).

    Attributes:
        centres: membership centres c_k (state units).
        widths: standard deviations w_k > 0 (state units), one per centre.
    """

    centres: tuple[float, ...]
    widths: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.centres) == 0:
            raise ConfigError("a fuzzy input needs at least one membership centre")
        if len(self.centres) != len(self.widths):
            raise ConfigError(
                f"membership centres and widths must have equal length, got "
                f"{len(self.centres)} centres and {len(self.widths)} widths"
            )
        if any(not np.isfinite(w) or w <= 0 for w in self.widths):
            raise ConfigError(f"membership widths must be finite and > 0, got {self.widths}")

    @classmethod
    def evenly_spaced(
        cls, half_range: float, count: int = DEFAULT_MEMBERSHIPS
    ) -> GaussianMemberships:
        """``count`` Gaussians with centres evenly spread over [-half_range, half_range].

        Neighbouring memberships cross at exp(-1/2) ~ 0.61 (width = half the centre
        spacing), our reading of Fig. 2; a single membership gets width = half_range.
        """
        if not np.isfinite(half_range) or half_range <= 0:
            raise ConfigError(f"membership half_range must be finite and > 0, got {half_range}")
        if count < 1:
            raise ConfigError(f"membership count must be >= 1, got {count}")
        if count == 1:
            return cls(centres=(0.0,), widths=(float(half_range),))
        centres = np.linspace(-half_range, half_range, count)
        spacing = float(centres[1] - centres[0])
        return cls(centres=tuple(float(c) for c in centres), widths=(spacing / 2,) * count)

    @classmethod
    def from_config(cls, data: dict, *, where: str = "memberships") -> GaussianMemberships:
        """From a table {centres, widths} or {half_range, count} (count defaults to 5)."""
        keys = set(data)
        if keys <= {"half_range", "count"} and "half_range" in keys:
            return cls.evenly_spaced(float(data["half_range"]),
                                     int(data.get("count", DEFAULT_MEMBERSHIPS)))
        if keys == {"centres", "widths"}:
            return cls(tuple(map(float, data["centres"])), tuple(map(float, data["widths"])))
        raise ConfigError(
            f"{where} must be a table with keys (half_range[, count]) or (centres, widths), "
            f"got keys {sorted(keys)}"
        )

    def evaluate(self, x: np.ndarray) -> np.ndarray:
        """Membership grades, shape ``x.shape + (count,)``."""
        c = np.asarray(self.centres)
        w = np.asarray(self.widths)
        u = (np.asarray(x, dtype=float)[..., None] - c) / w
        return np.exp(-0.5 * u * u)


class MembershipTable(NamedTuple):
    """Memberships of one or more bases, flattened for the compiled kernels.

    Input j of basis b has ``count[b, j]`` memberships starting at ``offset[b, j]`` in
    ``centres`` / ``inv_widths`` (1 / w).
    """

    centres: np.ndarray
    inv_widths: np.ndarray
    offset: np.ndarray
    count: np.ndarray


def membership_table(bases: Sequence[Sequence[GaussianMemberships] | None],
                     n_inputs: int | None = None) -> MembershipTable:
    """Pack bases (each a sequence of per-input memberships, or None for no basis)."""
    width = n_inputs or max([len(b) for b in bases if b] or [1])
    offset = np.zeros((max(len(bases), 1), width), dtype=np.int64)
    count = np.zeros_like(offset)
    centres: list[float] = []
    inv_widths: list[float] = []
    for b, inputs in enumerate(bases):
        for j, m in enumerate(inputs or ()):
            offset[b, j], count[b, j] = len(centres), len(m.centres)
            centres.extend(m.centres)
            inv_widths.extend(1.0 / np.asarray(m.widths, dtype=float))
    return MembershipTable(np.array(centres + [0.0]), np.array(inv_widths + [1.0]),
                           offset, count)


@njit(**JIT)
def _log_grades(table, b, j, value, out):
    """log mu_jc(x_j) - max_c log mu_jc(x_j) for the memberships c of input j of basis b;
    returns how many."""
    off, cnt = table.offset[b, j], table.count[b, j]
    top = -math.inf
    for c in range(cnt):
        u = (value - table.centres[off + c]) * table.inv_widths[off + c]
        out[c] = -0.5 * u * u
        top = max(top, out[c])
    for c in range(cnt):
        out[c] -= top
    return cnt


@njit(**JIT)
def basis(table, b, rules, x, grades, out):
    """xi(x) of basis b on the rule grid ``rules`` (R, n_inputs), Eq. (14), into out (R,).

    ``grades`` is work space (n_inputs, max memberships)."""
    n_inputs = rules.shape[1]
    for j in range(n_inputs):
        cnt = _log_grades(table, b, j, x[j], grades[j])
        for c in range(cnt):
            grades[j, c] = math.exp(grades[j, c])
    total = 0.0
    for r in range(rules.shape[0]):
        w = grades[0, rules[r, 0]]
        for j in range(1, n_inputs):
            w *= grades[j, rules[r, j]]
        out[r] = w
        total += w
    for r in range(rules.shape[0]):
        out[r] /= total


@njit(**JIT)
def basis_jacobian(table, b, rules, x, grades, xi, jac):
    """xi(x) into xi (R,) and d xi / d x into jac (R, n_inputs).

    With s_lj = d ln mu_j^l / d x_j = -(x_j - c) / w^2, d xi_l / d x_j =
    xi_l (s_lj - sum_k xi_k s_kj)."""
    basis(table, b, rules, x, grades, xi)
    for j in range(rules.shape[1]):
        mean = 0.0
        off = table.offset[b, j]
        for r in range(rules.shape[0]):
            c = off + rules[r, j]
            s = -(x[j] - table.centres[c]) * table.inv_widths[c] ** 2
            jac[r, j] = s
            mean += xi[r] * s
        for r in range(rules.shape[0]):
            jac[r, j] = xi[r] * (jac[r, j] - mean)


def _norm_sq_scalar(space, table, b, xs):
    """||xi(x)||^2 of basis b (Eq. 14 on the full grid, factorised: see the module
    docstring), from the values xs[j] of its inputs j = 0..n_inputs - 1 (order 0)."""
    out = tj.const_like(space, xs[0], 1.0)
    for j in range(table.count.shape[1]):
        off, cnt = table.offset[b, j], table.count[b, j]
        if cnt == 0:
            break
        top = _top_log_grade(table, off, cnt, tj.value(xs[j]))
        s1 = tj.const_like(space, xs[0], 0.0)
        s2 = tj.const_like(space, xs[0], 0.0)
        for c in range(cnt):
            u = tj.scale(space, tj.shift(space, xs[j], -table.centres[off + c]),
                         table.inv_widths[off + c])
            grade = tj.exp(space, tj.shift(space, tj.scale(space, tj.mul(space, u, u), -0.5), -top))
            s1 = tj.add(space, s1, grade)
            s2 = tj.add(space, s2, tj.mul(space, grade, grade))
        ratio = tj.mul(space, s2, tj.reciprocal(space, tj.mul(space, s1, s1)))
        out = tj.mul(space, out, ratio)
    return out


@njit(**JIT)
def _top_log_grade(table, off, cnt, value):
    """max_c log mu_jc(value): the factor the grades are shifted by (it cancels)."""
    top = -math.inf
    for c in range(cnt):
        v = (value - table.centres[off + c]) * table.inv_widths[off + c]
        top = max(top, -0.5 * v * v)
    return top


def _norm_sq_array(space, table, b, xs):
    """||xi||^2 as a jet of order K = space.order, xs the coordinate jets x_j + h_j
    (:func:`fuzzyctl.core.taylor.variables_like`).

    Each factor r_j = (sum_c mu_jc^2) / (sum_c mu_jc)^2 depends on h_j alone, so it is a
    power series in one variable, built from the Gaussians' own series
    mu(x + h) = mu(x) sum_k (-w)^k He_k(v) h^k / k!, v = (x - c) w, w = 1 / width
    (He_k the probabilists' Hermite polynomials: He_{k+1} = v He_k - k He_{k-1}); the jet
    of the product has coefficient prod_j r_j[a_j] on the monomial h^a (0 where a names a
    variable that is no input). A few scalar loops per input, where the general jet
    arithmetic takes a dozen operations per membership; work rows come from the arena
    (each of size >= order + 1)."""
    order = space.order
    width = table.count.shape[1]
    grade, s1, s2 = tj.row(space), tj.row(space), tj.row(space)
    inv, factor, out = tj.row(space), tj.row(space), tj.row(space)
    out[:] = 1.0
    n_inputs = 0
    for j in range(width):
        off, cnt = table.offset[b, j], table.count[b, j]
        if cnt == 0:
            break
        n_inputs = j + 1
        x = xs[j, 0]
        top = _top_log_grade(table, off, cnt, x)
        s1[: order + 1] = 0.0
        s2[: order + 1] = 0.0
        for c in range(cnt):
            w = table.inv_widths[off + c]
            v = (x - table.centres[off + c]) * w
            scale = math.exp(-0.5 * v * v - top)
            he_prev, he = 0.0, 1.0  # He_{k-1}, He_k
            for k in range(order + 1):
                grade[k] = scale * he * space.inv_factorial[k]
                he_prev, he = he, v * he - k * he_prev
                scale *= -w
            for k in range(order + 1):
                s1[k] += grade[k]
                for a in range(k + 1):
                    s2[k] += grade[a] * grade[k - a]
        inv[0] = 1.0 / s1[0]  # the series of 1 / s1
        for k in range(1, order + 1):
            acc = 0.0
            for a in range(1, k + 1):
                acc += s1[a] * inv[k - a]
            inv[k] = -acc * inv[0]
        for k in range(order + 1):  # r_j = s2 inv^2
            total = 0.0
            for a in range(k + 1):
                inv_sq = 0.0
                for e in range(k - a + 1):
                    inv_sq += inv[e] * inv[k - a - e]
                total += s2[a] * inv_sq
            factor[k] = total
        for t in range(space.size):
            out[t] *= factor[space.exponents[t, j]]
    for t in range(space.size):
        for var in range(n_inputs, space.n_vars):
            if space.exponents[t, var] != 0:
                out[t] = 0.0
    return out


def norm_sq(space, table, b, xs):
    """||xi(x)||^2 of basis b (Eq. 14 factorised), as a jet like ``xs``: a float from the
    inputs' values (order 0), or the jet of order ``space.order`` from the coordinate
    jets of its inputs (the law's ``variables_like``)."""
    if numba.config.DISABLE_JIT:
        return (_norm_sq_scalar if np.ndim(xs) == 1 else _norm_sq_array)(space, table, b, xs)
    return _norm_sq_entry(space, table, b, xs)


@overload(norm_sq, jit_options=JIT)
def _norm_sq_typer(space, table, b, xs):
    return _norm_sq_scalar if xs.ndim == 1 else _norm_sq_array


@njit(**JIT)
def _norm_sq_entry(space, table, b, xs):
    """Python's way into the compiled :func:`norm_sq` (an implementation compiled for the
    overload has no Python wrapper in numba's cache, so it must not be cached twice)."""
    return norm_sq(space, table, b, xs)


class FuzzyBasis:
    """Normalised T-S basis xi(x) on the full rule grid over ``len(inputs)`` inputs.

    Evaluation is vectorised over a leading batch of states: ``x`` has shape
    ``(..., n_inputs)`` and ``xi`` shape ``(..., n_rules)``.
    """

    def __init__(self, inputs: Sequence[GaussianMemberships]):
        if len(inputs) == 0:
            raise ConfigError("a fuzzy basis needs at least one input")
        self.inputs = tuple(inputs)
        counts = [len(m.centres) for m in self.inputs]
        # rule_index[l, j] = which membership of input j rule l uses.
        self.rule_index = np.array(list(itertools.product(*(range(c) for c in counts))),
                                   dtype=np.int64)
        self.table = membership_table([self.inputs])

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_rules(self) -> int:
        return self.rule_index.shape[0]

    def check(self, x: np.ndarray) -> np.ndarray:
        """x as a float array whose trailing dimension is the number of inputs."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.n_inputs:
            raise ValueError(
                f"trailing dimension of x must be {self.n_inputs}, got shape {x.shape}"
            )
        return x

    def _grades(self) -> np.ndarray:
        return np.empty((self.n_inputs, int(self.table.count.max())))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The normalised basis xi(x), Eq. (14); rows sum to one."""
        x = self.check(x)
        flat = np.ascontiguousarray(x.reshape(-1, self.n_inputs))
        out = np.empty((flat.shape[0], self.n_rules))
        grades = self._grades()
        for row in range(flat.shape[0]):
            basis(self.table, 0, self.rule_index, flat[row], grades, out[row])
        return out.reshape(x.shape[:-1] + (self.n_rules,))

    def jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """xi(x) and d xi / d x, shapes ``(..., n_rules)`` and ``(..., n_rules, n_inputs)``."""
        x = self.check(x)
        flat = np.ascontiguousarray(x.reshape(-1, self.n_inputs))
        xi = np.empty((flat.shape[0], self.n_rules))
        jac = np.empty((flat.shape[0], self.n_rules, self.n_inputs))
        grades = self._grades()
        for row in range(flat.shape[0]):
            basis_jacobian(self.table, 0, self.rule_index, flat[row], grades, xi[row], jac[row])
        lead = x.shape[:-1]
        return xi.reshape(lead + (self.n_rules,)), jac.reshape(lead + jac.shape[1:])
