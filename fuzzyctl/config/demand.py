"""What a reference asks of a robot: the command it needs and the input gain it meets.

Before a run, at samples along the reference (every listed joint at its y_m, y_m', y_m''
at once; every other joint at ``qpos0``, at rest, free to move), MuJoCo's own dynamics give

* the drift a_free = qacc with every command at 0 (``mj_forward``: gravity, Coriolis,
  springs, damping, constraints), and
* the input gains H = d qacc / d ctrl = M^-1 B (``mj_solveM`` on the actuators' moment
  columns times their fixed gains), the coupling between joints included;

so the commands that make the listed joints follow the reference are
u = H_LL^-1 (y_m'' - a_free_L) (L: the listed joints' rows, their actuators' columns).
For a fully actuated arm that is the inverse dynamics (``mj_inverse``) along the
reference; for an underactuated one (the cart-pole: a pole driven through its cart) it
is the command of the actuated subsystem with the passive joints left free.

:func:`reference_demand` returns, per joint, the range of its own input gain H_jj over
the reference (the derivation scales the design by it, :mod:`fuzzyctl.config.robot_spec`), the
largest command the reference needs and the actuator's limits (``fuzzyctl check``
compares them: :data:`AUTHORITY_MARGIN`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.plants.mujoco.bounds import actuator_ctrl_limits
from fuzzyctl.plants.mujoco.callback import callbacks_suspended

DEMAND_SAMPLES = 241
"""Reference samples (evenly over the horizon) at which the demand is evaluated."""
SINGULAR_CONDITION = 1e10
"""H_LL with a larger condition number cannot steer the listed joints independently."""
AUTHORITY_MARGIN = 0.8
"""``fuzzyctl check`` warns when the reference needs more than this share of the
command range the actuator gives: the rest is what the feedback has to correct errors."""


@dataclass(frozen=True)
class JointDemand:
    """What one joint's reference asks of its actuator (ctrl units: the actuator's ctrl,
    N m or N for a motor of gear 1; with a Python motor, the motor torque x_3).

    Attributes:
        joint, actuator: names.
        gain_low, gain_high: the smallest and largest input gain H_jj = d q_j''/d u_j
            (rad/s^2 or m/s^2 per ctrl unit) along the reference.
        needed: the largest |u_j| the reference needs (None: H_LL singular somewhere).
        needed_rms: its rms over the horizon (None as ``needed``).
        needed_t: when it needs it (s).
        hold: the largest |u_j| that only holds the joints still along the reference
            (u at y_m'' = 0, y_m' = 0: gravity and springs).
        limits: the actuator's command limits (ctrlrange, forcerange / gain), as
            :func:`fuzzyctl.plants.mujoco.bounds.actuator_ctrl_limits`.
        share: the largest share of the limit on the side the command needs
            (u / high for u > 0, u / low for u < 0); None without limits.
    """

    joint: str
    actuator: str
    gain_low: float
    gain_high: float
    needed: float | None
    needed_rms: float | None
    needed_t: float
    hold: float | None
    limits: dict[str, tuple[float, float]]
    share: float | None

    def describe(self) -> str:
        """One line for ``fuzzyctl check``."""
        gain = (f"input gain d q''/d u {self.gain_low:.4g} .. {self.gain_high:.4g} along the "
                "reference")
        if self.needed is None:
            return gain + "; the needed command is not defined (the actuators cannot steer " \
                          "the listed joints independently somewhere on the reference)"
        text = (f"{gain}; the reference needs |u| up to {self.needed:.4g} (at t = "
                f"{self.needed_t:.3g} s; holding still needs {self.hold:.4g})")
        if self.share is None:
            return text + ", the actuator has no limit"
        lims = ", ".join(f"{k} [{lo:.4g}, {hi:.4g}]" for k, (lo, hi) in self.limits.items())
        return text + f": {100 * self.share:.0f} % of what the actuator gives ({lims})"

    @property
    def feasible(self) -> bool | None:
        """Whether the reference needs at most :data:`AUTHORITY_MARGIN` of the actuator's
        limits (None: no limits or not computable)."""
        if self.needed is None:
            return False
        return None if self.share is None else self.share <= AUTHORITY_MARGIN


def _moment_columns(model: mujoco.MjModel, data: mujoco.MjData,
                    actuators: Sequence[int]) -> np.ndarray:
    """(nv, len(actuators)): each actuator's moment arm column times its fixed gain."""
    out = np.zeros((model.nv, len(actuators)))
    for c, a in enumerate(actuators):
        start, count = int(data.moment_rowadr[a]), int(data.moment_rownnz[a])
        for k in range(start, start + count):
            out[int(data.moment_colind[k]), c] = data.actuator_moment[k]
        out[:, c] *= float(model.actuator_gainprm[a, 0])
    return out


def reference_demand(model: mujoco.MjModel, plants: Sequence[Any],
                     references: Sequence[Any], duration: float,
                     samples: int = DEMAND_SAMPLES) -> list[JointDemand]:
    """Per joint, the input-gain range and the command its reference needs (module
    docstring).

    Args:
        model: the compiled model the run uses (with fuzzyctl's added actuators).
        plants: one :class:`~fuzzyctl.plants.mujoco.plant.MujocoPlant` per listed joint.
        references: each joint's y_m (``derivatives(t, 2) -> [y, y', y'']``).
        duration: the horizon (s) the reference is sampled over.
    """
    data = mujoco.MjData(model)
    dofs = [p.indices[1] for p in plants]
    qadrs = [p.indices[0] for p in plants]
    acts = [p.actuator_id for p in plants]
    n = len(plants)
    times = np.linspace(0.0, max(float(duration), 0.0), max(int(samples), 2))
    gains = np.zeros((len(times), n))
    needed = np.full((len(times), n), np.nan)
    hold = np.full((len(times), n), np.nan)
    with callbacks_suspended():
        for k, t in enumerate(times):
            derivs = [np.asarray(r.derivatives(float(t), 2), dtype=float) for r in references]
            mujoco.mj_resetData(model, data)
            for qadr, d in zip(qadrs, derivs, strict=True):
                data.qpos[qadr] = d[0]
            mujoco.mj_forward(model, data)  # at rest: what holding still needs
            rest = data.qacc[dofs].copy()
            for dof, d in zip(dofs, derivs, strict=True):
                data.qvel[dof] = d[1]
            mujoco.mj_forward(model, data)
            drift = data.qacc[dofs].copy()
            columns = _moment_columns(model, data, acts)
            solved = np.zeros((n, model.nv))
            mujoco.mj_solveM(model, data, solved, np.ascontiguousarray(columns.T))
            h = solved[:, dofs].T  # h[row joint, column actuator]
            gains[k] = np.diag(h)
            if np.linalg.cond(h) < SINGULAR_CONDITION:
                needed[k] = np.linalg.solve(h, np.array([d[2] for d in derivs]) - drift)
                hold[k] = np.linalg.solve(h, -rest)
    out = []
    for j, p in enumerate(plants):
        limits = actuator_ctrl_limits(model, p.actuator_id)
        column = needed[:, j]
        ok = bool(np.all(np.isfinite(column)))
        share = None
        if ok and limits:
            lo = max(v[0] for v in limits.values())
            hi = min(v[1] for v in limits.values())
            pos = np.where(column > 0, column / hi if hi > 0 else math.inf, 0.0)
            neg = np.where(column < 0, column / lo if lo < 0 else math.inf, 0.0)
            share = float(np.max(np.maximum(pos, neg)))
        worst = int(np.argmax(np.abs(np.nan_to_num(column, nan=np.inf))))
        out.append(JointDemand(
            joint=p.joint, actuator=p.actuator,
            gain_low=float(np.min(gains[:, j])), gain_high=float(np.max(gains[:, j])),
            needed=float(np.max(np.abs(column))) if ok else None,
            needed_rms=float(np.sqrt(np.mean(column ** 2))) if ok else None,
            needed_t=float(times[worst]),
            hold=float(np.max(np.abs(hold[:, j]))) if ok else None,
            limits=limits, share=share))
    return out
