"""Reference signals y_m(t) with their exact time derivatives (paper Sec. 6)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core.taylor import INLINE, JIT
from fuzzyctl.errors import ConfigError


class Signal(NamedTuple):
    """A :class:`SineSum` packed for the compiled kernels."""

    amplitudes: np.ndarray
    frequencies: np.ndarray
    phases: np.ndarray
    offset: float


@njit(**INLINE)
def signal_value(sig, t):
    """offset + sum_k a_k sin(w_k t + p_k)."""
    out = sig.offset
    for k in range(sig.amplitudes.shape[0]):
        out += sig.amplitudes[k] * math.sin(sig.frequencies[k] * t + sig.phases[k])
    return out


@njit(**INLINE)
def signal_derivatives(sig, t, out):
    """[y, y', ..., y^(len(out) - 1)] at t into out: d^j/dt^j a sin(w t + p) =
    a w^j sin(w t + p + j pi / 2)."""
    out[:] = 0.0
    for k in range(sig.amplitudes.shape[0]):
        arg = sig.frequencies[k] * t + sig.phases[k]
        s, c = math.sin(arg), math.cos(arg)
        scale = sig.amplitudes[k]
        for j in range(out.shape[0]):
            r = j % 4
            out[j] += scale * (s if r == 0 else (c if r == 1 else (-s if r == 2 else -c)))
            scale *= sig.frequencies[k]
    out[0] += sig.offset


@njit(**JIT)
def _derivatives(sig, t, out):
    signal_derivatives(sig, t, out)


@dataclass(frozen=True)
class SineSum:
    """y_m(t) = offset + sum_k amplitude_k sin(frequency_k t + phase_k).

    Units are those of the tracked output (rad for the examples); frequencies in rad/s.
    An empty sum is the regulation reference y_m = offset.
    """

    amplitudes: tuple[float, ...] = ()
    frequencies: tuple[float, ...] = ()
    phases: tuple[float, ...] = ()
    offset: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.amplitudes)
        if len(self.frequencies) != n or (self.phases and len(self.phases) != n):
            raise ConfigError(
                "reference amplitudes, frequencies and phases must have equal lengths, got "
                f"{n}, {len(self.frequencies)}, {len(self.phases)}"
            )

    def kernel(self) -> Signal:
        a = np.asarray(self.amplitudes, dtype=float)
        p = np.asarray(self.phases, dtype=float) if self.phases else np.zeros_like(a)
        return Signal(a, np.asarray(self.frequencies, dtype=float), p, float(self.offset))

    def derivatives(self, t: float, order: int = 2) -> np.ndarray:
        """[y_m, y_m', ..., y_m^(order)] at time t."""
        out = np.empty(order + 1)
        _derivatives(self.kernel(), float(t), out)
        return out

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        a = np.asarray(self.amplitudes, dtype=float)
        w = np.asarray(self.frequencies, dtype=float)
        p = np.asarray(self.phases, dtype=float) if self.phases else np.zeros_like(a)
        return self.offset + np.sum(a * np.sin(np.multiply.outer(t, w) + p), axis=-1)
