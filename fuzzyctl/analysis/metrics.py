"""Performance measures of a trajectory (paper Sec. 6: IAE), and its verdict."""

from __future__ import annotations

from typing import Any

import numpy as np

from fuzzyctl.analysis.joints import combined_verdict, joint_view
from fuzzyctl.analysis.signals import trapezoid
from fuzzyctl.analysis.verdict import judged_transient, verdict
from fuzzyctl.sim.trajectory import Trajectory

#: The paper tables' transient (s): their max |e| column is taken after it.
TRANSIENT = 5.0

#: The verdict's fields every metrics dict carries (:func:`fuzzyctl.analysis.verdict.verdict`).
VERDICT_FIELDS = ("success", "status", "summary", "failed", "saturation_fraction",
                  "chattering_hz", "warnings")
#: The one-joint verdict's figures of the judged window, kept beside those fields.
JUDGED_FIELDS = ("judged_from", "judged_saturation", "judged_chattering_hz",
                 "switching_amplitude")


def compute_metrics(
    traj: Trajectory, *, transient: float | None = None, sample_period: float = 0.01
) -> dict[str, Any]:
    """IAE two ways, bounds of error and control, and the run's verdict.

    * ``iae``: integral of |x_1 - y_m| dt (trapezoid), the paper's definition.
    * ``iae_sum``: sum of |e_k| over samples every ``sample_period`` s (the paper's 0.01 s
      step) with no dt: what the paper's printed values look like (EQUATIONS.md, open
      point 6). Taken on that fixed grid so it does not change with the integration step.
    * ``max_error_after_transient``: max |e| for t >= ``transient`` s (None if none);
      default the run's derived transient (``meta["judging"]``: :mod:`fuzzyctl.analysis.judging`),
      from which the verdict judges tracking and actuation too.
    * ``max_control``: max |u|; ``control_energy``: integral of u^2 dt.
    * the verdict (:func:`fuzzyctl.analysis.verdict.verdict`, with ``traj.meta["bounds"]`` when
      present): ``success`` (True only if the run tracked: "completed" is not enough),
      ``status`` ("tracked" / "failed"), ``summary`` ("failed: <criterion> at t = ... s"),
      ``failed`` (each failed criterion with its time), ``saturation_fraction``,
      ``chattering_hz`` and ``warnings``.

    A multi-joint run (``traj.joints``) gets these per joint under ``joints`` (name ->
    metrics of :func:`fuzzyctl.analysis.joints.joint_view`), the verdict's fields of
    :func:`fuzzyctl.analysis.joints.combined_verdict`, and ``iae`` / ``max_control`` as one list
    entry per joint, in ``joint_order`` (the spec's; a JSON file's ``joints`` table may be
    written with sorted keys).
    """
    if traj.joints is not None:
        return _joint_metrics(traj, transient=transient, sample_period=sample_period)
    e = np.abs(traj.error)
    # for each point of the sample_period grid, the first sample at or after it (exact
    # when the step divides the period; a coarser step counts a sample once per grid point
    # it covers, so the sum stays on the 0.01 s grid whatever the step)
    grid = np.arange(0.0, float(traj.t[-1]) + 1e-9, sample_period) if len(traj.t) else []
    on_grid = np.clip(np.searchsorted(traj.t, np.asarray(grid) - 1e-9), 0,
                      max(len(traj.t) - 1, 0))
    transient = judged_transient(traj, transient)
    late = traj.t >= transient
    judged = verdict(traj, transient=transient)
    return {
        "iae": trapezoid(e, traj.t),
        "iae_sum": float(np.sum(e[on_grid])) if len(e) else 0.0,
        "max_error_after_transient": float(np.max(e[late])) if np.any(late) else None,
        "max_control": judged["max_control"],
        "control_energy": judged["control_energy"],
        "rms_error": float(np.sqrt(np.mean(e * e))) if len(e) else None,
        "duration": float(traj.t[-1]) if len(traj.t) else 0.0,
        "transient": float(transient),
        "sample_period": float(sample_period),
    } | {key: judged[key] for key in VERDICT_FIELDS + JUDGED_FIELDS}


def _joint_metrics(traj: Trajectory, *, transient: float | None, sample_period: float
                   ) -> dict[str, Any]:
    per_joint = {j["joint"]: compute_metrics(joint_view(traj, i), transient=transient,
                                             sample_period=sample_period)
                 for i, j in enumerate(traj.joints or ())}
    combined = combined_verdict(per_joint)
    return {
        "iae": [m["iae"] for m in per_joint.values()],
        "max_control": [m["max_control"] for m in per_joint.values()],
        "duration": float(traj.t[-1]) if len(traj.t) else 0.0,
        "transient": judged_transient(traj, transient), "sample_period": float(sample_period),
        "joints": per_joint, "joint_order": list(per_joint),
    } | {key: combined[key] for key in VERDICT_FIELDS}


#: The one-number measures of a run that tables and sweeps show (:func:`totals`).
TOTALS = ("iae", "iae_sum", "rms_error", "max_error_after_transient", "max_control")


def totals(metrics: dict[str, Any]) -> dict[str, Any]:
    """The :data:`TOTALS` of any run's metrics as single numbers (None where missing).

    A one-joint run's are its own. A multi-joint run's (``metrics["joints"]``) are over
    its joints: ``iae`` and ``iae_sum`` the sums of the joints' (in their units times s:
    rad s for hinges), ``rms_error`` the rms of all the joints' errors together
    (sqrt of the mean of their squares: every joint has the same samples), and
    ``max_error_after_transient``, ``max_control`` the largest joint's. A joint without
    a value (a run stopped before the transient) makes its total None.
    """
    joints = metrics.get("joints")
    if not isinstance(joints, dict):
        return {key: metrics.get(key) for key in TOTALS}
    out: dict[str, Any] = dict.fromkeys(TOTALS)
    for key in TOTALS:
        column = [m.get(key) for m in joints.values()]
        if not column or any(v is None for v in column):
            continue
        if key in ("iae", "iae_sum"):
            out[key] = float(sum(column))
        elif key == "rms_error":
            out[key] = float(np.sqrt(np.mean(np.square(column))))
        else:
            out[key] = float(max(column))
    return out


def numbers_text(metrics: dict[str, Any]) -> str:
    """IAE, sum of |e_k| and max |u| of a run in one line (what ``fuzzyctl run`` prints);
    a multi-joint run's :func:`totals` over its joints, then each joint's IAE."""
    t = totals(metrics)
    text = ", ".join(f"{name} = {t[key]:.4g}" for key, name in (
        ("iae", "IAE"), ("iae_sum", "sum|e_k|"), ("max_control", "max|u|"))
        if t[key] is not None)
    joints = metrics.get("joints")
    if isinstance(joints, dict):
        text = (f"over {len(joints)} joints: {text}; IAE per joint: " + ", ".join(
            f"{name} {m['iae']:.4g}" for name, m in joints.items()))
    return text
