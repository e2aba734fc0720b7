"""Performance measures of a trajectory (paper Sec. 6: IAE)."""

from __future__ import annotations

import numpy as np

from fuzzyctl.trajectory import Trajectory

#: max |e| is taken after this time (s): the transient excluded (every study uses it).
TRANSIENT = 5.0


def _trapezoid(values: np.ndarray, t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.sum((values[1:] + values[:-1]) * np.diff(t)) / 2)


def compute_metrics(
    traj: Trajectory, *, transient: float = TRANSIENT, sample_period: float = 0.01
) -> dict[str, float | None]:
    """IAE two ways, and bounds of error and control.

    * ``iae``: integral of |x_1 - y_m| dt (trapezoid), the paper's definition.
    * ``iae_sum``: sum of |e_k| over samples every ``sample_period`` s (the paper's 0.01 s
      step) with no dt: what the paper's printed values look like (EQUATIONS.md, open
      point 6). Taken on that fixed grid so it does not change with the integration step.
    * ``max_error_after_transient``: max |e| for t >= ``transient`` s (None if none).
    * ``max_control``: max |u|; ``control_energy``: integral of u^2 dt.
    """
    e = np.abs(traj.error)
    # the sample nearest to each point of the sample_period grid (exact when it divides)
    grid = np.arange(0.0, float(traj.t[-1]) + 1e-9, sample_period) if len(traj.t) else []
    on_grid = np.unique(np.clip(np.searchsorted(traj.t, np.asarray(grid) - 1e-9), 0,
                                max(len(traj.t) - 1, 0)))
    late = traj.t >= transient
    u = np.nan_to_num(traj.u, nan=0.0)
    return {
        "iae": _trapezoid(e, traj.t),
        "iae_sum": float(np.sum(e[on_grid])) if len(e) else 0.0,
        "max_error_after_transient": float(np.max(e[late])) if np.any(late) else None,
        "max_control": float(np.max(np.abs(u))) if len(u) else 0.0,
        "control_energy": _trapezoid(u * u, traj.t),
        "rms_error": float(np.sqrt(np.mean(e * e))) if len(e) else None,
        "duration": float(traj.t[-1]) if len(traj.t) else 0.0,
        "transient": float(transient),
        "sample_period": float(sample_period),
    }
