"""Closed-loop rollouts on MuJoCo, with the control law running inside ``mjcb_control``.

The same pure law as the analytic simulator (:mod:`fuzzyctl.simulate`), evaluated by
MuJoCo's control callback (installed through :func:`fuzzyctl.callback.control_callback`).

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
* records sample k (t, x, y, y_m, u, z, adaptive) into the Trajectory;
* with a motor: advances the torque once by the exact :meth:`DCMotor.step` (voltage
  u + input_disturbance(t_k) and the joint velocity held over the step) and applies the
  END-of-step torque during the step, like MuJoCo's own ``actearly`` dcmotor.

Every other call (RK4 stages, any extra ``mj_forward`` between steps, e.g. for rendering)
finds the loop disarmed and only re-applies the held command: the law's held u plus the
input disturbance evaluated at that call's time (t_k + the stage offset: the disturbance
is a known signal of time, as the analytic simulator's D(t)), or the held motor torque.
So the law, the adaptive state and the motor advance exactly once per physics step (the
law once per control period) under Euler, RK4, implicit and implicitfast alike.

Calls of the callback for another MjModel / MjData (a different model stepped inside the
run) are handed to the callback that was installed before the rollout, if any.

Equivalence with :func:`fuzzyctl.simulate.simulate` in mode "zoh" with the same step: with
ctrl held, MuJoCo's RK4 integrates the same ODE as the analytic RK4, so plants without a
motor agree to round-off (tests/test_mujoco_rollout.py measures it). The motor layer is
exact for q' held over a step where the analytic simulator integrates tau with q' free:
an O(h) gap, measured there too.

A non-finite or out-of-bounds state, a non-finite adaptive state, a control that is not
finite or exceeds ``simulation.control_bound``, or a MuJoCo warning (``data.warning``:
e.g. ``mjWARN_BADQACC``, after which MuJoCo silently resets the state) stops the run with
:class:`DivergenceError` carrying the samples so far (its last state finite). An exception
raised by the law propagates out as it is; the previous callback is restored either way.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np

from fuzzyctl.callback import control_callback
from fuzzyctl.control import ControlLaw, LawOutput
from fuzzyctl.errors import ConfigError, DivergenceError, FuzzyctlError
from fuzzyctl.experiment import ExperimentConfig
from fuzzyctl.mujoco_plant import MujocoPlant
from fuzzyctl.progress import progress_bar
from fuzzyctl.reference import SineSum
from fuzzyctl.simulate import measure, reference_order, whole_steps
from fuzzyctl.trajectory import Trajectory

StepObserver = Callable[[mujoco.MjModel, mujoco.MjData, int], None]


class _ControlDiverged(Exception):
    """Raised inside the callback for a singular control; the loop turns it into a
    DivergenceError (the callback cannot build the partial trajectory's message context)."""


class CallbackNotCalledError(FuzzyctlError, RuntimeError):
    """mj_step ran without calling the rollout's control callback: something replaced
    ``mjcb_control`` during the run (only :func:`fuzzyctl.callback.control_callback` may)."""


class _ClosedLoop:
    """Controller, adaptive state, motor state and the log, driven by the callback."""

    def __init__(
        self,
        plant: MujocoPlant,
        data: mujoco.MjData,
        law: ControlLaw,
        reference: SineSum,
        disturbance: SineSum,
        *,
        steps: int,
        substeps: int,
        noise_steps: int,
        noise_std: float,
        seed: int,
        control_bound: float,
        x0: np.ndarray,
    ) -> None:
        self.plant, self.model, self.data = plant, plant.model, data
        self.law, self.reference, self.disturbance = law, reference, disturbance
        self.h = plant.timestep
        self.steps, self.m, self.noise_steps = steps, substeps, noise_steps
        self.noise_std, self.rng = noise_std, np.random.default_rng(seed)
        self.control_bound = control_bound
        self.order = reference_order(law)
        self.previous: Callable | None = None  # the callback installed before ours

        n = plant.order
        self.adaptive = np.array(law.initial_adaptive_state(), dtype=float)
        self.adaptive_next = self.adaptive
        self.torque = self.torque_next = float(x0[2]) if plant.motor is not None else 0.0
        self.noise = 0.0
        self.out: LawOutput | None = None
        self.armed: int | None = None
        self.step_t = self.step_time = 0.0  # t_k and data.time at the step's first call
        self.applied = False

        count, p = steps + 1, self.adaptive.shape[0]
        self.t = np.empty(count)
        self.x = np.empty((count, n))
        self.y = np.empty(count)
        self.y_m = np.empty(count)
        self.u = np.full(count, np.nan)
        self.z = np.full((count, n), np.nan)
        self.a = np.empty((count, p))
        self.qpos = np.empty((count, plant.model.nq))  # every joint, for rendering

    # ------------------------------------------------------------------ the callback

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if model is not self.model or data is not self.data:
            if self.previous is not None:
                self.previous(model, data)
            return
        if self.armed is None:
            self._reapply(data)
            return
        k, self.armed = self.armed, None
        self._start_step(k, data)

    def _reapply(self, data: mujoco.MjData) -> None:
        if not self.applied:
            return
        if self.plant.motor is not None:
            self.plant.apply(data, self.torque_next)
        else:
            t = self.step_t + (data.time - self.step_time)
            self.plant.apply(data, self.out.u + float(self.disturbance(t)))

    def _start_step(self, k: int, data: mujoco.MjData) -> None:
        t = k * self.h
        self.step_t, self.step_time = t, data.time
        self.torque = self.torque_next  # the motor advanced once, in the previous step
        if k % self.noise_steps == 0:
            self.noise = self.rng.normal(0.0, self.noise_std) if self.noise_std > 0 else 0.0
        x = self.plant.state(data, self.torque)
        seen = measure(x, self.noise)
        ref = self.reference.derivatives(t, self.order)
        if k % self.m == 0:
            self.adaptive = self.adaptive_next
            self.out = self.law(t, seen, self.adaptive, ref)
            rate = np.asarray(self.out.adaptive_rate, dtype=float)
            self.adaptive_next = self.adaptive + (self.m * self.h) * rate
        u = float(self.out.u)
        self.t[k], self.x[k], self.y[k] = t, x, seen[0]
        self.y_m[k] = ref[0]
        self.u[k], self.z[k], self.a[k] = u, self.out.z, self.adaptive
        self.qpos[k] = data.qpos
        if not (np.isfinite(u) and abs(u) <= self.control_bound):
            raise _ControlDiverged(
                f"control became singular or unbounded (u = {u:.3g}, bound "
                f"{self.control_bound:g}) at t = {t:.3f} s"
            )
        if k == self.steps:
            return  # the last sample: recorded, nothing more to actuate
        if self.plant.motor is not None:
            voltage = u + float(self.disturbance(t))
            self.torque_next = self.plant.motor_step(data, torque=self.torque, voltage=voltage)
        self.applied = True
        self._reapply(data)

    # ------------------------------------------------------------------ results

    def state_after_step(self) -> np.ndarray:
        return self.plant.state(self.data, self.torque_next)

    def trajectory(self, count: int, *, success: bool, message: str, meta: dict) -> Trajectory:
        return Trajectory(
            t=self.t[:count].copy(), x=self.x[:count].copy(), y=self.y[:count].copy(),
            y_m=self.y_m[:count].copy(), u=self.u[:count].copy(), z=self.z[:count].copy(),
            adaptive=self.a[:count].copy(), success=success, message=message, meta=dict(meta),
            qpos=self.qpos[:count].copy(),
        )


def _warning_counts(data: mujoco.MjData) -> list[int]:
    return [int(data.warning[i].number) for i in range(len(data.warning))]


def _new_warnings(before: list[int], data: mujoco.MjData) -> list[str]:
    return [
        mujoco.mjtWarning(i).name
        for i, count in enumerate(_warning_counts(data))
        if count > before[i]
    ]


class RolloutPlan(NamedTuple):
    """The step counts of one MuJoCo rollout, shared by the callback and compiled paths."""

    h: float  # physics step (s)
    steps: int  # physics steps in the horizon
    substeps: int  # physics steps per control period
    noise_steps: int  # physics steps per noise sample
    seed: int
    x0: np.ndarray
    bound: np.ndarray  # per-state divergence bound


def plan_rollout(config: ExperimentConfig, plant: MujocoPlant, law: ControlLaw, *,
                 duration: float | None, seed: int | None) -> RolloutPlan:
    """Check the law fits the plant and turn the config's periods into whole step counts.

    Raises:
        ConfigError: a law of the wrong order, a bad duration, or a control or noise period
            that is not a whole number of physics steps.
    """
    mj = config.mujoco
    if law.order != plant.order:
        raise ConfigError(
            f"the law is designed for order {law.order}, the MuJoCo plant has order "
            f"{plant.order} ({'with' if mj.motor else 'without'} mujoco.motor)"
        )
    h = plant.timestep
    horizon = config.simulation.duration if duration is None else float(duration)
    if not (np.isfinite(horizon) and horizon > 0):
        raise ConfigError(f"duration must be finite and > 0 (s), got {horizon}")
    substeps = 1 if mj.control_period is None else whole_steps(
        mj.control_period, h, "mujoco.control_period")
    sim = config.simulation
    noise_steps = substeps if sim.noise_period is None else whole_steps(
        sim.noise_period, h, "simulation.noise_period")
    return RolloutPlan(
        h=h, steps=int(round(horizon / h)), substeps=substeps, noise_steps=noise_steps,
        seed=sim.seed if seed is None else int(seed), x0=np.asarray(config.x0, dtype=float),
        bound=np.broadcast_to(np.asarray(mj.state_bound, dtype=float), (plant.order,)),
    )


def rollout_meta(config: ExperimentConfig, law: ControlLaw, h: float, steps: int,
                 substeps: int, noise_steps: int, seed: int) -> dict:
    """The trajectory metadata of a MuJoCo rollout (both engines)."""
    mj, sim = config.mujoco, config.simulation
    return {
        "backend": "mujoco", "experiment": config.name, "law": type(law).__name__,
        "model": mj.model, "joint": mj.joint, "actuator": mj.actuator, "timestep": h,
        "integrator": mj.integrator, "control_period": substeps * h,
        "motor": mj.motor is not None, "noise_variance": sim.noise_variance,
        "noise_period": noise_steps * h, "seed": seed, "duration": steps * h,
    }


def rollout_mujoco(
    config: ExperimentConfig,
    law: ControlLaw,
    *,
    duration: float | None = None,
    seed: int | None = None,
    progress: bool = False,
    model: mujoco.MjModel | None = None,
    on_step: StepObserver | None = None,
) -> Trajectory:
    """Run ``law`` on the experiment's MuJoCo model (``config.mujoco``) from ``config.x0``.

    Args:
        config: the experiment; its ``[mujoco]`` table gives model, names, step h,
            integrator, control period, motor, input disturbance and state bound; its
            ``[simulation]`` table the noise (variance, period, seed) and control bound.
            ``mujoco.input_disturbance`` adds to u: to the actuator's force without a
            motor, to the armature voltage with one (the torque is the motor's state).
        law: a pure control law (:class:`fuzzyctl.control.ControlLaw`) of the plant's order.
        duration: horizon (s); default ``config.simulation.duration``.
        seed: noise seed; default ``config.simulation.seed``.
        progress: show a progress bar on a terminal.
        model: a compiled MjModel to use instead of loading ``config.mujoco.model`` (e.g. a
            variant built with :func:`fuzzyctl.models.load_spec`); it is copied, and the copy
            gets the config's step and integrator.
        on_step: called as ``on_step(model, data, k)`` after each physics step k -> k + 1,
            with the control callback still installed: ``mj_forward`` there is fine (it
            re-applies the held command); compile models only inside
            ``control_callback(None)``.

    Returns:
        One sample per physics step, t_k = k h for k = 0..round(duration / h); ``u`` is the
        law's (held) output, without the input disturbance; meta["backend"] = "mujoco".

    Raises:
        ConfigError: no ``[mujoco]`` table, a period that is not a whole number of physics
            steps, an x0 or law of the wrong order.
        ModelError: unknown model, joint or actuator, or ones that do not fit together.
        DivergenceError: the run left its bounds (see the module docstring); carries the
            partial trajectory.
        CallbackNotCalledError: something replaced the control callback during the run.
    """
    mj = config.mujoco
    if mj is None:
        raise ConfigError(
            f"experiment {config.name!r} has no [mujoco] table (model, joint, actuator); add "
            "one to run it on MuJoCo"
        )
    plant = MujocoPlant.from_config(mj, model)  # compiles here, before any callback of ours
    h, steps, substeps, noise_steps, seed, x0, bound = plan_rollout(
        config, plant, law, duration=duration, seed=seed)
    sim = config.simulation

    data = mujoco.MjData(plant.model)
    plant.set_state(data, x0)  # its mj_forward runs with no callback installed
    loop = _ClosedLoop(
        plant, data, law, config.reference, mj.input_disturbance,
        steps=steps, substeps=substeps, noise_steps=noise_steps,
        noise_std=float(np.sqrt(sim.noise_variance)), seed=seed,
        control_bound=sim.control_bound, x0=x0,
    )
    meta = rollout_meta(config, law, h, steps, substeps, noise_steps, seed)

    def diverged(count: int, message: str) -> DivergenceError:
        return DivergenceError(
            message, loop.trajectory(count, success=False, message=message, meta=meta)
        )

    bar = progress_bar(total=steps, desc="mujoco", enabled=progress)
    try:
        with control_callback(loop) as previous:
            loop.previous = previous
            for k in range(steps + 1):
                warnings = _warning_counts(data)
                loop.armed = k
                try:
                    if k < steps:
                        mujoco.mj_step(plant.model, data)
                    else:
                        mujoco.mj_forward(plant.model, data)  # records the last sample
                except _ControlDiverged as error:
                    raise diverged(k + 1, str(error)) from None
                if loop.armed is not None:
                    loop.armed = None
                    raise CallbackNotCalledError(
                        f"MuJoCo did not call the rollout's control callback at step {k}: "
                        "mjcb_control was replaced during the run (use "
                        "fuzzyctl.callback.control_callback, which restores it)"
                    )
                if k == steps:
                    break
                t_next = (k + 1) * h
                new = _new_warnings(warnings, data)
                if new:
                    raise diverged(k + 1, (
                        f"MuJoCo warned {', '.join(new)} during the step to t = {t_next:.3f} s "
                        "(the simulation is unstable; MuJoCo resets the state after a bad "
                        "qacc)"))
                x = loop.state_after_step()
                if not (np.all(np.isfinite(x)) and np.all(np.abs(x) <= bound)):
                    raise diverged(k + 1, (
                        f"state {np.array2string(x, precision=3)} left |x| <= {bound} at "
                        f"t = {t_next:.3f} s"))
                if not np.all(np.isfinite(loop.adaptive_next)):
                    raise diverged(k + 1, f"adaptive state became non-finite at t = {t_next:.3f} s")
                if on_step is not None:
                    on_step(plant.model, data, k)
                bar.update(1)
    finally:
        bar.close()
    return loop.trajectory(steps + 1, success=True, message="completed", meta=meta)
