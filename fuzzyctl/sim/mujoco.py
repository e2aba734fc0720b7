"""Closed-loop rollouts on MuJoCo: two engines, one compiled sample step.

Both engines run the same compiled step (:mod:`fuzzyctl.sim.loop`: measurement, law,
adaptive update, motor, actuation) at every physics step, so their trajectories are equal
bit for bit (tests/test_mujoco_engines.py):

* ``engine="compiled"`` (the default): a numba loop that calls MuJoCo's C ``mj_step``
  directly (linked from the ``libmujoco`` beside the Python bindings): no Python per
  physics step; it releases the GIL.
* ``engine="callback"``: the Python loop below, with the controller inside
  ``mjcb_control`` (installed through :func:`fuzzyctl.plants.mujoco.callback.control_callback`), the
  testbed's reference design; it also runs laws written in Python.

How one physics step k (t_k = k h) runs. MuJoCo may call the callback several times per
``mj_step`` (4 with RK4) and once more in every ``mj_forward``, so the callback cannot count
its calls. Instead the rollout loop owns the step counter: just before ``mj_step`` it
*arms* step k, and the first callback call that finds the loop armed disarms it and does
the step's work, at the start-of-step state (MuJoCo's first call of a step, whatever the
integrator). That first call

* draws a new noise sample every ``noise_steps`` steps (seeded; one per control period, or
  per ``simulation.noise_period`` when set) and adds it to x_1 in what the law sees;
* every control period (k a multiple of m = control_period / h): evaluates the law once,
  holds its u, and takes one forward-Euler step of the adaptive state over the period
  (a + m h a'), committed when the next period starts, as the analytic "zoh" mode does;
* records sample k (t, x, y, y_m, u, z, adaptive) into the Trajectory, and after the step
  what the physics did (qpos, contacts, active limits, actuator force);
* with a motor under RK4: applies the torque of the step's first stage (tau_k); under
  Euler or the implicit integrators: advances the torque once by the exact
  :meth:`DCMotor.step` (voltage u + input_disturbance(t_k) and the joint velocity held over
  the step) and applies the END-of-step torque, like MuJoCo's own ``actearly`` dcmotor.

Every other call (RK4's later stages, any extra ``mj_forward`` between steps, e.g. for
rendering) finds the loop disarmed and only sets the command of that stage
(:func:`stage_command_kernel`): the law's held u plus the input disturbance at that
call's time (t_k + the stage offset: a known signal of time, as the analytic simulator's
D(t)); with a motor under RK4, the torque at that stage, tau_k + c_s h k_{s-1}, whose
rate k_s = (u + D - H tau - K_m q'_s) / M is taken at the stage's joint velocity, so that
tau_{k+1} = tau_k + h/6 (k_0 + 2 k_1 + 2 k_2 + k_3) is the RK4 of (q, q', tau) the
analytic simulator integrates; after the step (an extra forward), tau_{k+1}. So the law
and the adaptive state advance exactly once per physics step (the law once per control
period) under Euler, RK4, implicit and implicitfast alike, and the motor once per stage
of the integrator. That is the default, ``simulation.law_at = "steps"``: a sampled-data
controller.

With ``simulation.law_at = "stages"`` (RK4 only; the continuous-time controller the
paper's analysis assumes) RK4's three later calls of a step also run the law, at the
stage's state: (q, q') as MuJoCo's RK4 set them in data, the motor torque tau_s, the
output disturbances of t_k held, the reference at t_k + c_s h and the adaptive state
a_k + c_s h a'_{s-1}; its u_s is that stage's command (with the motor: the voltage of the
stage's torque rate), and after the step a_{k+1} = a_k + h/6 (a'_0 + 2 a'_1 + 2 a'_2 +
a'_3). The stage is the count of calls since the step was armed (0..3; 4 and more: an
extra forward after the step, which runs no law). The law at a stage is the sample's
compiled kernel (:func:`fuzzyctl.sim.loop.stage_law`, whose pieces the analytic "rk4"
mode runs too); the compiled engine's cfunc reaches it through an entry compiled into its
loop (:mod:`fuzzyctl.sim.entry`). Four law evaluations per step, against the analytic
"rk4" mode: round-off (tests/test_law_at_stages.py).

Calls of the callback for another MjModel / MjData (a different model stepped inside the
run) are handed to the callback that was installed before the rollout, if any.

Equivalence with :func:`fuzzyctl.sim.analytic.simulate` in mode "zoh" with the same step: with
u held, MuJoCo's RK4 integrates the same ODE as the analytic RK4, the motor included, so
the cart-pole and the arm agree to round-off (tests/test_mujoco_rollout.py measures it).

A non-finite or out-of-bounds state, a non-finite adaptive state, a control that is not
finite or exceeds ``simulation.control_bound``, or a MuJoCo warning (``data.warning``:
e.g. ``mjWARN_BADQACC``, after which MuJoCo silently resets the state) stops the run with
:class:`DivergenceError` carrying the samples so far (its last state finite). An exception
raised by the law propagates out as it is; the previous callback is restored either way.
"""

from __future__ import annotations

import copy
import ctypes
import dataclasses
import glob
import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import NamedTuple

import llvmlite.binding as llvm
import mujoco
import numba
import numpy as np
from numba import cfunc, njit, types

from fuzzyctl.core.reference import Signal, SineSum, Waypoints, signal_value
from fuzzyctl.core.taylor import INLINE, JIT, NO_REFCOUNT
from fuzzyctl.errors import ConfigError, DivergenceError, FuzzyctlError
from fuzzyctl.laws import abi
from fuzzyctl.laws.abi import LawCall
from fuzzyctl.laws.decentralised import DecentralisedAFBC
from fuzzyctl.laws.kernel import (
    PythonLaw,
    alpha_buffer,
    compiled_kernel,
    evaluate,
    law_call,
    require_kernel,
)
from fuzzyctl.laws.protocol import ControlLaw
from fuzzyctl.plants.motor import limited_torque, limited_voltage
from fuzzyctl.plants.mujoco.bounds import actuator_ctrl_limits, bound_arrays, model_bounds
from fuzzyctl.plants.mujoco.callback import callbacks_suspended, control_callback, shared_callback
from fuzzyctl.plants.mujoco.plant import JointsPlant, MujocoPlant
from fuzzyctl.sim import loop
from fuzzyctl.sim.analytic import reference_order
from fuzzyctl.sim.disturbance import (
    DYNAMICS,
    ENTRY,
    INPUT,
    ROW,
    Disturbance,
    apply_wrenches,
    body_resolver,
    input_terms,
    pack,
    stage_signal,
)
from fuzzyctl.sim.entry import call_entry, entry_point_for
from fuzzyctl.sim.settings import Settings, check_law_at, whole_steps
from fuzzyctl.sim.trajectory import Trajectory

StepObserver = Callable[[mujoco.MjModel, mujoco.MjData, int], None]


class _ControlDiverged(Exception):
    """Raised inside the callback for a singular control (args: status, joint); the loop
    turns it into a DivergenceError (the callback cannot build the partial trajectory's
    message context)."""


class CallbackNotCalledError(FuzzyctlError, RuntimeError):
    """mj_step ran without calling the rollout's control callback: something replaced
    ``mjcb_control`` during the run (only
    :func:`fuzzyctl.plants.mujoco.callback.control_callback` may)."""


class Joints(NamedTuple):
    """The controlled joints of a run, each with its own loop (one entry per joint): the
    single-joint plant, compiled law, plan, state and log, and the joint's qpos / qvel /
    ctrl / actuator indices as arrays the compiled loop indexes by joint."""

    plants: tuple[MujocoPlant, ...]
    kernels: tuple
    plans: tuple[loop.LoopPlan, ...]
    sts: tuple[loop.LoopState, ...]
    logs: tuple[loop.Log, ...]
    jq: np.ndarray
    jv: np.ndarray
    ic: np.ndarray
    actuators: np.ndarray


class _ClosedLoop:
    """The callback engine: controller, adaptive and motor state, driven by mjcb_control.

    The compiled sample step does the work (:func:`_sample`), once per joint; a law
    written in Python (one joint) runs between :func:`fuzzyctl.sim.loop.begin_sample` and
    ``end_sample``."""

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
        """:func:`_law_stage`'s law part for a law in Python (loop.stage_law spelled out)."""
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


@njit(**INLINE)
def _state(qpos, qvel, jq, jv, st, torque):
    """x = (q, q') or (q, q', torque) into st.x."""
    st.x[0], st.x[1] = qpos[jq], qvel[jv]
    if st.x.shape[0] > 2:
        st.x[2] = torque
    return st.x


@njit(**INLINE)
def _start(qpos, qvel, jq, jv, st):
    """The start of a physics step: the torque advanced in the previous step becomes the
    state; returns x."""
    st.held[loop.TORQUE] = st.held[loop.TORQUE_NEXT]
    return _state(qpos, qvel, jq, jv, st, st.held[loop.TORQUE])


@njit(**INLINE)
def _sample_step(k, qpos, qvel, jq, jv, law, plan, st, log):
    """Physics step k: :func:`_start`, then :func:`fuzzyctl.sim.loop.control_sample`."""
    return loop.control_sample(k, _start(qpos, qvel, jq, jv, st), law, plan, st, log)


def _sample(k, qpos, qvel, jq, jv, law, plan, st, log):
    return _sample_step(k, qpos, qvel, jq, jv, law, plan, st, log)


#: both engines call it; one compilation for every law (a LawCall: fuzzyctl.laws.abi)
_SAMPLE = njit(**NO_REFCOUNT)(_sample)


@njit(**JIT)
def _begin(k, qpos, qvel, jq, jv, plan, st):
    """:func:`_start` and :func:`fuzzyctl.sim.loop.begin_sample`, for a law in Python."""
    return loop.begin_sample(k, _start(qpos, qvel, jq, jv, st), plan, st)


@njit(**JIT)
def _end(k, due, u, plan, st, log):
    return loop.end_sample(k, due, u, st.x, plan, st, log)


@njit(**JIT)
def _actuation(k, velocity, plan, st):
    return loop.actuation(k, velocity, plan, st)


# ------------------------------------------------- what happens inside one physics step
#
# MuJoCo calls mjcb_control once per stage of its integrator (RK4: 4). Between the
# step's start (the sample, the law) and its end, the actuator command may have to change
# with the stage: the input disturbance D(t) at the stage's time (a force without a
# motor), or, with the Python motor under RK4, the motor torque integrated with the same
# four stages as the joint (tau_s = tau_k + c_s h k_{s-1}, k_s = tau'(u + D, tau_s, q'_s),
# tau_{k+1} = tau_k + h/6 (k_0 + 2 k_1 + 2 k_2 + k_3)): the analytic simulator's RK4 of
# (q, q', tau). Both engines keep that step's context in one array with the layout below
# (the compiled engine in data.userdata, read by a compiled mjcb_control; the callback
# engine in an array of its own) and run the same :func:`stage_command_kernel`.

NO_STAGES, FORCE_STAGES, MOTOR_STAGES = 0, 1, 2
_MODE_NAMES = ("none", "force", "motor")
# slots of the context, counted from its END
_UD_MAGIC, _UD_DATA, _UD_ARMED, _UD_APPLIED, _UD_U, _UD_STEP_T, _UD_STEP_TIME = 1, 2, 3, 4, 5, 6, 7
_UD_CTRL, _UD_TERMS, _UD_OFFSET, _UD_MODE, _UD_DOF, _UD_TAU, _UD_KSUM = 8, 9, 10, 11, 12, 13, 14
_UD_KPREV, _UD_STAGE, _UD_IND, _UD_H = 15, 16, 17, 18
_UD_MOTOR = 24  # slots end-24 .. end-19: the motor's kernel (plants.motor.DCMotor.kernel)
_UD_ENTRY, _UD_ENTRY_VALUE = 25, 26  # law_at = "stages", compiled engine: sim.entry (int64)
_UD_HEADER = 26
_MAGIC = 6.02214076e23 * 1.380649e-23  # an unlikely userdata value
_RK4_C, _RK4_W = loop.RK4_C, loop.RK4_W  # stage offsets, weights (/ 6)


def stage_mode(motor: object | None, terms: int, integrator: str,
               law_at: str = "steps") -> int:
    """What changes inside a step: the force with ``terms`` periodic input sines (no
    motor: the other kinds of input disturbance are held over a step) or with the law at
    RK4's stages (``law_at = "stages"``); the motor torque at RK4's stages (a motor under
    RK4); else nothing (NO_STAGES: the motor, under Euler or the implicit integrators, is
    advanced once per step, exactly for u and q' held:
    :func:`fuzzyctl.plants.motor.motor_step`)."""
    if motor is not None:
        return MOTOR_STAGES if integrator == "RK4" else NO_STAGES
    return FORCE_STAGES if terms or law_at == "stages" else NO_STAGES


def context_size(mode: int, terms: int) -> int:
    """Slots of a step's context with a disturbance of ``terms`` sines (0 for NO_STAGES)."""
    return 0 if mode == NO_STAGES else _UD_HEADER + 3 * terms


def userdata_needed(motor: object | None, terms: int, integrator: str,
                    law_at: str = "steps") -> int:
    """userdata slots the compiled engine needs (its compiled mjcb_control keeps the step's
    context there) with ``terms`` periodic input sines
    (:func:`fuzzyctl.sim.disturbance.count_input_terms`): :func:`context_size` of
    :func:`stage_mode`."""
    return context_size(stage_mode(motor, terms, integrator, law_at), terms)


def write_context(ud: np.ndarray, mode: int, plant: MujocoPlant, plan: loop.LoopPlan,
                  address: int = 0) -> None:
    """Fill a step's context (module comment above) for a run: mode, ctrl and dof index,
    motor constants and limits, step, the input's periodic sines (their amplitudes are set
    at every step: :func:`arm_kernel`); ``address``: the MjData it is for."""
    dist, h = plan.disturbances, plan.h
    sines = [j for j in range(dist.terms.shape[0])
             if dist.rows[int(dist.terms[j, ROW]), ENTRY] == INPUT]
    end, count = ud.shape[0], len(sines)
    ud[:] = 0.0
    ud[end - _UD_MAGIC] = _MAGIC
    ud.view(np.int64)[end - _UD_DATA] = address
    ud[end - _UD_CTRL] = plant.indices[2]
    ud[end - _UD_DOF] = plant.indices[1]
    ud[end - _UD_MODE] = mode
    ud[end - _UD_H] = h
    if plant.motor is not None:
        ud[end - _UD_IND] = plant.motor.inductance
        ud[end - _UD_MOTOR:end - _UD_MOTOR + plan.motor.shape[0]] = plan.motor
    ud[end - _UD_TERMS] = count
    lo = end - _UD_HEADER - 3 * count
    ud[lo + count:lo + 2 * count] = dist.terms[sines, 2]  # frequencies
    ud[lo + 2 * count:lo + 3 * count] = dist.terms[sines, 3]  # phases


@njit(**INLINE)
def arm_kernel(ud, k, plan, st):
    """Before the step from t_k: its held u, t_k, tau_k and the input disturbance of the
    step (held part as the sines' offset, the active sines' amplitudes); the next call is
    its first."""
    end = ud.shape[0]
    lo = end - _UD_HEADER - 3 * int(ud[end - _UD_TERMS])
    ud[end - _UD_OFFSET] = stage_signal(plan.disturbances, k, ud, lo)
    ud[end - _UD_U] = st.held[loop.U]
    ud[end - _UD_STEP_T] = k * plan.h
    ud[end - _UD_TAU] = st.held[loop.TORQUE]
    ud[end - _UD_APPLIED] = 1.0
    ud[end - _UD_ARMED] = 1.0


@njit(**INLINE)
def stage_enter(ud, now):
    """The stage of a call of mjcb_control at time ``now``: 0 for the first call of a step
    (at its start state), 1..3 for RK4's later stages, 4 or more after the step (an extra
    mj_forward or mj_step1), -1 before the first step."""
    end = ud.shape[0]
    if ud[end - _UD_ARMED] != 0.0:  # the step's first call, at its start state
        ud[end - _UD_ARMED] = 0.0
        ud[end - _UD_STEP_TIME] = now
        ud[end - _UD_STAGE] = 0.0
        ud[end - _UD_KSUM] = 0.0
    if ud[end - _UD_APPLIED] == 0.0:
        return -1
    return int(ud[end - _UD_STAGE])


@njit(**INLINE)
def stage_torque(ud, stage):
    """The motor torque at ``stage`` of the step: tau_s = tau_k + c_s h k_{s-1} (tau_k at
    stage 0), tau_{k+1} = tau_k + h/6 (k_0 + 2 k_1 + 2 k_2 + k_3) after the step, within
    the motor's torque limits."""
    end = ud.shape[0]
    motor = ud[end - _UD_MOTOR:end - _UD_MOTOR + 6]  # [K_m, H, ., V_max, tau_min, tau_max]
    h, tau_k = ud[end - _UD_H], ud[end - _UD_TAU]
    if stage >= 4:
        return limited_torque(motor, tau_k + h / 6.0 * ud[end - _UD_KSUM])
    tau = tau_k + _RK4_C[stage] * h * ud[end - _UD_KPREV] if stage > 0 else tau_k
    return limited_torque(motor, tau)


@njit(**INLINE)
def stage_command_kernel(ud, now, velocity):
    """The actuator command at a call of mjcb_control at time ``now`` with the joint
    velocity q' of that stage, or NaN to leave ctrl as it is (nothing armed yet)."""
    end = ud.shape[0]
    stage = stage_enter(ud, now)
    if stage < 0:
        return np.nan
    t = ud[end - _UD_STEP_T] + (now - ud[end - _UD_STEP_TIME])
    count = int(ud[end - _UD_TERMS])
    lo = end - _UD_HEADER - 3 * count
    sig = Signal(ud[lo:lo + count], ud[lo + count:lo + 2 * count],
                 ud[lo + 2 * count:lo + 3 * count], ud[end - _UD_OFFSET])
    drive = ud[end - _UD_U] + signal_value(sig, t)
    if stage < 4:
        ud[end - _UD_STAGE] = stage + 1
    if ud[end - _UD_MODE] != MOTOR_STAGES:
        return drive
    tau = stage_torque(ud, stage)
    if stage >= 4:  # a call after the step (an extra mj_forward): tau_{k+1}
        return tau
    motor = ud[end - _UD_MOTOR:end - _UD_MOTOR + 6]
    drive = limited_voltage(motor, drive)
    rate = (drive - motor[1] * tau - motor[0] * velocity) / ud[end - _UD_IND]
    ud[end - _UD_KSUM] += _RK4_W[stage] * rate
    ud[end - _UD_KPREV] = rate
    return tau


# ------------------------------------- law_at = "stages": the law at RK4's four stages
#
# The sample (stage 0) runs the law as in the default mode; each later stage's call of
# mjcb_control then runs it again (:func:`_law_stage`) at that stage's state: q and q'
# as MuJoCo's RK4 sets them in data, the motor torque tau_s of :func:`stage_torque`, the
# noise held, the reference at t_k + c_s h and the adaptive state's own stage
# (:func:`fuzzyctl.sim.loop.stage_law`); its u_s is the stage's command (plus the input
# disturbance; with a motor, the voltage of the stage's torque rate). After the step the
# adaptive state takes RK4's step from the four stages' rates. The callback engine calls
# _law_stage compiled on its own; the compiled engine compiles it into its loop and
# reaches it from its cfunc through :mod:`fuzzyctl.sim.entry`.


class StageCall(NamedTuple):
    """What a call of mjcb_control needs to run the law at an RK4 stage: the run's MjData
    arrays (views), the step's context, the plant's indices and the loop."""

    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    ud: np.ndarray
    jq: int
    jv: int
    ic: int
    law: object
    plan: loop.LoopPlan
    st: loop.LoopState
    work: loop.StageWork


@njit(**INLINE)
def stage_state(qpos, qvel, jq, jv, st, ud, stage):
    """x at a stage: (q, q') as the stage's data holds them, and the stage's torque."""
    torque = stage_torque(ud, stage) if ud[ud.shape[0] - _UD_MODE] == MOTOR_STAGES else 0.0
    return _state(qpos, qvel, jq, jv, st, torque)


def _law_stage(call, now):
    """A call of mjcb_control with the law at RK4's stages (comment above): at stages
    1..3 the law's u_s becomes the step's u; then the stage's command."""
    ud, end = call.ud, call.ud.shape[0]
    stage = stage_enter(ud, now)
    if 0 < stage < 4:
        x = stage_state(call.qpos, call.qvel, call.jq, call.jv, call.st, ud, stage)
        ud[end - _UD_U] = loop.stage_law(ud[end - _UD_STEP_T], stage, x, call.law,
                                         call.plan, call.st, call.work)
    command = stage_command_kernel(ud, now, call.qvel[call.jv])
    if np.isfinite(command):
        call.ctrl[call.ic] = command


_LAW_STAGE = njit(**NO_REFCOUNT)(_law_stage)  # the callback engine's
_law_stage_entry = entry_point_for(_law_stage)  # the compiled engine's


@njit(**JIT)
def _stage_enter(ud, now):
    return stage_enter(ud, now)


@njit(**JIT)
def _stage_begin(ud, stage, qpos, qvel, jq, jv, plan, st, work):
    """The law at a stage, for a law in Python: what it sees (loop.stage_begin); its t."""
    x = stage_state(qpos, qvel, jq, jv, st, ud, stage)
    return loop.stage_begin(ud[ud.shape[0] - _UD_STEP_T], stage, x, plan, st, work)


@njit(**JIT)
def _stage_end(ud, stage, u, plan, st, work):
    ud[ud.shape[0] - _UD_U] = loop.stage_end(stage, u, plan, st, work)


@njit(**JIT)
def _stage_rates_end(plan, st, work):
    loop.stage_rates_end(plan, st, work)


@njit(**INLINE)
def stages_end_kernel(ud, plan, st):
    """After an RK4 step with the motor at its stages: tau_{k+1} into st, or False when
    mjcb_control did not see the step's four stages."""
    end = ud.shape[0]
    if ud[end - _UD_STAGE] != 4.0:
        return False
    st.held[loop.TORQUE_NEXT] = limited_torque(
        plan.motor, ud[end - _UD_TAU] + ud[end - _UD_H] / 6.0 * ud[end - _UD_KSUM])
    return True


@njit(**JIT)
def _arm(ud, k, plan, st):
    arm_kernel(ud, k, plan, st)


@njit(**JIT)
def stage_command(ud, now, velocity):
    """:func:`stage_command_kernel`, for the callback engine."""
    return stage_command_kernel(ud, now, velocity)


@njit(**JIT)
def _wrenches(plan, k, xfrc):
    apply_wrenches(plan.disturbances, k, k * plan.h, xfrc)


def legacy_input(disturbance: SineSum) -> tuple[Disturbance, ...]:
    """``mujoco.input_disturbance`` (a sine sum) as a periodic input disturbance."""
    if not disturbance.amplitudes:
        return ()
    return (Disturbance(kind="periodic", entry="input", amplitudes=disturbance.amplitudes,
                        frequencies=disturbance.frequencies, phases=disturbance.phases,
                        offset=disturbance.offset),)


@njit(**JIT)
def _stages_end(ud, plan, st):
    return stages_end_kernel(ud, plan, st)


def _warning_counts(data: mujoco.MjData) -> list[int]:
    return [int(data.warning[i].number) for i in range(len(data.warning))]


def _new_warnings(before: list[int], data: mujoco.MjData) -> list[str]:
    return [
        mujoco.mjtWarning(i).name
        for i, count in enumerate(_warning_counts(data))
        if count > before[i]
    ]


@dataclass(frozen=True, kw_only=True)
class MujocoSettings(Settings):
    """How a closed loop runs on MuJoCo: :class:`fuzzyctl.sim.settings.Settings` (the
    step h and the integrator are the model's; ``control_period`` and ``noise_period``
    whole numbers of its steps) and

    Attributes:
        input_disturbance: added to u in the actuator: to the force without a motor, to
            the armature voltage with one (Ex. 1: 0.01 sin 5t N on the cart); a periodic
            input disturbance.
        bounds: the joints' bounds (:func:`fuzzyctl.plants.mujoco.bounds.model_bounds`
            data); the run stops when a joint leaves them. None: derived from the model.
    """

    input_disturbance: SineSum = field(default_factory=SineSum)
    bounds: dict | None = None


class PhysicsLog(NamedTuple):
    """What MuJoCo did, one row per sample (the Trajectory's physics arrays)."""

    qpos: np.ndarray  # every joint at t_k, for videos
    contacts: np.ndarray  # data.ncon during the step from t_k
    limits: np.ndarray  # data.nl (active joint-limit constraints) during the step from t_k
    actuator_force: np.ndarray  # each controlled actuator's force during the step from t_k


def _physics_log(steps: int, nq: int, n_joints: int = 1) -> PhysicsLog:
    count = steps + 1
    return PhysicsLog(np.empty((count, nq)), np.zeros(count, np.int32),
                      np.zeros(count, np.int32), np.zeros((count, n_joints)))


# data.ncon, ne, nf, nl, nefc: consecutive ints after data.timer in mjData (mjdata.h)
_NCON, _NL, _N_COUNTS = 0, 3, 5
_layout: dict = {}


def _counts_view(data: mujoco.MjData) -> np.ndarray:
    """An int32 view of (ncon, ne, nf, nl, nefc) inside ``data``, which compiled code reads
    after every step. The layout is checked once per process on a model with known counts.

    Raises:
        CompiledEngineUnavailableError: this MuJoCo's mjData has another layout.
    """
    view = _counts_after_timer(data)
    with _NATIVE_LOCK:  # once per process, whichever thread comes first
        if "checked" not in _layout:
            _layout["checked"] = _layout_matches()
    if not _layout["checked"]:
        raise CompiledEngineUnavailableError(
            f"MuJoCo {mujoco.__version__} lays out mjData's ncon/nl differently; use "
            "engine='callback'")
    return view


_PROBE = """<mujoco><worldbody><geom type="plane" size="5 5 .1"/>
<body pos="0 0 .05"><joint type="hinge" axis="0 1 0" limited="true" range="-.1 .1"/>
<geom type="box" size=".3 .1 .1"/></body>
<body pos="1 0 .08"><freejoint/><geom type="sphere" size=".1"/></body></worldbody></mujoco>"""


def _counts_after_timer(data: mujoco.MjData) -> np.ndarray:
    timer = data.timer.duration
    address = timer.__array_interface__["data"][0] + timer.strides[0] * timer.shape[0]
    return np.ctypeslib.as_array((ctypes.c_int * _N_COUNTS).from_address(address))


def _layout_matches() -> bool:
    with callbacks_suspended():
        model = mujoco.MjModel.from_xml_string(_PROBE)
        data = mujoco.MjData(model)
        data.qpos[0] = 0.5  # past its limit, the box and the sphere on the plane
        mujoco.mj_forward(model, data)
    view = _counts_after_timer(data)
    expected = [data.ncon, data.ne, data.nf, data.nl, data.nefc]
    return view.tolist() == expected and data.ncon > 0 and data.nl == 1


@njit(**INLINE)
def _outside_kernel(qpos, low, high):
    """The first qpos address outside [low, high] (the model's bounds), else -1."""
    for i in range(low.shape[0]):
        if not (low[i] <= qpos[i] <= high[i]):
            return i
    return -1


@njit(**JIT)
def _outside(qpos, low, high):
    return _outside_kernel(qpos, low, high)


@njit(**INLINE)
def _record_kernel(k, counts, force, actuators, phys):
    phys.contacts[k] = counts[_NCON]
    phys.limits[k] = counts[_NL]
    for j in range(actuators.shape[0]):
        phys.actuator_force[k, j] = force[actuators[j]]


@njit(**JIT)
def _record(k, counts, force, actuators, phys):
    """Row k of the physics log after the step from t_k (or the last forward at t_K)."""
    _record_kernel(k, counts, force, actuators, phys)


def actuator_torque_range(model: mujoco.MjModel, actuator: int) -> tuple[float, float]:
    """The motor torque (the ctrl of its torque actuator) that MuJoCo applies unclamped:
    the intersection of the actuator's ctrl limits
    (:func:`fuzzyctl.plants.mujoco.bounds.actuator_ctrl_limits`). The motor state is kept
    inside it, so what the law measures (x_3) is what MuJoCo applies."""
    low, high = -np.inf, np.inf
    for lo, hi in actuator_ctrl_limits(model, actuator).values():
        low, high = max(low, lo), min(high, hi)
    return low, high


def _plan(plant: MujocoPlant, law: ControlLaw, reference: SineSum | Waypoints,
          settings: MujocoSettings, seed: int) -> loop.LoopPlan:
    """Check the law fits the plant, turn the periods into whole step counts.

    Raises:
        ConfigError: a law of the wrong order, or a control or noise period that is
            not a whole number of physics steps.
    """
    if law.order != plant.order:
        raise ConfigError(
            f"the law is designed for order {law.order}, the MuJoCo plant has order "
            f"{plant.order} ({'with' if plant.motor else 'without'} mujoco.motor)")
    h = plant.timestep
    substeps = 1 if settings.control_period is None else whole_steps(
        settings.control_period, h, "mujoco.control_period")
    if settings.law_at == "stages" and substeps != 1:
        raise ConfigError(
            f"simulation.law_at = 'stages' runs the law at every RK4 stage of every physics "
            f"step: mujoco.control_period must be unset (or the step {h}), got "
            f"{settings.control_period}; a control period is law_at = 'steps'")
    noise_steps = substeps if settings.noise_period is None else whole_steps(
        settings.noise_period, h, "simulation.noise_period")
    steps = int(round(settings.duration / h))
    bound = np.broadcast_to(np.asarray(settings.state_bound, dtype=float), (plant.order,))
    return loop.LoopPlan(
        h=h, steps=steps, substeps=substeps, noise_steps=noise_steps,
        control_bound=float(settings.control_bound), state_bound=np.array(bound, dtype=float),
        reference=reference.reference_kernel(),
        disturbances=pack(settings.disturbances, h=h, steps=steps, seed=seed,
                          order=plant.order, body_id=body_resolver(plant.model),
                          noise_variance=settings.noise_variance, noise_steps=noise_steps,
                          extra=legacy_input(settings.input_disturbance)),
        motor=(plant.motor.kernel(h, actuator_torque_range(plant.model, plant.actuator_id))
               if plant.motor is not None else np.zeros(0)),
        control_limit=settings.limit)


# ------------------------------------------------------------------ the compiled engine

_MJ_STATE_TIME = 1 << 0  # mjtState bits (mjtype.h); checked against the bindings
_MJ_STATE_QVEL = 1 << 2
_MJ_STATE_CTRL = 1 << 6
_MJ_STATE_USERDATA = 1 << 12
_mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))
_mj_forward = types.ExternalFunction("mj_forward", types.void(types.intp, types.intp))
_mj_state_size = types.ExternalFunction("mj_stateSize", types.intc(types.intp, types.intc))
_mj_get_state = types.ExternalFunction(
    "mj_getState", types.void(types.intp, types.intp, types.intp, types.intc))
_mj_set_state = types.ExternalFunction(
    "mj_setState", types.void(types.intp, types.intp, types.intp, types.intc))
_native: dict = {}
_NATIVE_LOCK = threading.RLock()



class CompiledEngineUnavailableError(FuzzyctlError, RuntimeError):
    """The compiled engine cannot run here (no libmujoco beside the mujoco package, or a
    MuJoCo whose mjtState bits changed); use ``engine="callback"``."""


def _mujoco_library() -> str:
    folder = os.path.dirname(mujoco.__file__)
    exact = os.path.join(folder, f"libmujoco.so.{mujoco.__version__}")
    found = [exact] if os.path.exists(exact) else sorted(
        glob.glob(os.path.join(folder, "libmujoco*.so*"))
        + glob.glob(os.path.join(folder, "libmujoco*.dylib")))
    if not found:
        raise CompiledEngineUnavailableError(
            f"no libmujoco shared library in {folder}; the compiled engine links mj_step "
            "from it: use engine='callback'")
    return found[0]


def _ensure_native() -> dict:
    """Link libmujoco for the compiled code (once per process, whichever thread comes
    first); the compiled callback."""
    with _NATIVE_LOCK:
        return _native or _link_native()


def _link_native() -> dict:
    if not _native:
        for name, bit in (("mjSTATE_TIME", _MJ_STATE_TIME), ("mjSTATE_QVEL", _MJ_STATE_QVEL),
                          ("mjSTATE_CTRL", _MJ_STATE_CTRL),
                          ("mjSTATE_USERDATA", _MJ_STATE_USERDATA)):
            if int(getattr(mujoco.mjtState, name)) != bit:
                raise CompiledEngineUnavailableError(
                    f"MuJoCo {mujoco.__version__} changed {name}; use engine='callback'")
        llvm.load_library_permanently(_mujoco_library())
        _native["callback"] = cfunc(types.void(types.intp, types.intp), cache=True,
                                    nogil=True)(_staged_callback)
    return _native


def _staged_callback(m, d):
    """mjcb_control of the compiled engine when the command changes inside a step
    (:func:`stage_mode`): :func:`stage_command_kernel` at each call, as the callback
    engine runs it. The step's context is in the run's own ``data.userdata``; calls for any
    other MjData are ignored."""
    size = _mj_state_size(m, _MJ_STATE_USERDATA)
    if size < _UD_HEADER:
        return
    nv = _mj_state_size(m, _MJ_STATE_QVEL)
    nu = _mj_state_size(m, _MJ_STATE_CTRL)
    buf = np.empty(1 + nv + nu + size)
    _mj_get_state(m, d, buf.ctypes.data,
                  _MJ_STATE_TIME | _MJ_STATE_QVEL | _MJ_STATE_CTRL | _MJ_STATE_USERDATA)
    ud = buf[1 + nv + nu:]
    if ud[size - _UD_MAGIC] != _MAGIC or ud.view(np.int64)[size - _UD_DATA] != d:
        return  # another model or data: not ours
    entry = ud.view(np.int64)[size - _UD_ENTRY]
    if entry != 0:  # law_at = "stages": the loop's _law_stage, on the run's own arrays
        call_entry(entry, ud.view(np.int64)[size - _UD_ENTRY_VALUE], buf[0])
        return
    command = stage_command_kernel(ud, buf[0], buf[1 + int(ud[size - _UD_DOF])])
    if np.isfinite(command):
        buf[1 + nv + int(ud[size - _UD_CTRL])] = command
    _mj_set_state(m, d, buf[1 + nv:].ctypes.data, _MJ_STATE_CTRL | _MJ_STATE_USERDATA)


# ------------------------------------------------- the joints of a physics step
#
# The compiled loop runs each phase of a step once per joint, on that joint's law, plan,
# state and log. It gets them as tables with one row per joint (each row a buffer of
# :func:`fuzzyctl.laws.abi.pack_rows`, whose views the Python side holds) and rebuilds
# joint j's from row j: the number of joints is data, so one compiled loop serves any
# robot. The structures of a plan, a state and a log are fixed (:func:`_structures`).


def _structures() -> tuple[tuple, tuple, tuple]:
    """The structures (:func:`fuzzyctl.laws.abi.structure`) of one joint's plan, loop state
    and log, from a small instance of each built as a run builds them."""
    plan = loop.LoopPlan(
        h=0.1, steps=1, substeps=1, noise_steps=1, control_bound=1.0,
        state_bound=np.ones(2), reference=SineSum().reference_kernel(),
        disturbances=pack((), h=0.1, steps=1, seed=0, order=2), motor=np.zeros(0),
        control_limit=np.inf)
    state = loop.loop_state(np.zeros(2), 2, 3, np.zeros(1))
    return (abi.structure(plan), abi.structure(state),
            abi.structure(loop.new_log(1, 2, 2)))


_PLAN_SHAPE, _STATE_SHAPE, _LOG_SHAPE = _structures()
_plan_row = abi.unpacker(_PLAN_SHAPE)
_state_row = abi.unpacker(_STATE_SHAPE)
_log_row = abi.unpacker(_LOG_SHAPE)


class JointTables(NamedTuple):
    """Every joint's law (its entry's address and parameters), plan, state and log, one
    row per joint (module comment above)."""

    addresses: np.ndarray
    laws: np.ndarray
    plans: np.ndarray
    states: np.ndarray
    logs: np.ndarray


def joint_tables(laws, plans, sts, logs) -> tuple[JointTables, tuple, tuple, tuple]:
    """The tables of a run's joints, and their plans, states and logs as views into them
    (what the Python side then reads and writes).

    Raises:
        ConfigError: a plan, state or log of another structure than the loop's.
    """
    for what, items, shape in (("plan", plans, _PLAN_SHAPE), ("state", sts, _STATE_SHAPE),
                               ("log", logs, _LOG_SHAPE)):
        for item in items:
            if abi.structure(item) != shape:
                raise ConfigError(f"a joint's loop {what} of another layout than the "
                                  "compiled loop's")
    law_table = np.zeros((len(laws), max(law.params.shape[0] for law in laws)))
    for j, law in enumerate(laws):  # each row the law's own buffer (abi.flatten), as it is
        law_table[j, :law.params.shape[0]] = law.params
    plan_table, plan_views = abi.pack_rows(list(plans))
    state_table, state_views = abi.pack_rows(list(sts))
    log_table, log_views = abi.pack_rows(list(logs))
    addresses = np.array([law.address for law in laws], dtype=np.int64)
    return (JointTables(addresses, law_table, plan_table, state_table, log_table),
            tuple(plan_views), tuple(state_views), tuple(log_views))


#: a joint's phase of a step: compiled on its own and inlined by LLVM, not by numba's own
#: inliner (``inline="always"``), which here silently dropped writes of its caller (dead
#: code elimination, as in numba issue 9778); without reference counting like its loop
_PHASE = {**JIT, "forceinline": True, "_nrt": False}


@njit(**_PHASE)
def _joint_sample(k, qpos, qvel, j, jq, jv, tables):
    """Joint j's sample step at physics step k (:func:`_sample_step`) on its rows."""
    return _SAMPLE(k, qpos, qvel, jq[j], jv[j], LawCall(tables.addresses[j], tables.laws[j]),
                   _plan_row(tables.plans[j])[0], _state_row(tables.states[j])[0],
                   _log_row(tables.logs[j])[0])


@njit(**_PHASE)
def _joint_actuate(k, qvel, ctrl, xfrc, j, jv, ic, tables):
    """Joint j's actuator command and dynamics pushes for the step from sample k."""
    plan = _plan_row(tables.plans[j])[0]
    ctrl[ic[j]] = loop.actuation(k, qvel[jv[j]], plan, _state_row(tables.states[j])[0])
    apply_wrenches(plan.disturbances, k, k * plan.h, xfrc)  # held over the step


@njit(**_PHASE)
def _joint_check(qpos, qvel, j, jq, jv, tables):
    """After the step: joint j's state in its bounds and adaptive state finite, or the
    failing status."""
    st = _state_row(tables.states[j])[0]
    x = _state(qpos, qvel, jq[j], jv[j], st, st.held[loop.TORQUE_NEXT])
    return loop.after_step(x, _plan_row(tables.plans[j])[0], st)


@njit(**_PHASE)
def _first_joint(tables):
    """Joint 0's plan and state (the run's steps; the staged joint)."""
    return _plan_row(tables.plans[0])[0], _state_row(tables.states[0])[0]


def _compiled(mptr, dptr, qpos, qvel, ctrl, userdata, xfrc, warnings, counts, force, jq, jv,
              ic, actuators, mode, tables, phys, low, high, k0, k1, work):
    """Physics steps k0..k1 - 1 of the compiled engine, every joint j's sample step on
    its row of ``tables`` (:class:`JointTables`). Returns (status, k, j): RUNNING at the
    end of the chunk, OK at the horizon, else the failing step and joint. ``work``: None,
    or the law at RK4's stages (law_at = "stages", one joint; its entry in userdata until
    the caller clears it, :func:`clear_entry`)."""
    n = jq.shape[0]
    first_plan, first_st = _first_joint(tables)
    warned = first_st.warned
    loop.copy_into(warned, warnings)
    end = userdata.shape[0]
    last = first_plan.steps
    if work is not None:
        entry, value = _law_stage_entry(StageCall(
            qpos, qvel, ctrl, userdata, jq[0], jv[0], ic[0],
            LawCall(tables.addresses[0], tables.laws[0]), first_plan, first_st, work))
        slots = userdata.view(np.int64)
        slots[end - _UD_ENTRY], slots[end - _UD_ENTRY_VALUE] = entry, value
    for k in range(k0, min(k1, last + 1)):
        loop.copy_into(phys.qpos[k], qpos)
        bad, culprit = loop.OK, 0
        for j in range(n):  # every joint samples (and logs) before a failure stops the run
            status = _joint_sample(k, qpos, qvel, j, jq, jv, tables)
            if status != loop.OK and bad == loop.OK:
                bad, culprit = status, j
        if bad != loop.OK:
            return bad, k, culprit
        if work is not None:  # stage 0's adaptive rates
            loop.copy_into(work.rates[0], first_st.rate)
        if k == last:
            _mj_forward(mptr, dptr)  # the contacts at t_K, as the callback engine's
            _record_kernel(k, counts, force, actuators, phys)
            return loop.OK, k, 0
        for j in range(n):
            _joint_actuate(k, qvel, ctrl, xfrc, j, jv, ic, tables)
        if mode != NO_STAGES:  # the compiled mjcb_control sets each stage's command
            arm_kernel(userdata, k, first_plan, first_st)
        _mj_step(mptr, dptr)
        _record_kernel(k, counts, force, actuators, phys)
        if mode != NO_STAGES and userdata[end - _UD_ARMED] != 0.0:
            return loop.NOT_CALLED, k, 0
        if mode == MOTOR_STAGES and not stages_end_kernel(userdata, first_plan, first_st):
            return loop.NOT_CALLED, k, 0
        if work is not None:
            if userdata[end - _UD_STAGE] != 4.0:
                return loop.NOT_CALLED, k, 0
            loop.stage_rates_end(first_plan, first_st, work)
        for w in range(warnings.shape[0]):
            if warnings[w] > warned[w]:
                return loop.WARNED, k, 0
        for j in range(n):  # every joint's state in its bounds, adaptive state finite
            status = _joint_check(qpos, qvel, j, jq, jv, tables)
            if status != loop.OK:
                return status, k, j
        if _outside_kernel(qpos, low, high) >= 0:
            return loop.OUTSIDE_MODEL, k, 0
    return loop.RUNNING, min(k1, last + 1) - 1, 0


_COMPILED = njit(**NO_REFCOUNT)(_compiled)  # one loop for every law (a LawCall each)
ENGINES = ("compiled", "callback")
_CONFIG_INTEGRATOR = {"EULER": "Euler", "IMPLICIT": "implicit", "IMPLICITFAST": "implicitfast"}


def clear_entry(userdata: np.ndarray) -> None:
    """Forget the entry of a finished call of the compiled loop (law_at = "stages"): its
    address was valid only while that call ran."""
    if userdata.shape[0] >= _UD_HEADER:
        slots = userdata.view(np.int64)
        slots[-_UD_ENTRY] = slots[-_UD_ENTRY_VALUE] = 0


class MujocoRun:
    """One closed loop on MuJoCo, set up and advanced in pieces: :func:`simulate_mujoco`
    runs it to the horizon, the Gymnasium environment (:mod:`fuzzyctl.envs.gym`) one
    control period at a time. Arguments, engines and errors as :func:`simulate_mujoco`'s;
    a :class:`~fuzzyctl.plants.mujoco.plant.JointsPlant` runs one loop per joint (:class:`Joints`).
    """

    def __init__(self, plant: MujocoPlant | JointsPlant, law: ControlLaw | DecentralisedAFBC,
                 reference: SineSum | Waypoints | Sequence[SineSum | Waypoints],
                 x0: np.ndarray, settings: MujocoSettings | Sequence[MujocoSettings], *,
                 on_step: StepObserver | None = None, engine: str | None = None,
                 meta: dict | None = None) -> None:
        if engine is not None and engine not in ENGINES:
            raise ConfigError(f"unknown engine {engine!r}; available: {', '.join(ENGINES)}")
        self.multi = multi = isinstance(plant, JointsPlant)
        plants, laws, kernels, references, per_joint = _joint_parts(plant, law, reference,
                                                                    settings)
        kernel, first = kernels[0], per_joint[0]
        integrator = mujoco.mjtIntegrator(int(plant.model.opt.integrator))
        integrator_name = integrator.name[len("mjINT_"):]
        law_at = first.law_at
        check_law_at(law_at, _CONFIG_INTEGRATOR.get(integrator_name, integrator_name))
        if len(plants) > 1 and law_at == "stages":
            raise ConfigError(
                f"simulation.law_at = 'stages' runs one joint's law at RK4's stages; this "
                f"plant has {len(plants)} joints ({', '.join(p.joint for p in plants)}): "
                "use law_at = 'steps' (the sampled-data controller) with several joints")
        x0 = np.asarray(x0, dtype=float)
        plans = tuple(_plan(p, lw, r, s, int(s.seed))
                      for p, lw, r, s in zip(plants, laws, references, per_joint, strict=True))
        self.plan = plan = plans[0]
        modes = [stage_mode(p.motor, input_terms(pl.disturbances), integrator_name,
                            law_at)
                 for p, pl in zip(plants, plans, strict=True)]
        mode = modes[0]
        if len(plants) > 1 and any(m != NO_STAGES for m in modes):
            raise ConfigError(
                "with more than one joint, no joint's command may change inside a physics "
                "step: drop the periodic input disturbance of a joint without a motor, and "
                "run motors under Euler or implicitfast (under RK4 the motor torque changes "
                "at each stage)")
        terms = input_terms(plan.disturbances)
        needed = context_size(mode, terms)
        short = plant.model.nuserdata < needed
        if engine is None:
            engine = ("callback" if kernel is None or on_step is not None or short
                      or numba.config.DISABLE_JIT else "compiled")
        if engine == "compiled":
            if numba.config.DISABLE_JIT:
                raise CompiledEngineUnavailableError(
                    "NUMBA_DISABLE_JIT=1: the compiled engine calls MuJoCo's C mj_step from "
                    "compiled code; use engine='callback' (the same sample step, in Python)")
            if kernel is None:
                require_kernel(law, "the compiled MuJoCo engine")
            if on_step is not None:
                raise ConfigError("on_step runs Python after every physics step: use "
                                  "engine='callback' with it")
            if short:
                raise ConfigError(
                    f"with a periodic input disturbance, a motor under RK4 or law_at = "
                    f"'stages' the compiled engine keeps its callback state in data.userdata: "
                    f"the model needs "
                    f"nuserdata >= {needed}, it has {plant.model.nuserdata}; build it with "
                    "fuzzyctl.runner.compiled_model")
            _ensure_native()
        self.plant, self.engine, self.mode, self.on_step = plant, engine, mode, on_step
        self.data = data = mujoco.MjData(plant.model)
        plant.set_state(data, x0)  # checks x0; its mj_forward runs with no callback installed
        starts = plant.split(x0) if multi else [x0]
        sts = tuple(loop.loop_state(
            lw.initial_adaptive_state(), p.order, reference_order(lw) + 1,
            np.zeros(1) if kn is None or not numba.config.DISABLE_JIT else alpha_buffer(kn),
            float(xj[2]) if p.motor is not None else 0.0, len(data.warning))
            for p, lw, kn, xj in zip(plants, laws, kernels, starts, strict=True))
        logs = tuple(loop.new_log(plan.steps, p.order, st.adaptive.shape[0])
                     for p, st in zip(plants, sts, strict=True))
        if not numba.config.DISABLE_JIT:  # the loops call each law through its entry
            kernels = tuple(None if kn is None else law_call(kn) for kn in kernels)
        self.tables = None
        if engine == "compiled":  # one row per joint; plans, states, logs: views into them
            self.tables, plans, sts, logs = joint_tables(kernels, plans, sts, logs)
            self.plan = plan = plans[0]
        self.st, self.log = sts[0], logs[0]
        self.work = (loop.stage_work(self.st.adaptive.shape[0]) if law_at == "stages"
                     else None)
        self.phys = _physics_log(plan.steps, plant.model.nq, len(plants))
        # an arm's joints are held by their controllers: no tip bound (one joint: as ever)
        held = tuple(p.joint_id for p in plants) if len(plants) > 1 else ()
        self.all_bounds = [_joint_bounds(p, s, pl, held)
                           for p, s, pl in zip(plants, per_joint, plans, strict=True)]
        self.bounds = self.all_bounds[0]
        self.low, self.high = bound_arrays(self.bounds)  # the same qpos arrays for all
        self.joints = joints = Joints(
            plants, kernels, plans, sts, logs,
            *(np.array([p.indices[i] for p in plants], dtype=np.int64) for i in range(3)),
            np.array([p.actuator_id for p in plants], dtype=np.int64))
        self.settings, self.per_joint = first, per_joint
        h = plan.h
        if multi:
            self.meta = {
                "backend": "mujoco", "law": type(law).__name__, "timestep": h,
                "integrator": integrator_name, "stages": _MODE_NAMES[mode], "law_at": law_at,
                "noise_variance": first.noise_variance, "seed": int(first.seed),
                "duration": plan.steps * h,
            } | _joints_meta(plants, laws, per_joint, plans, self.all_bounds)
        else:
            self.meta = {
                "backend": "mujoco", "law": type(law).__name__, "joint": plant.joint,
                "actuator": plant.actuator, "timestep": h, "integrator": integrator_name,
                "stages": _MODE_NAMES[mode], "law_at": law_at, "control_period": plan.substeps * h,
                "motor": plant.motor is not None, "noise_variance": first.noise_variance,
                "noise_period": plan.noise_steps * h, "seed": int(first.seed),
                "duration": plan.steps * h, "control_limit": first.control_limit,
                "bounds": self.bounds,
            }
        self.meta |= dict(meta or {}) | {
            "engine": engine, "law_engine": "python" if kernel is None else "compiled"}
        self.counts = _counts_view(data)
        self.before = _warning_counts(data)
        if engine == "compiled":
            if mode != NO_STAGES:
                write_context(data.userdata, mode, plants[0], plan, data._address)
            self.compiled = _COMPILED
        else:
            context = np.zeros(max(context_size(mode, terms), 1))
            if mode != NO_STAGES:
                write_context(context, mode, plants[0], plan)
            self.context = context
            self.closed = _ClosedLoop(plant.model, data, law, joints, self.phys.qpos, mode,
                                      context, self.work)
        self.k, self.status, self.last, self.culprit = 0, loop.RUNNING, -1, 0

    def advance(self, k1: int) -> bool:
        """Run physics steps up to k1 (exclusive); False once the run has ended (its
        horizon reached, or a stop: :meth:`result` says which)."""
        if self.status == loop.RUNNING and k1 > self.k:
            run = self._compiled_steps if self.engine == "compiled" else self._callback_steps
            self.status, self.last, self.culprit = run(self.k, k1)
            self.k = self.last + 1
        return self.status == loop.RUNNING

    def _compiled_steps(self, k0: int, k1: int) -> tuple[int, int, int]:
        data, js = self.data, self.joints
        with (shared_callback(_native["callback"].ctypes) if self.mode != NO_STAGES
              else nullcontext()):
            try:
                return self.compiled(
                    self.plant.model._address, data._address, data.qpos, data.qvel,
                    data.ctrl, data.userdata, data.xfrc_applied, data.warning.number,
                    self.counts, data.actuator_force, js.jq, js.jv, js.ic, js.actuators,
                    self.mode, self.tables, self.phys, self.low, self.high, k0, k1,
                    self.work)
            finally:
                clear_entry(data.userdata)

    def _callback_steps(self, k0: int, k1: int) -> tuple[int, int, int]:
        model, data, plan, js, closed = (self.plant.model, self.data, self.plan, self.joints,
                                         self.closed)
        counts, phys = self.counts, self.phys
        pushes = any(bool(np.any(pl.disturbances.rows[:, ENTRY] == DYNAMICS))
                     for pl in js.plans)
        with control_callback(closed) as previous:
            closed.previous = previous
            for k in range(k0, min(k1, plan.steps + 1)):
                self.before = warnings = _warning_counts(data)
                closed.armed = k
                try:
                    if k < plan.steps:
                        if pushes:
                            for pl in js.plans:
                                _wrenches(pl, k, data.xfrc_applied)
                        mujoco.mj_step(model, data)
                    else:
                        mujoco.mj_forward(model, data)  # records the last sample
                except _ControlDiverged as error:
                    status, culprit = error.args
                    return status, k, culprit
                if closed.armed is not None:
                    closed.armed = None
                    return loop.NOT_CALLED, k, 0
                _record(k, counts, data.actuator_force, js.actuators, phys)
                if self.mode == MOTOR_STAGES and k < plan.steps and not _stages_end(
                        self.context, plan, self.st):
                    return loop.NOT_CALLED, k, 0
                if self.work is not None and k < plan.steps:
                    if self.context[-_UD_STAGE] != 4.0:
                        return loop.NOT_CALLED, k, 0
                    _stage_rates_end(plan, self.st, self.work)
                if k == plan.steps:
                    return loop.OK, k, 0
                if _new_warnings(warnings, data):
                    return loop.WARNED, k, 0
                for j, (p, pl, st) in enumerate(zip(js.plants, js.plans, js.sts,
                                                    strict=True)):
                    x = p.state(data, st.held[loop.TORQUE_NEXT])
                    if not (np.all(np.isfinite(x)) and np.all(np.abs(x) <= pl.state_bound)):
                        return loop.BAD_STATE, k, j
                    if not np.all(np.isfinite(st.adaptive_next)):
                        return loop.BAD_ADAPTIVE, k, j
                if _outside(data.qpos, self.low, self.high) >= 0:
                    return loop.OUTSIDE_MODEL, k, 0
                if self.on_step is not None:
                    self.on_step(model, data, k)
        return loop.RUNNING, min(k1, plan.steps + 1) - 1, 0

    def measurement(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x as the law measures it, ref = [y_m, y_m', ...], the true x) at the next
        physics step k: the engines' own :func:`_begin`, which they run again at k and which
        changes nothing there (a multi-joint run: the joints' stacked, refs one row each)."""
        js, out = self.joints, []
        for j in range(len(js.plans)):
            st = js.sts[j]
            _begin(self.k, self.data.qpos, self.data.qvel, js.jq[j], js.jv[j], js.plans[j],
                   st)
            out.append((st.seen.copy(), st.ref.copy(), st.x.copy()))
        if not self.multi:
            return out[0]
        return (np.concatenate([o[0] for o in out]), np.array([o[1] for o in out]),
                np.concatenate([o[2] for o in out]))

    def result(self) -> Trajectory:
        """The trajectory of a finished run (a partial one, not a success, if it is still
        running).

        Raises:
            DivergenceError: the run left its bounds; carries the partial trajectory.
            CallbackNotCalledError: something replaced the control callback during the run.
        """
        plan, meta, data, js = self.plan, self.meta, self.data, self.joints
        h, steps, status = plan.h, plan.steps, self.status

        def trajectory(count: int, *, success: bool, message: str) -> Trajectory:
            if self.multi:
                return loop.trajectory(_stacked(js.logs), count, success=success,
                                       message=message, meta=meta, physics=self.phys)
            return loop.trajectory(js.logs[0], count, success=success, message=message,
                                   meta=meta, physics=self.phys._replace(
                                       actuator_force=self.phys.actuator_force[:, 0]))

        if status == loop.OK:
            return trajectory(steps + 1, success=True, message="completed")
        k, t_next, j = self.last, (self.last + 1) * h, self.culprit
        if status == loop.RUNNING:
            return trajectory(k + 1, success=False, message=f"stopped at t = {k * h:.3f} s")
        if status == loop.NOT_CALLED:
            raise CallbackNotCalledError(
                f"MuJoCo did not call the rollout's control callback at step {k}: "
                "mjcb_control was replaced during the run (use "
                "fuzzyctl.plants.mujoco.callback.control_callback, which restores it)")
        who = f"joint {js.plants[j].joint!r}: " if self.multi else ""
        t_stop, criterion = t_next, "outside_bounds"
        if status == loop.BAD_CONTROL:
            t_stop, criterion = k * h, "control_unbounded"
            message = (f"{who}control became singular or unbounded (u = "
                       f"{js.logs[j].u[k]:.3g}, bound {self.per_joint[j].control_bound:g}) "
                       f"at t = {k * h:.3f} s")
        elif status == loop.WARNED:
            criterion = "simulation_unstable"
            new = _new_warnings(self.before, data)
            message = (f"MuJoCo warned {', '.join(new)} during the step to t = {t_next:.3f} "
                       "s (the simulation is unstable; MuJoCo resets the state after a bad "
                       "qacc)")
        elif status == loop.BAD_STATE:
            x = js.plants[j].state(data, js.sts[j].held[loop.TORQUE_NEXT])
            if not np.all(np.isfinite(x)):
                criterion = "non_finite"
            message = (f"{who}state {np.array2string(x, precision=3)} left |x| <= "
                       f"{js.plans[j].state_bound} at t = {t_next:.3f} s")
        elif status == loop.OUTSIDE_MODEL:
            message = _outside_message(self.bounds, data.qpos, t_next)
        else:
            criterion = "non_finite"
            message = f"{who}adaptive state became non-finite at t = {t_next:.3f} s"
        meta["stop"] = {"criterion": criterion, "t": t_stop, "detail": message}
        if self.multi and status not in (loop.WARNED, loop.OUTSIDE_MODEL):
            meta["stop"]["joint"] = js.plants[j].joint
        raise DivergenceError(message, trajectory(k + 1, success=False, message=message))


def simulate_mujoco(
    plant: MujocoPlant | JointsPlant,
    law: ControlLaw | DecentralisedAFBC,
    reference: SineSum | Waypoints | Sequence[SineSum | Waypoints],
    x0: np.ndarray,
    settings: MujocoSettings | Sequence[MujocoSettings],
    *,
    progress: bool = False,
    on_step: StepObserver | None = None,
    engine: str | None = None,
    meta: dict | None = None,
) -> Trajectory:
    """Run ``law`` on ``plant`` (a MuJoCo model with its joint, actuator and optional
    motor) tracking ``reference`` from ``x0``, at the model's step and integrator.

    Args:
        plant: the plant; its model is only read (compile it with the userdata the
            compiled engine needs for a staged disturbance: :func:`userdata_needed`). A
            :class:`~fuzzyctl.plants.mujoco.plant.JointsPlant` runs N joints, each with its own
            single-joint loop inside the one physics step (decentralised control).
        law: a control law of the plant's order: a built-in one (compiled), or one
            written in Python (callback engine only); for a JointsPlant a
            :class:`~fuzzyctl.laws.decentralised.DecentralisedAFBC`, one law per joint.
        reference: y_m, a sine sum or a trajectory through waypoints (for a JointsPlant:
            one per joint).
        x0: the initial state (q, q') or (q, q', torque); for a JointsPlant each joint's
            in turn.
        settings: horizon, control period, noise, bounds, limit, input disturbance. For
            a JointsPlant one per joint (equal durations), or one for all: joint j then
            draws its noise from seed + j and a ``state_bound`` of the stacked length is
            split by joint.
        progress: show a progress bar on a terminal.
        on_step: ``on_step(model, data, k)`` after each physics step (callback engine).
        engine: "compiled", "callback" (module docstring: the same numbers), or None
            (default): compiled where it can run, else callback (a law written in
            Python, an ``on_step`` observer, a model without the userdata a staged
            disturbance needs, NUMBA_DISABLE_JIT). ``meta["engine"]`` says which ran,
            ``meta["law_engine"]`` whether the law ran compiled or in Python.
        meta: added to the trajectory's metadata.

    Returns:
        One sample per physics step, t_k = k h for k = 0..round(duration / h); ``u`` is
        the law's (held, limited) output, without the input disturbance; the physics
        record (qpos, contacts, limits, actuator_force) of every sample. For a
        JointsPlant y, y_m, u and actuator_force have one column per joint, x, z and
        adaptive the joints' columns side by side, ``meta["joints"]`` the layout and each
        joint's bounds (:meth:`~fuzzyctl.sim.trajectory.Trajectory.joint` takes one out).

    Raises:
        ConfigError: a period that is not a whole number of physics steps, an x0 or law
            of the wrong order, an unknown engine, a Python law on the compiled engine,
            a JointsPlant of N > 1 joints with a command that changes inside a step.
        DivergenceError: the run left its bounds; carries the partial trajectory.
        CallbackNotCalledError: something replaced the control callback during the run.
    """
    run = MujocoRun(plant, law, reference, x0, settings, on_step=on_step, engine=engine,
                    meta=meta)
    return loop.run_to_end(run, desc="mujoco", progress=progress)


def _joint_parts(plant, law, reference, settings) -> tuple[tuple, tuple, tuple, tuple, tuple]:
    """(plants, laws, kernels, references, settings), one entry per joint.

    Raises:
        ConfigError: a JointsPlant without a DecentralisedAFBC of as many joints, or
            references / settings that are not one per joint, or of unequal durations.
    """
    if not isinstance(plant, JointsPlant):
        if isinstance(law, DecentralisedAFBC):
            raise ConfigError("a DecentralisedAFBC runs on a JointsPlant (one law per joint), "
                              "not on a single-joint MujocoPlant")
        return (plant,), (law,), (compiled_kernel(law),), (reference,), (settings,)
    n = plant.n_joints
    joint_laws = getattr(law, "laws", None)
    if not isinstance(joint_laws, tuple) or len(joint_laws) != n:
        raise ConfigError(f"a plant of {n} joints ({', '.join(plant.joints)}) needs a "
                          f"law of {n} joints (a DecentralisedAFBC, or a Python law with "
                          f"one JointShape per joint), got {type(law).__name__}"
                          + (f" of {len(joint_laws)}" if isinstance(joint_laws, tuple)
                             else ""))
    for j, (p, lw) in enumerate(zip(plant.plants, joint_laws, strict=True)):
        if lw.order != p.order:
            raise ConfigError(f"joint {j + 1} ({p.joint!r}) has order {p.order} "
                              f"({'with' if p.motor else 'without'} a motor), its law "
                              f"{lw.order}")
    references = ((reference,) * n if isinstance(reference, SineSum | Waypoints)
                  else tuple(reference))
    if len(references) != n:
        raise ConfigError(f"{len(references)} references for {n} joints: give one per joint")
    if isinstance(settings, MujocoSettings):
        bound = np.asarray(settings.state_bound, dtype=float)
        split = plant.split(bound) if bound.shape == (plant.order,) else [bound] * n
        per_joint = tuple(dataclasses.replace(
            settings, seed=int(settings.seed) + j,
            state_bound=tuple(float(v) for v in np.atleast_1d(split[j])))
            for j in range(n))
    else:
        per_joint = tuple(settings)
        if len(per_joint) != n:
            raise ConfigError(f"{len(per_joint)} settings for {n} joints: give one for all "
                              "or one per joint")
        durations = {s.duration for s in per_joint}
        if len(durations) > 1:
            raise ConfigError(f"the joints' settings have different durations {durations}: "
                              "one run has one horizon")
    kernels = law.kernels() if isinstance(law, DecentralisedAFBC) else (None,) * n
    return plant.plants, joint_laws, kernels, references, per_joint


def _joint_bounds(plant: MujocoPlant, settings: MujocoSettings, plan: loop.LoopPlan,
                  held: tuple[int, ...] = ()) -> dict:
    """The verdict's bounds of one joint's run, with where its motor saturates; ``held``:
    the joints of a multi-joint run (bounded by their ranges, no tip bound)."""
    bounds = settings.bounds if settings.bounds is not None else _model_bounds(plant, held)
    if plant.motor is not None:  # where the motor saturates (verdict: saturation fraction)
        volts, t_low, t_high = (float(v) for v in plan.motor[3:6])
        bounds = bounds | {"motor": {
            "voltage_limit": volts if np.isfinite(volts) else None,
            "torque_range": [v if np.isfinite(v) else None for v in (t_low, t_high)]}}
    return bounds


def _joints_meta(plants, laws, per_joint, plans, bounds) -> dict:
    """meta["joints"]: each joint's names, columns (states: of x and z, adaptive) and
    bounds, for :meth:`fuzzyctl.sim.trajectory.Trajectory.joint`."""
    out, x_at, a_at = [], 0, 0
    for p, lw, s, pl, b in zip(plants, laws, per_joint, plans, bounds, strict=True):
        size = lw.initial_adaptive_state().shape[0]
        out.append({
            "joint": p.joint, "actuator": p.actuator, "motor": p.motor is not None,
            "states": [x_at, x_at + p.order], "adaptive": [a_at, a_at + size],
            "control_period": pl.substeps * pl.h, "noise_period": pl.noise_steps * pl.h,
            "control_limit": s.control_limit, "seed": int(s.seed), "bounds": b})
        x_at, a_at = x_at + p.order, a_at + size
    return {"joints": out, "joint": [p.joint for p in plants],
            "actuator": [p.actuator for p in plants]}


def _stacked(logs: tuple[loop.Log, ...]) -> loop.Log:
    """The joints' logs side by side (one column per joint of y, y_m, u)."""
    return loop.Log(
        logs[0].t, np.hstack([lg.x for lg in logs]),
        np.column_stack([lg.y for lg in logs]), np.column_stack([lg.y_m for lg in logs]),
        np.column_stack([lg.u for lg in logs]), np.hstack([lg.z for lg in logs]),
        np.hstack([lg.adaptive for lg in logs]))


_BOUNDS: OrderedDict[tuple, tuple[mujoco.MjModel, dict]] = OrderedDict()
_BOUNDS_KEPT = 32


def _model_bounds(plant: MujocoPlant, held: tuple[int, ...] = ()) -> dict:
    """:func:`fuzzyctl.plants.mujoco.bounds.model_bounds` of the plant, once per model (a
    sweep reuses the per-process model; ~120 mj_forward calls otherwise at every run). A
    copy: callers may add to it."""
    key = (plant.model._address, plant.joint_id, plant.actuator_id, plant.motor is not None,
           held)
    with _NATIVE_LOCK:
        hit = _BOUNDS.get(key)
        if hit is not None and hit[0] is plant.model:  # the same, still living model
            _BOUNDS.move_to_end(key)
            return copy.deepcopy(hit[1])
    bounds = model_bounds(plant.model, plant.joint_id, plant.actuator_id,
                          motor=plant.motor is not None, held=held)
    with _NATIVE_LOCK:
        _BOUNDS[key] = (plant.model, bounds)  # the model kept alive: its address stays its
        while len(_BOUNDS) > _BOUNDS_KEPT:
            _BOUNDS.popitem(last=False)
    return copy.deepcopy(bounds)


def _outside_message(bounds: dict, qpos: np.ndarray, t: float) -> str:
    """Which joint left the model's bounds (:func:`fuzzyctl.plants.mujoco.bounds.model_bounds`)."""
    low, high = bound_arrays(bounds)
    i = int(_outside(qpos, low, high))
    joint = next((j for j in bounds["joints"] if j["qpos"] == i), {"name": f"qpos[{i}]",
                                                                   "source": ""})
    return (f"failed: outside_bounds: joint {joint['name']!r} q = {qpos[i]:.4g} left "
            f"[{low[i]:.4g}, {high[i]:.4g}] ({joint['source']}) at t = {t:.3f} s")
