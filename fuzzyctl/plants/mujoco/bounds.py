"""The bounds of a MuJoCo model's degrees of freedom as plain data (verdict, hard stop).

:func:`model_bounds` derives, from a compiled ``MjModel``, the bounds of every degree of
freedom as plain JSON data (``traj.meta["bounds"]``); :func:`bound_arrays` turns them into
per-qpos ``low`` / ``high`` arrays for a hard stop (the simulators' ``outside_bounds``);
:func:`actuator_ctrl_limits` gives an actuator's limits in ctrl units. The verdict
(:mod:`fuzzyctl.analysis.verdict`) judges a run against them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.plants.mujoco.callback import callbacks_suspended
from fuzzyctl.plants.mujoco.models import actuator_id, joint_id

TIP_BOUND = math.pi / 2
"""Half-width (rad) of the bound around upright of an unlimited hinge that gravity tips:
past horizontal an inverted pendulum has fallen."""
LIMIT_TOLERANCE = 0.02
"""A limited joint fails ``outside_bounds`` only this fraction of its range's width past
an end: MuJoCo's limits are soft (a joint pressed on its stop sinks in by a few mm/mrad);
further means the stop did not hold."""
GRAVITY_SAMPLES = 73
"""Hinge angles (over one turn) at which gravity's torque is sampled to find upright."""
UPRIGHT_BISECTIONS = 48
"""Bisections of the sampled interval where gravity's torque changes sign (to round-off)."""

Bounds = dict[str, Any]


def finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def none_to_inf(value: float | None, sign: float) -> float:
    return sign * math.inf if value is None else float(value)


def _joint_name(model: mujoco.MjModel, jid: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, jid) or f"#{jid}"


_KINDS = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
          int(mujoco.mjtJoint.mjJNT_BALL): "ball", int(mujoco.mjtJoint.mjJNT_FREE): "free"}
_QPOS_SIZE = {"hinge": 1, "slide": 1, "ball": 4, "free": 7}
_JOINT_TRANSMISSIONS = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))


def upright_angle(model: mujoco.MjModel, joint: str | int) -> float | None:
    """The hinge angle at which gravity balances the joint's subtree unstably (the top), or
    None when gravity exerts no torque on it (zero gravity, vertical axis, CoM on the axis).

    Gravity's generalised force at rest (``-qfrc_bias``, other joints at ``qpos0``) is
    sampled over one turn; the top is where it crosses zero growing with the angle."""
    jid = joint if isinstance(joint, int) else joint_id(model, joint)
    qadr, dof = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
    data = mujoco.MjData(model)

    def torque(q: float) -> float:
        mujoco.mj_resetData(model, data)
        data.qpos[qadr] = q
        mujoco.mj_forward(model, data)
        return -float(data.qfrc_bias[dof])

    q0 = float(model.qpos0[qadr])
    angles = q0 + np.linspace(-math.pi, math.pi, GRAVITY_SAMPLES)
    with callbacks_suspended():
        sampled = [torque(q) for q in angles]
        if max(abs(v) for v in sampled) <= 1e-9:
            return None
        tops = []
        for i in range(GRAVITY_SAMPLES - 1):
            lo, hi = float(angles[i]), float(angles[i + 1])
            if not (sampled[i] <= 0.0 < sampled[i + 1]):
                continue
            for _ in range(UPRIGHT_BISECTIONS):  # the crossing, to round-off
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if torque(mid) <= 0.0 else (lo, mid)
            top = (lo + hi) / 2
            tops.append(0.0 if abs(top) < 1e-12 else top)
    if not tops:
        return None
    return min(tops, key=lambda top: abs(_wrap(top - q0)))  # the top nearest the zero


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _driven_joint(model: mujoco.MjModel, actuator: str | int | None) -> tuple[int | None, int]:
    if actuator is None:
        return None, -1
    aid = actuator if isinstance(actuator, int) else actuator_id(model, actuator)
    if int(model.actuator_trntype[aid]) in _JOINT_TRANSMISSIONS:
        return int(model.actuator_trnid[aid, 0]), aid
    return None, aid


def actuator_ctrl_limits(model: mujoco.MjModel, aid: int) -> dict[str, tuple[float, float]]:
    """Where an actuator's command saturates, in ctrl units, each only when limited:
    ``ctrlrange``, and ``forcerange / gain``: MuJoCo clamps the actuator force gain * ctrl
    to forcerange before the transmission (the gear) maps it onto the joint. The second
    only for a fixed gain without bias (a motor), where it is a limit on ctrl."""
    out: dict[str, tuple[float, float]] = {}
    if model.actuator_ctrllimited[aid]:
        lo, hi = (float(v) for v in model.actuator_ctrlrange[aid])
        out["ctrlrange"] = (lo, hi)
    gain = float(model.actuator_gainprm[aid, 0])
    plain = (int(model.actuator_gaintype[aid]) == int(mujoco.mjtGain.mjGAIN_FIXED)
             and int(model.actuator_biastype[aid]) == int(mujoco.mjtBias.mjBIAS_NONE))
    if model.actuator_forcelimited[aid] and plain and gain != 0.0:
        lo, hi = sorted(float(v) / gain for v in model.actuator_forcerange[aid])
        out["forcerange / gain"] = (lo, hi)
    return out


def _actuator_bounds(model: mujoco.MjModel, aid: int, motor: bool) -> dict[str, Any] | None:
    if aid < 0:
        return None
    limits = actuator_ctrl_limits(model, aid)
    return {
        "name": mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, aid) or f"#{aid}",
        "command": "x_3" if motor else "u",
        "ctrlrange": list(limits["ctrlrange"]) if "ctrlrange" in limits else None,
        "forcerange_over_gain": (list(limits["forcerange / gain"])
                                 if "forcerange / gain" in limits else None)}


def model_bounds(model: mujoco.MjModel, joint: str | int, actuator: str | int | None = None,
                 *, motor: bool = False, tip_bound: float | None = TIP_BOUND,
                 held: Sequence[int] = ()) -> Bounds:
    """The bounds of every degree of freedom of ``model``, as plain JSON data.

    Args:
        model: the compiled model the run uses (overrides applied).
        joint: the controlled joint (x_1 = its position).
        actuator: the controller's actuator: the joint it drives (if not ``joint``) is
            marked ``"driven"``, its ctrlrange / forcerange give the saturation limits.
        motor: the actuator's ctrl is the motor torque x_3 (not u).
        tip_bound: half-width around upright of every hinge that gravity tips
            (:func:`upright_angle` within pi/2 of its zero, the other joints at their
            zero): the controlled pole, and a passive one such as an acrobot's shoulder
            upright at zero; None leaves such hinges bounded by their ranges only.
        held: joint ids a controller holds (the listed joints of a multi-joint run): an
            arm's joint is bounded by its range, not by a tip bound around upright.

    Returns:
        ``joint`` (name), ``x1`` ({low, high, source}: the controlled joint's bound, None
        for unbounded), ``joints`` (one entry per joint: name, kind, qpos address, dof
        address, role "controlled" / "driven" / "passive", limited, enforced (False when
        the model disables limits), range, low, high, margin, source), ``qpos_low`` /
        ``qpos_high`` (per qpos, None = unbounded),
        ``actuator`` (name, command, ctrlrange, forcerange_over_gain) and the
        tolerances used. No inf or NaN anywhere: unbounded is None.
    """
    jid = joint if isinstance(joint, int) else joint_id(model, joint)
    driven, aid = _driven_joint(model, actuator)
    low = [None] * model.nq
    high = [None] * model.nq
    joints = []
    x1: dict[str, Any] = {}
    unenforced = bool(model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_LIMIT))
    for j in range(model.njnt):
        kind = _KINDS[int(model.jnt_type[j])]
        qadr, dof = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        role = "controlled" if j == jid else ("driven" if j == driven else "passive")
        limited = bool(model.jnt_limited[j])
        entry: dict[str, Any] = {
            "name": _joint_name(model, j), "kind": kind, "qpos": qadr, "dof": dof,
            "role": role, "limited": limited, "range": None, "low": None, "high": None,
            "margin": float(model.jnt_margin[j]), "source": "unlimited: nothing bounds it"}
        lo, hi = -math.inf, math.inf
        entry["enforced"] = limited and not unenforced
        if limited and kind in ("hinge", "slide"):
            r_lo, r_hi = (float(v) for v in model.jnt_range[j])
            tol = LIMIT_TOLERANCE * (r_hi - r_lo)
            lo, hi = r_lo - tol, r_hi + tol
            entry["range"] = [r_lo, r_hi]
            entry["source"] = (f"its range [{r_lo:.4g}, {r_hi:.4g}] "
                               f"{'rad' if kind == 'hinge' else 'm'} "
                               f"+ {LIMIT_TOLERANCE:g} of its width"
                               + (" (not enforced: the model disables limits)"
                                  if unenforced else ""))
        elif limited:
            entry["range"] = [float(v) for v in model.jnt_range[j]]
            entry["source"] = f"a {kind} joint's angle limit (not checked per qpos)"
        if kind == "hinge" and tip_bound is not None and j not in held:
            top = upright_angle(model, j)
            q0 = float(model.qpos0[qadr])
            if top is not None and abs(_wrap(top - q0)) < math.pi / 2:
                t_lo, t_hi = top - tip_bound, top + tip_bound
                entry["upright"] = top
                tipped = (f"gravity tips it: upright at {top:.4g} rad, bound +-{tip_bound:.4g}"
                          " rad around it")
                entry["source"] = tipped if not limited else entry["source"] + "; " + tipped
                lo, hi = max(lo, t_lo), min(hi, t_hi)
        entry["low"], entry["high"] = finite_or_none(lo), finite_or_none(hi)
        if kind in ("hinge", "slide"):
            low[qadr], high[qadr] = entry["low"], entry["high"]
        if j == jid:
            x1 = {"low": entry["low"], "high": entry["high"], "source": entry["source"]}
        joints.append(entry)
    return {
        "joint": _joint_name(model, jid), "x1": x1, "joints": joints,
        "qpos_low": low, "qpos_high": high,
        "actuator": _actuator_bounds(model, aid, motor),
        "limit_tolerance": LIMIT_TOLERANCE, "tip_bound": tip_bound,
    }


def bound_arrays(bounds: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Per-qpos ``(low, high)`` float arrays of :func:`model_bounds` (None -> -inf / inf),
    for a hard stop: the run fails when ``qpos < low`` or ``qpos > high``."""
    low = np.array([none_to_inf(v, -1.0) for v in bounds["qpos_low"]], dtype=float)
    high = np.array([none_to_inf(v, 1.0) for v in bounds["qpos_high"]], dtype=float)
    return low, high
