"""Reference signals y_m(t) with their exact time derivatives (paper Sec. 6): sine sums
(:class:`SineSum`) and joint-space trajectories through waypoints (:class:`Waypoints`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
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

    def reference_kernel(self) -> Reference:
        """The sum as a closed loop's reference (:class:`Reference`, no path)."""
        return sine_reference(self)

    def faster(self, factor: float) -> SineSum:
        """The same sum run ``factor`` times as fast, y_m(factor t): each frequency times
        ``factor`` (the amplitudes, phases and offset unchanged)."""
        return replace(self, frequencies=tuple(w * _speed(factor, "the speed factor")
                                               for w in self.frequencies))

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


# ------------------------------------------------- joint-space trajectories (issue 12)


class Reference(NamedTuple):
    """A reference packed for the closed loop: a sine sum plus a piecewise polynomial
    (none: ``breaks`` empty). Segment i covers [breaks[i], breaks[i + 1]] with
    y = sum_k coefficients[i, k] (t - breaks[i])^k; before the first break the path holds
    its first value, after the last ``final``."""

    sines: Signal
    breaks: np.ndarray
    coefficients: np.ndarray
    final: float


_NO_BREAKS = np.zeros(0)
_NO_PIECES = np.zeros((0, 6))


@njit(**INLINE)
def reference_derivatives(ref, t, out):
    """[y_m, y_m', ..., y_m^(len(out) - 1)] at t into out: the sine sum's
    (:func:`signal_derivatives`) plus the path's, each derivative of the polynomial exact
    (d^j/dt^j tau^k = k!/(k-j)! tau^(k-j))."""
    signal_derivatives(ref.sines, t, out)
    m = ref.breaks.shape[0]
    if m == 0:
        return
    if t >= ref.breaks[m - 1]:
        out[0] += ref.final
        return
    if t <= ref.breaks[0]:
        out[0] += ref.coefficients[0, 0]
        return
    i = 0
    while i + 2 < m and t >= ref.breaks[i + 1]:
        i += 1
    tau = t - ref.breaks[i]
    for j in range(out.shape[0]):
        acc = 0.0
        for k in range(ref.coefficients.shape[1] - 1, j - 1, -1):  # Horner in tau
            falling = 1.0
            for r in range(j):
                falling *= k - r
            acc = acc * tau + ref.coefficients[i, k] * falling
        out[j] += acc


@njit(**JIT)
def _reference_derivatives(ref, t, out):
    reference_derivatives(ref, t, out)


def sine_reference(sines: SineSum) -> Reference:
    """A sine sum as a loop reference (no path)."""
    return Reference(sines.kernel(), _NO_BREAKS, _NO_PIECES, 0.0)


TRAJECTORY_KINDS = ("minimum_jerk", "cubic")


@dataclass(frozen=True)
class Waypoints:
    """A joint-space trajectory through ``positions`` at ``times`` (s, increasing).

    ``kind``:

    * ``"minimum_jerk"``: rest to rest on every segment, y = y_a + (y_b - y_a)
      (10 s^3 - 15 s^4 + 6 s^5), s = (t - t_a) / (t_b - t_a): zero velocity and
      acceleration at each waypoint (Flash & Hogan 1985), jerk piecewise continuous;
    * ``"cubic"``: the C^2 cubic spline through the waypoints with zero velocity at the
      first and the last (scipy's ``CubicSpline(bc_type="clamped")``); its jerk is
      piecewise constant, and its acceleration jumps where it meets the holds before the
      first and after the last waypoint.

    Before ``times[0]`` the reference holds ``positions[0]``, after ``times[-1]`` the last
    position. Units are the joint's (rad or m).

    ``speed`` (> 0, default 1) runs the whole trajectory that many times as fast,
    y_m(speed t): waypoint k is reached at ``times[k] / speed``
    (:attr:`scaled_times`), so y_m^(j) is ``speed**j`` times the unscaled one at
    speed t, the positions unchanged. It is what a sweep's reference-speed axis sets
    (``mujoco.joints.N.trajectory.speed``, or ``mujoco.reference_speed`` for every joint
    of a spec at once: :meth:`faster`).
    """

    times: tuple[float, ...]
    positions: tuple[float, ...]
    kind: str = "minimum_jerk"
    speed: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in TRAJECTORY_KINDS:
            raise ConfigError(f"unknown trajectory kind {self.kind!r}; available: "
                              f"{', '.join(TRAJECTORY_KINDS)}")
        if len(self.times) != len(self.positions) or len(self.times) < 2:
            raise ConfigError(
                f"a trajectory needs >= 2 waypoints with one time per position, got "
                f"{len(self.times)} times and {len(self.positions)} positions")
        t = np.asarray(self.times, dtype=float)
        if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
            raise ConfigError(f"trajectory times must be finite and increasing, got "
                              f"{list(self.times)}")
        if not np.all(np.isfinite(np.asarray(self.positions, dtype=float))):
            raise ConfigError(f"trajectory positions must be finite, got "
                              f"{list(self.positions)}")
        _speed(self.speed, "trajectory speed")

    @property
    def scaled_times(self) -> np.ndarray:
        """When each waypoint is reached (s): ``times / speed``."""
        return np.asarray(self.times, dtype=float) / float(self.speed)

    def faster(self, factor: float) -> Waypoints:
        """The same trajectory run ``factor`` times as fast (its speed times ``factor``)."""
        return replace(self, speed=self.speed * _speed(factor, "the speed factor"))

    @property
    def offset(self) -> float:
        """Where the trajectory starts (the centre a derived design uses, as a sine sum's
        offset)."""
        return float(self.positions[0])

    def coefficients(self) -> np.ndarray:
        """(segments, 6) polynomial coefficients in t - t_a, lowest power first (t_a of
        :attr:`scaled_times`)."""
        t = self.scaled_times
        y = np.asarray(self.positions, dtype=float)
        out = np.zeros((len(t) - 1, 6))
        if self.kind == "minimum_jerk":
            span, rise = np.diff(t), np.diff(y)
            out[:, 0] = y[:-1]
            out[:, 3] = 10.0 * rise / span**3
            out[:, 4] = -15.0 * rise / span**4
            out[:, 5] = 6.0 * rise / span**5
            return out
        from scipy.interpolate import CubicSpline

        spline = CubicSpline(t, y, bc_type="clamped")
        out[:, :4] = spline.c[::-1].T  # scipy: highest power first
        return out

    def reference_kernel(self) -> Reference:
        return Reference(SineSum().kernel(), self.scaled_times,
                         np.ascontiguousarray(self.coefficients()), float(self.positions[-1]))

    def derivatives(self, t: float, order: int = 2) -> np.ndarray:
        """[y_m, y_m', ..., y_m^(order)] at time t."""
        out = np.empty(order + 1)
        _reference_derivatives(_kernel_of(self), float(t), out)
        return out

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        kernel = _kernel_of(self)
        flat = np.array([_value(kernel, float(v)) for v in t.ravel()])
        return flat.reshape(t.shape)


@lru_cache(maxsize=256)
def _kernel_of(reference: Waypoints) -> Reference:
    """The kernel of a trajectory, built once (its polynomial coefficients, a spline for
    "cubic"), for the calls that evaluate it point by point; read only."""
    return reference.reference_kernel()


def _speed(value: float, what: str) -> float:
    """A time-scale factor: finite and > 0.

    Raises:
        ConfigError: naming ``what`` and the value.
    """
    if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value)
                                        and value > 0):
        raise ConfigError(f"{what} must be a finite number > 0 (2 = twice as fast), got "
                          f"{value!r}")
    return float(value)


def _value(kernel: Reference, t: float) -> float:
    out = np.empty(1)
    _reference_derivatives(kernel, t, out)
    return float(out[0])
