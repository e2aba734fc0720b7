"""One closed-loop step, compiled: what the analytic simulator, the MuJoCo callback and
the compiled MuJoCo rollout all run at sample k (t_k = k h).

:func:`begin_sample` draws the measurement (the output disturbances of
:mod:`fuzzyctl.sim.disturbance` added to the state the law sees), the reference and its
derivatives, and at the start of a control period commits the adaptive state; the law
then runs (:func:`fuzzyctl.laws.kernel.evaluate`, or a law in Python on the callback
engine); :func:`end_sample` takes one forward-Euler step of the
adaptive state over the period (committed when the next period starts), holds u, records
the sample and checks u. :func:`control_sample` is the three in one.
:func:`stage_law` is the law at a stage s = 0..3 of a classical RK4 step (the
continuous-time controller: the analytic "rk4" mode, MuJoCo's ``law_at = "stages"``), and
:func:`stage_rates_end` the RK4 step of the adaptive state from the four stages' rates.
:func:`actuation` turns the held u into the actuator command of a MuJoCo step: with the
motor, the torque one step later (:func:`fuzzyctl.plants.motor.motor_step`); without, the
force u + input disturbance (:func:`fuzzyctl.sim.disturbance.input_value`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core.progress import progress_bar
from fuzzyctl.core.reference import Reference, reference_derivatives
from fuzzyctl.core.taylor import INLINE
from fuzzyctl.laws.kernel import evaluate
from fuzzyctl.plants.motor import motor_step
from fuzzyctl.sim.disturbance import DisturbancePlan, input_value, measurement
from fuzzyctl.sim.trajectory import Trajectory

# Status codes of the compiled loops.
OK, BAD_CONTROL, BAD_STATE, BAD_ADAPTIVE, WARNED, NOT_CALLED, OUTSIDE_MODEL = 0, 1, 2, 3, 4, 5, 6
RUNNING = -1  # a chunk ended before the horizon

# Slots of LoopState.held (FORCE: the analytic plants' dynamics disturbance of the step).
U, TORQUE, TORQUE_NEXT, FORCE = 0, 1, 2, 3
# Classical RK4: the stages' offsets c_s (times t_k + c_s h) and weights (/ 6).
RK4_C = (0.0, 0.5, 0.5, 1.0)
RK4_W = (1.0, 2.0, 2.0, 1.0)


class LoopPlan(NamedTuple):
    """What a closed loop runs for (fixed over the run).

    Attributes:
        h: step (s); steps: samples 0..steps; substeps: steps per control period;
        noise_steps: steps per sample of the measurement noise (for the record);
        control_bound: |u| above this is divergence; state_bound: per-state bound;
        reference: y_m (a sine sum and/or a path through waypoints); disturbances: every
        disturbance of the run, on the input (volts with a motor, else the actuator's
        force or torque), the output and the dynamics
        (:func:`fuzzyctl.sim.disturbance.pack`); motor: [K_m, H, 1 - exp(-h H / M)] or
        empty; control_limit: the law's u is clipped to +-control_limit (an amplifier's
        limit; inf for none), and the clipped u is what is applied and recorded.
    """

    h: float
    steps: int
    substeps: int
    noise_steps: int
    control_bound: float
    state_bound: np.ndarray
    reference: Reference
    disturbances: DisturbancePlan
    motor: np.ndarray
    control_limit: float = np.inf


class LoopState(NamedTuple):
    """What the loop carries from sample to sample (arrays, changed in place)."""

    adaptive: np.ndarray
    adaptive_next: np.ndarray
    rate: np.ndarray
    z: np.ndarray
    seen: np.ndarray
    ref: np.ndarray
    alphas: np.ndarray
    held: np.ndarray  # U, TORQUE, TORQUE_NEXT, FORCE
    offsets: np.ndarray  # what the output disturbances add to each measured state
    x: np.ndarray  # the true state at the sample (work space of the MuJoCo engines)
    warned: np.ndarray  # MuJoCo warning counts before a step (work space)


class StageWork(NamedTuple):
    """The adaptive state inside a classical RK4 step (the law at every stage).

    Attributes:
        rates: (4, p): the adaptive rates a'_s at the four stages.
        adaptive: (p,): the adaptive state a_s = a_k + c_s h a'_{s-1} of the current stage.
    """

    rates: np.ndarray
    adaptive: np.ndarray


def stage_work(n_adapted: int) -> StageWork:
    return StageWork(np.zeros((4, n_adapted)), np.zeros(n_adapted))


class Log(NamedTuple):
    """One row per sample; the Trajectory's arrays."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    y_m: np.ndarray
    u: np.ndarray
    z: np.ndarray
    adaptive: np.ndarray


def loop_state(adaptive0: np.ndarray, order: int, n_ref: int, alphas: np.ndarray,
               torque0: float = 0.0, n_warnings: int = 0) -> LoopState:
    a = np.array(adaptive0, dtype=float)
    return LoopState(a, a.copy(), np.zeros(a.shape[0]), np.full(order, np.nan),
                     np.zeros(order), np.zeros(n_ref), alphas,
                     np.array([np.nan, torque0, torque0, 0.0]), np.zeros(order), np.zeros(order),
                     np.zeros(n_warnings, dtype=np.int32))


def new_log(steps: int, order: int, n_adapted: int) -> Log:
    count = steps + 1
    return Log(np.empty(count), np.empty((count, order)), np.empty(count), np.empty(count),
               np.full(count, np.nan), np.full((count, order), np.nan),
               np.empty((count, n_adapted)))


@njit(**INLINE)
def copy_into(dst, src):
    """dst[:] = src, element by element (a slice assignment may allocate a temporary,
    which the loops compiled without reference counting cannot)."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@njit(**INLINE)
def begin_sample(k, x, plan, st):
    """Measurement and reference at sample k; commits the adaptive state at the start of
    a control period. Returns whether the law runs at this sample."""
    t = k * plan.h
    measurement(plan.disturbances, k, t, st.offsets)
    for i in range(x.shape[0]):
        st.seen[i] = x[i] + st.offsets[i]
    reference_derivatives(plan.reference, t, st.ref)
    due = k % plan.substeps == 0
    if due:
        copy_into(st.adaptive, st.adaptive_next)
    return due


@njit(**INLINE)
def limited(u, plan):
    """u clipped to +-plan.control_limit (a non-finite u is kept: it is a divergence)."""
    if not np.isfinite(u):
        return u
    return min(max(u, -plan.control_limit), plan.control_limit)


@njit(**INLINE)
def end_sample(k, due, u, x, plan, st, log):
    """After the law: the Euler step of the adaptive state over the control period, the
    held u, the record of sample k; returns BAD_CONTROL for a singular or unbounded u."""
    if due:
        period = plan.substeps * plan.h
        for p in range(st.adaptive.shape[0]):
            st.adaptive_next[p] = st.adaptive[p] + period * st.rate[p]
        st.held[U] = limited(u, plan)
    u = st.held[U]
    log.t[k] = k * plan.h
    copy_into(log.x[k], x)
    log.y[k] = st.seen[0]
    log.y_m[k] = st.ref[0]
    log.u[k] = u
    copy_into(log.z[k], st.z)
    copy_into(log.adaptive[k], st.adaptive)
    if not (np.isfinite(u) and abs(u) <= plan.control_bound):
        return BAD_CONTROL
    return OK


@njit(**INLINE)
def control_sample(k, x, law, plan, st, log):
    """Sample k of a compiled law: :func:`begin_sample`, the law, :func:`end_sample`."""
    due = begin_sample(k, x, plan, st)
    u = st.held[U]
    if due:
        u = evaluate(law, k * plan.h, st.seen, st.adaptive, st.ref, st.rate, st.z,
                     st.alphas)
    return end_sample(k, due, u, x, plan, st, log)


@njit(**INLINE)
def stage_begin(t, stage, x, plan, st, work):
    """What the law sees at stage ``stage`` (0..3) of the RK4 step from t = t_k, at the
    stage's state ``x``: x plus the output disturbances drawn at t_k, held over the step
    (``st.seen``), the reference at t + c_s h (``st.ref``) and the adaptive state
    a_s = a_k + c_s h a'_{s-1} (a_k at stage 0; ``work.adaptive``). Returns t + c_s h."""
    c = RK4_C[stage]
    for i in range(x.shape[0]):
        st.seen[i] = x[i] + st.offsets[i]
    reference_derivatives(plan.reference, t + c * plan.h, st.ref)
    for j in range(st.adaptive.shape[0]):
        work.adaptive[j] = st.adaptive[j] + c * plan.h * work.rates[stage - 1, j] if (
            stage > 0) else st.adaptive[j]
    return t + c * plan.h


@njit(**INLINE)
def stage_end(stage, u, plan, st, work):
    """After the law at a stage: its adaptive rates (``st.rate``) kept for the RK4 step;
    returns the limited u (:func:`limited`)."""
    copy_into(work.rates[stage], st.rate)
    return limited(u, plan)


@njit(**INLINE)
def stage_law(t, stage, x, law, plan, st, work):
    """A compiled law at an RK4 stage: :func:`stage_begin`, the law, :func:`stage_end`."""
    now = stage_begin(t, stage, x, plan, st, work)
    u = evaluate(law, now, st.seen, work.adaptive, st.ref, st.rate, st.z, st.alphas)
    return stage_end(stage, u, plan, st, work)


@njit(**INLINE)
def stage_rates_end(plan, st, work):
    """The RK4 step of the adaptive state: a_{k+1} = a_k + h/6 (a'_0 + 2 a'_1 + 2 a'_2 +
    a'_3), into ``st.adaptive_next`` (committed at the next sample)."""
    r = work.rates
    for j in range(st.adaptive.shape[0]):
        st.adaptive_next[j] = st.adaptive[j] + plan.h / 6 * (
            r[0, j] + 2 * r[1, j] + 2 * r[2, j] + r[3, j])


@njit(**INLINE)
def actuation(k, velocity, plan, st):
    """The actuator command for the MuJoCo step from sample k: the motor torque at the
    end of the step (the actuator is ``actearly`` like MuJoCo's dcmotor), or the force
    u + input disturbance at t_k."""
    t = k * plan.h
    drive = st.held[U] + input_value(plan.disturbances, k, t)
    if plan.motor.shape[0] == 0:
        return drive
    st.held[TORQUE_NEXT] = motor_step(plan.motor, st.held[TORQUE], drive, velocity)
    return st.held[TORQUE_NEXT]


@njit(**INLINE)
def after_step(x, plan, st):
    """The state after a step inside its bounds (else BAD_STATE) and the adaptive state
    finite (else BAD_ADAPTIVE)."""
    for i in range(x.shape[0]):
        if not (np.isfinite(x[i]) and abs(x[i]) <= plan.state_bound[i]):
            return BAD_STATE
    for p in range(st.adaptive_next.shape[0]):
        if not np.isfinite(st.adaptive_next[p]):
            return BAD_ADAPTIVE
    return OK


def trajectory(log: Log, count: int, *, success: bool, message: str, meta: dict,
               physics: tuple | None = None) -> Trajectory:
    """The first ``count`` samples of a log as a Trajectory (copies); ``physics``: a
    MuJoCo run's record (qpos, contacts, limits, actuator_force), one row per sample."""
    extra = {} if physics is None else {
        name: np.array(values[:count]) for name, values in physics._asdict().items()}
    return Trajectory(t=log.t[:count].copy(), x=log.x[:count].copy(), y=log.y[:count].copy(),
                      y_m=log.y_m[:count].copy(), u=log.u[:count].copy(),
                      z=log.z[:count].copy(), adaptive=log.adaptive[:count].copy(),
                      success=success, message=message, meta=dict(meta), **extra)


def run_to_end(run, *, desc: str, progress: bool) -> Trajectory:
    """Advance a simulator's run (:class:`fuzzyctl.sim.analytic.AnalyticRun`,
    :class:`fuzzyctl.sim.mujoco.MujocoRun`) to its end about a simulated second at a time
    with a progress bar, else ten at a time (each call of a compiled loop costs ~0.2 ms
    of argument passing with six joints); its :meth:`result`."""
    steps = run.plan.steps
    chunk = max(1, int(round((1.0 if progress else 10.0) / run.plan.h)))
    bar = progress_bar(total=steps, desc=desc, enabled=progress)
    try:
        while True:
            k = run.k
            running = run.advance(k + chunk)
            bar.update(min(run.last + 1, steps) - min(k, steps))
            if not running:
                break
    finally:
        bar.close()
    return run.result()
