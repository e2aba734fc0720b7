"""Reference signals y_m(t) with their exact time derivatives (paper Sec. 6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fuzzyctl.errors import ConfigError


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

    def derivatives(self, t: float, order: int = 2) -> np.ndarray:
        """[y_m, y_m', ..., y_m^(order)] at time t."""
        a = np.asarray(self.amplitudes, dtype=float)
        w = np.asarray(self.frequencies, dtype=float)
        p = np.asarray(self.phases, dtype=float) if self.phases else np.zeros_like(a)
        out = np.empty(order + 1)
        for k in range(order + 1):
            out[k] = np.sum(a * w**k * np.sin(w * t + p + k * np.pi / 2))
        out[0] += self.offset
        return out

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        a = np.asarray(self.amplitudes, dtype=float)
        w = np.asarray(self.frequencies, dtype=float)
        p = np.asarray(self.phases, dtype=float) if self.phases else np.zeros_like(a)
        return self.offset + np.sum(a * np.sin(np.multiply.outer(t, w) + p), axis=-1)
