"""The callback engine: the controller inside ``mjcb_control``, the sample step compiled and
a law in Python between its halves.

Calls of the callback for another MjModel / MjData (a different model stepped inside the
run) are handed to the callback that was installed before the rollout, if any.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from fuzzyctl.laws.kernel import PythonLaw, evaluate
from fuzzyctl.laws.protocol import ControlLaw
from fuzzyctl.sim import loop
from fuzzyctl.sim.mujoco.plan import Joints
from fuzzyctl.sim.mujoco.stages import (
    _LAW_STAGE,
    _SAMPLE,
    NO_STAGES,
    StageCall,
    _actuation,
    _arm,
    _begin,
    _end,
    _stage_begin,
    _stage_end,
    _stage_enter,
    stage_command,
)


class _ControlDiverged(Exception):
    """Raised inside the callback for a singular control (args: status, joint); the loop
    turns it into a DivergenceError (the callback cannot build the partial trajectory's
    message context)."""


class _ClosedLoop:
    """The callback engine: controller, adaptive and motor state, driven by mjcb_control.

    The compiled sample step does the work (:func:`fuzzyctl.sim.mujoco.stages._sample`),
    once per joint; a law written in Python (one joint) runs between
    :func:`fuzzyctl.sim.loop.begin_sample` and ``end_sample``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, law: ControlLaw,
                 joints: Joints, qpos: np.ndarray, mode: int, context: np.ndarray,
                 work: loop.StageWork | None = None) -> None:
        self.model, self.data, self.law, self.joints = model, data, law, joints
        self.plan, self.st = joints.plans[0], joints.sts[0]  # the steps; the staged joint
        self.previous: Callable | None = None  # the callback installed before ours
        self.armed: int | None = None
        self.mode, self.context = mode, context  # what changes inside a step, its state
        self.work = work  # law_at = "stages": the adaptive state's RK4 stages, else None
        self.qpos = qpos  # every joint at each sample, for videos
        kernel = joints.kernels[0]
        self.sample = _SAMPLE if kernel is not None else None
        self.multi = isinstance(getattr(law, "laws", None), tuple)  # a law of N joints
        self.python = PythonLaw(law) if kernel is None and not self.multi else None
        self.law_stage = _LAW_STAGE
        self.call = None if work is None or kernel is None else StageCall(
            data.qpos, data.qvel, data.ctrl, context, int(joints.jq[0]), int(joints.jv[0]),
            int(joints.ic[0]), kernel, self.plan, self.st, work)

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if model is not self.model or data is not self.data:
            if self.previous is not None:
                self.previous(model, data)
            return
        if self.armed is None:
            if self.mode != NO_STAGES:  # a later stage of the step (or an extra forward)
                self._stage(data)
            return
        k, self.armed = self.armed, None
        self.qpos[k] = data.qpos
        js = self.joints
        bad = None
        if self.sample is not None:
            for j in range(len(js.plans)):  # every joint samples (and logs) before a failure
                status = self.sample(k, data.qpos, data.qvel, js.jq[j], js.jv[j],
                                     js.kernels[j], js.plans[j], js.sts[j], js.logs[j])
                if status != loop.OK and bad is None:
                    bad = (status, j)
        elif self.multi:
            bad = self._python_joints(k, data)
        else:
            status = self._python_sample(k, data)
            bad = None if status == loop.OK else (status, 0)
        if bad is not None:
            raise _ControlDiverged(*bad)
        if self.work is not None:  # stage 0's adaptive rates (law_at = "stages": one joint)
            self.work.rates[0] = self.st.rate
        if k == self.plan.steps:  # the last sample: recorded, nothing more to actuate
            if self.mode != NO_STAGES:  # the command after the last step, as compiled
                self._stage(data)
            return
        commands = [_actuation(k, data.qvel[js.jv[j]], js.plans[j], js.sts[j])
                    for j in range(len(js.plans))]
        if self.mode != NO_STAGES:  # this call is the step's first stage (one joint)
            _arm(self.context, k, self.plan, self.st)
            commands[0] = stage_command(self.context, data.time, data.qvel[js.jv[0]])
        for j, command in enumerate(commands):
            data.ctrl[js.ic[j]] = command

    def _stage(self, data: mujoco.MjData) -> None:
        js = self.joints
        if self.call is not None:
            self.law_stage(self.call, data.time)
            return
        if self.work is not None:  # a law in Python at RK4's stages
            stage = _stage_enter(self.context, data.time)
            if 0 < stage < 4:
                self._python_stage(stage, data)
        command = stage_command(self.context, data.time, data.qvel[js.jv[0]])
        if np.isfinite(command):
            data.ctrl[js.ic[0]] = command

    def _python_stage(self, stage: int, data: mujoco.MjData) -> None:
        """:func:`fuzzyctl.sim.mujoco.stages._law_stage`'s law part for a law in Python
        (loop.stage_law spelled out)."""
        st, work = self.st, self.work
        now = _stage_begin(self.context, stage, data.qpos, data.qvel, self.joints.jq[0],
                           self.joints.jv[0], self.plan, st, work)
        u = evaluate(self.python, now, st.seen, work.adaptive, st.ref, st.rate, st.z,
                     st.alphas)
        _stage_end(self.context, stage, u, self.plan, st, work)

    def _python_sample(self, k: int, data: mujoco.MjData) -> int:
        st, js = self.st, self.joints
        due = _begin(k, data.qpos, data.qvel, js.jq[0], js.jv[0], self.plan, st)
        u = st.held[loop.U]
        if due:
            u = evaluate(self.python, k * self.plan.h, st.seen, st.adaptive, st.ref, st.rate,
                         st.z, st.alphas)
        return _end(k, due, u, self.plan, st, js.logs[0])

    def _python_joints(self, k: int, data: mujoco.MjData) -> tuple[int, int] | None:
        """Sample k of a multi-joint law in Python: every joint's measurement, one call of
        the law on the stacked (x, adaptive) and refs (one row per joint), every joint's
        end of sample; the first failing (status, joint) or None."""
        js, t = self.joints, k * self.plan.h
        dues = [_begin(k, data.qpos, data.qvel, js.jq[j], js.jv[j], js.plans[j], js.sts[j])
                for j in range(len(js.plans))]
        us = [st.held[loop.U] for st in js.sts]
        if any(dues):
            out = self.law(t, np.concatenate([st.seen for st in js.sts]),
                           np.concatenate([st.adaptive for st in js.sts]),
                           np.array([st.ref for st in js.sts]))
            rate, z = (np.asarray(v, dtype=float) for v in (out.adaptive_rate, out.z))
            a_at = x_at = 0
            for j, st in enumerate(js.sts):
                a_end, x_end = a_at + st.rate.shape[0], x_at + st.z.shape[0]
                if dues[j]:
                    st.rate[:], st.z[:] = rate[a_at:a_end], z[x_at:x_end]
                    us[j] = float(out.u[j])
                a_at, x_at = a_end, x_end
        bad = None
        for j in range(len(js.plans)):
            status = _end(k, dues[j], us[j], js.plans[j], js.sts[j], js.logs[j])
            if status != loop.OK and bad is None:
                bad = (status, j)
        return bad
