"""The compiled engine: every joint's tables and one numba loop over the physics steps
that calls MuJoCo's C ``mj_step`` (:mod:`fuzzyctl.sim.mujoco.native`) with no Python per
step."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core.reference import SineSum
from fuzzyctl.core.taylor import JIT, NO_REFCOUNT
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws import abi
from fuzzyctl.laws.abi import LawCall
from fuzzyctl.sim import loop
from fuzzyctl.sim.disturbance import apply_wrenches, pack
from fuzzyctl.sim.mujoco.native import _mj_forward, _mj_step
from fuzzyctl.sim.mujoco.physics import _outside_kernel, _record_kernel
from fuzzyctl.sim.mujoco.stages import (
    _SAMPLE,
    _UD_ARMED,
    _UD_ENTRY,
    _UD_ENTRY_VALUE,
    _UD_HEADER,
    _UD_STAGE,
    MOTOR_STAGES,
    NO_STAGES,
    StageCall,
    _law_stage_entry,
    _state,
    arm_kernel,
    stages_end_kernel,
)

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
    """Joint j's sample step at physics step k
    (:func:`fuzzyctl.sim.mujoco.stages._sample_step`) on its rows."""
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


def clear_entry(userdata: np.ndarray) -> None:
    """Forget the entry of a finished call of the compiled loop (law_at = "stages"): its
    address was valid only while that call ran."""
    if userdata.shape[0] >= _UD_HEADER:
        slots = userdata.view(np.int64)
        slots[-_UD_ENTRY] = slots[-_UD_ENTRY_VALUE] = 0
