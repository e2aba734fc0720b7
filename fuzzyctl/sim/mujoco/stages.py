"""What happens in one physics step: the sample step, the step's context and its stages.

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
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core.reference import Signal, signal_value
from fuzzyctl.core.taylor import INLINE, JIT, NO_REFCOUNT
from fuzzyctl.plants.motor import limited_torque, limited_voltage
from fuzzyctl.plants.mujoco.plant import MujocoPlant
from fuzzyctl.sim import loop
from fuzzyctl.sim.disturbance import ENTRY, INPUT, ROW, apply_wrenches, stage_signal
from fuzzyctl.sim.entry import entry_point_for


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


@njit(**JIT)
def _stages_end(ud, plan, st):
    return stages_end_kernel(ud, plan, st)

