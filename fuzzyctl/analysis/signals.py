"""Measures of a run's signals that the verdict judges and the metrics report: the share
of samples at a command limit (:func:`saturation_fraction`), sign changes of u per second
(:func:`chattering_hz`), the fast part of u (:func:`switching_amplitude`), max |u| and the
control energy (:func:`control_effort`), and the trapezoid integral.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from fuzzyctl.sim.trajectory import Trajectory

SATURATION_TOLERANCE = 1e-6
"""A command within this share of its limit's width (or of the limit) counts as at it."""


def trapezoid(values: np.ndarray, t: np.ndarray) -> float:
    """Integral of ``values`` over ``t`` by the trapezoid rule (0 for fewer than 2 samples)."""
    if len(t) < 2:
        return 0.0
    return float(np.sum((values[1:] + values[:-1]) * np.diff(t)) / 2)


def command_limits(bounds: Mapping[str, Any] | None, control_limit: float | None
                    ) -> list[tuple[str, float, float]]:
    """(which signal, low, high) of every limit a command can sit at."""
    out = []
    act = bounds.get("actuator") if bounds is not None else None
    if act:
        for key in ("ctrlrange", "forcerange_over_gain"):
            if act.get(key) is not None:
                out.append((act["command"], *act[key]))
    if control_limit is not None and math.isfinite(control_limit):
        out.append(("u", -float(control_limit), float(control_limit)))
    motor = bounds.get("motor") if bounds is not None else None
    if motor:  # the drive's voltage limit on u, its torque range on x_3 (both finite)
        if motor.get("voltage_limit") is not None:
            out.append(("u", -float(motor["voltage_limit"]), float(motor["voltage_limit"])))
        low, high = motor.get("torque_range") or (None, None)
        if low is not None and high is not None:
            out.append(("x_3", float(low), float(high)))
    return out


def saturation_fraction(traj: Trajectory, bounds: Mapping[str, Any] | None = None,
                        control_limit: float | None = None, *,
                        limits: list[tuple[str, float, float]] | None = None) -> float | None:
    """Share of samples whose applied command (u, or the motor torque x_3 when the
    actuator's ctrl is x_3) is at a limit: the actuator's ctrlrange, its forcerange / gain,
    ``control_limit`` on u, a motor's voltage limit (u) or torque range (x_3). None when
    the run has no such limit. ``limits``: (signal, low, high) in place of the bounds'."""
    if limits is None:
        limits = command_limits(bounds, control_limit)
    if not limits or not len(traj.t):
        return None
    at = np.zeros(len(traj.t), dtype=bool)
    for signal, lo, hi in limits:
        v = np.asarray(traj.u if signal == "u" else traj.x[:, 2], dtype=float)
        tol = SATURATION_TOLERANCE * max(hi - lo, abs(lo), abs(hi))
        with np.errstate(invalid="ignore"):
            at |= (v <= lo + tol) | (v >= hi - tol)
    return float(np.mean(at))


def chattering_hz(traj: Trajectory) -> float:
    """Sign changes of u per second (zeros and non-finite samples skipped)."""
    u = np.asarray(traj.u, dtype=float)
    s = np.sign(u[np.isfinite(u) & (u != 0.0)])
    span = float(traj.t[-1] - traj.t[0]) if len(traj.t) > 1 else 0.0
    if span <= 0.0 or s.size < 2:
        return 0.0
    return float(np.count_nonzero(s[1:] != s[:-1]) / span)


def control_effort(traj: Trajectory) -> tuple[float, float]:
    """(max |u|, integral of u^2 dt); NaN counted as 0 (no command), inf as the largest
    float."""
    u = np.nan_to_num(np.asarray(traj.u, dtype=float), nan=0.0)
    with np.errstate(over="ignore"):
        return (float(np.max(np.abs(u))) if len(u) else 0.0), trapezoid(u * u, traj.t)


CHATTER_SMOOTHING = 0.02
"""The moving average (s) whose residual is the switching part of u (at least 3 samples)."""


def switching_amplitude(u: np.ndarray, dt: float) -> float:
    """rms of u less its moving average over :data:`CHATTER_SMOOTHING` (>= 3 samples)."""
    u = np.nan_to_num(np.asarray(u, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    m = max(3, int(round(CHATTER_SMOOTHING / dt)) if dt > 0 else 3) | 1
    if u.size < m:
        return 0.0
    smooth = np.convolve(u, np.ones(m) / m, mode="valid")
    rest = u[m // 2: m // 2 + smooth.size] - smooth
    return float(np.sqrt(np.mean(rest * rest)))
