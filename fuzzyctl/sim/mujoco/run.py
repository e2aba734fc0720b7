"""One closed loop on MuJoCo, set up and run: :class:`MujocoRun`, :func:`simulate_mujoco`.

A non-finite or out-of-bounds state, a non-finite adaptive state, a control that is not
finite or exceeds ``simulation.control_bound``, or a MuJoCo warning (``data.warning``:
e.g. ``mjWARN_BADQACC``, after which MuJoCo silently resets the state) stops the run with
:class:`DivergenceError` carrying the samples so far (its last state finite). An exception
raised by the law propagates out as it is; the previous callback is restored either way.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import nullcontext

import mujoco
import numba
import numpy as np

from fuzzyctl.core.reference import SineSum, Waypoints
from fuzzyctl.errors import ConfigError, DivergenceError, FuzzyctlError
from fuzzyctl.laws.decentralised import DecentralisedAFBC
from fuzzyctl.laws.kernel import alpha_buffer, law_call, require_kernel
from fuzzyctl.laws.protocol import ControlLaw
from fuzzyctl.plants.mujoco.bounds import bound_arrays
from fuzzyctl.plants.mujoco.callback import control_callback, shared_callback
from fuzzyctl.plants.mujoco.plant import JointsPlant, MujocoPlant
from fuzzyctl.sim import loop
from fuzzyctl.sim.analytic import reference_order
from fuzzyctl.sim.disturbance import DYNAMICS, ENTRY, input_terms
from fuzzyctl.sim.mujoco.callback_engine import _ClosedLoop, _ControlDiverged
from fuzzyctl.sim.mujoco.compiled import _COMPILED, clear_entry, joint_tables
from fuzzyctl.sim.mujoco.native import CompiledEngineUnavailableError, _ensure_native, _native
from fuzzyctl.sim.mujoco.physics import (
    _counts_view,
    _new_warnings,
    _outside,
    _outside_message,
    _physics_log,
    _record,
    _warning_counts,
)
from fuzzyctl.sim.mujoco.plan import (
    Joints,
    MujocoSettings,
    _joint_bounds,
    _joint_parts,
    _joints_meta,
    _plan,
)
from fuzzyctl.sim.mujoco.stages import (
    _MODE_NAMES,
    _UD_STAGE,
    MOTOR_STAGES,
    NO_STAGES,
    _begin,
    _stage_rates_end,
    _stages_end,
    _wrenches,
    context_size,
    stage_mode,
    write_context,
)
from fuzzyctl.sim.settings import check_law_at
from fuzzyctl.sim.trajectory import Trajectory

StepObserver = Callable[[mujoco.MjModel, mujoco.MjData, int], None]


class CallbackNotCalledError(FuzzyctlError, RuntimeError):
    """mj_step ran without calling the rollout's control callback: something replaced
    ``mjcb_control`` during the run (only
    :func:`fuzzyctl.plants.mujoco.callback.control_callback` may)."""


ENGINES = ("compiled", "callback")
_CONFIG_INTEGRATOR = {"EULER": "Euler", "IMPLICIT": "implicit", "IMPLICITFAST": "implicitfast"}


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
            compiled engine needs for a staged disturbance:
            :func:`fuzzyctl.sim.mujoco.stages.userdata_needed`). A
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
        engine: "compiled", "callback" (:mod:`fuzzyctl.sim.mujoco`: the same numbers), or None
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


def _stacked(logs: tuple[loop.Log, ...]) -> loop.Log:
    """The joints' logs side by side (one column per joint of y, y_m, u)."""
    return loop.Log(
        logs[0].t, np.hstack([lg.x for lg in logs]),
        np.column_stack([lg.y for lg in logs]), np.column_stack([lg.y_m for lg in logs]),
        np.column_stack([lg.u for lg in logs]), np.hstack([lg.z for lg in logs]),
        np.hstack([lg.adaptive for lg in logs]))
