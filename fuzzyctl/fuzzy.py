"""Takagi-Sugeno fuzzy basis with Gaussian memberships (paper Sec. 3.2, Eqs. 12-16).

The rule base of a step is the full grid over its inputs x_1..x_i: with m_j
memberships on input j there are prod_j m_j rules. Singleton fuzzifier, product
inference and centre-average defuzzification give the normalised basis

    xi^l(x) = prod_j mu_j^l(x_j) / sum_l prod_j mu_j^l(x_j)          (Eq. 14)

so that sum_l xi^l(x) = 1 (a partition of unity).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fuzzyctl.errors import ConfigError
from fuzzyctl.jet import Jet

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
        self.rule_index = np.array(list(itertools.product(*(range(c) for c in counts))), dtype=int)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_rules(self) -> int:
        return self.rule_index.shape[0]

    def _check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.n_inputs:
            raise ValueError(
                f"trailing dimension of x must be {self.n_inputs}, got shape {x.shape}"
            )
        return x

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The normalised basis xi(x), Eq. (14); rows sum to one.

        Computed from log-weights shifted by their maximum, so states far outside the
        membership range (where every grade underflows) still give a valid partition.
        """
        x = self._check(x)
        log_w = 0.0
        for j, m in enumerate(self.inputs):
            c = np.asarray(m.centres)[self.rule_index[:, j]]
            w = np.asarray(m.widths)[self.rule_index[:, j]]
            u = (x[..., j, None] - c) / w
            log_w = log_w - 0.5 * u * u
        w = np.exp(log_w - np.max(log_w, axis=-1, keepdims=True))
        return w / np.sum(w, axis=-1, keepdims=True)

    def jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """xi(x) and d xi / d x, shapes ``(..., n_rules)`` and ``(..., n_rules, n_inputs)``.

        With w_l = prod_j mu_j^l and d ln mu / dx_j = -(x_j - c)/w^2 =: s_lj,
        d xi_l / d x_j = xi_l (s_lj - sum_k xi_k s_kj).
        """
        x = self._check(x)
        xi = self(x)
        slopes = []
        for j, m in enumerate(self.inputs):
            c = np.asarray(m.centres)[self.rule_index[:, j]]
            w = np.asarray(m.widths)[self.rule_index[:, j]]
            slopes.append(-(x[..., j, None] - c) / (w * w))
        s = np.stack(slopes, axis=-1)  # (..., n_rules, n_inputs)
        mean_s = np.einsum("...l,...lj->...j", xi, s)
        return xi, xi[..., None] * (s - mean_s[..., None, :])

    def jet(self, xs: Sequence[Jet]) -> Jet:
        """xi as a batch of jets over the rules (exact derivatives of any order)."""
        if len(xs) != self.n_inputs:
            raise ValueError(f"expected {self.n_inputs} input jets, got {len(xs)}")
        weight = None
        for j, m in enumerate(self.inputs):
            u = (xs[j] - np.asarray(m.centres)) * (1.0 / np.asarray(m.widths))
            log_mu = u * u * -0.5
            log_mu = log_mu - float(np.max(log_mu.value))  # a common factor: cancels below
            grades = log_mu.exp()[self.rule_index[:, j]]
            weight = grades if weight is None else weight * grades
        return weight / weight.sum(axis=0)
