"""Analytic closed-loop simulation, compiled: fixed-step RK4 of plant plus adaptive states.

Two modes:

* ``"rk4"``: plant and adaptive states are integrated together by classical RK4 with
  step h; the law is evaluated at every stage (continuous-time controller): at stage s
  (times t_k + c_s h, c = 0, 1/2, 1/2, 1) it sees the stage's state plus the output
  disturbances drawn at t_k (the noise), the reference at the stage's time and the
  adaptive state's own stage a_k + c_s h a'_{s-1}; its u (limited at each stage) drives
  that stage's plant rate, and a_{k+1} = a_k + h/6 (a'_0 + 2 a'_1 + 2 a'_2 + a'_3). The
  logged u, z and y are stage 0's. This is what MuJoCo runs with
  ``simulation.law_at = "stages"`` (:mod:`fuzzyctl.sim.mujoco`).
* ``"zoh"``: a digital controller: every control period the law is evaluated once, u is
  held (zero-order hold) while the plant is integrated by RK4 with step h, and the adaptive
  states advance by one forward-Euler step of the control period (MuJoCo's default,
  ``law_at = "steps"``).

Measurement noise (seeded, Gaussian) is added to x_1 in what the controller sees, one draw
per control sample, held over the RK4 stages; the disturbances of
:mod:`fuzzyctl.sim.disturbance` (``disturbances``) act on the input (u + d at every stage
time), the output (held over the stages) and the dynamics (a generalised force on x_1,
x_2' += Q / I(x), held over the step). A non-finite or out-of-bounds state stops the
run with :class:`DivergenceError`, which carries the partial trajectory.

The loop is compiled (:func:`_simulate`, numba) over the compiled plant
(:func:`fuzzyctl.plants.analytic.dynamics`) and law (:func:`fuzzyctl.laws.kernel.evaluate`),
and its sample step is the one the MuJoCo engines run (:mod:`fuzzyctl.sim.loop`). It runs
in chunks of about a second of simulated time so that progress bars move.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numba
import numpy as np
from numba import njit

from fuzzyctl.core.reference import SineSum, Waypoints
from fuzzyctl.core.taylor import NO_REFCOUNT
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.laws.kernel import PythonLaw, alpha_buffer, evaluate, law_call, runnable
from fuzzyctl.laws.protocol import ControlLaw
from fuzzyctl.plants.analytic import StrictFeedbackPlant, dynamics, inertia
from fuzzyctl.sim import loop
from fuzzyctl.sim.disturbance import generalised_force, input_value, pack
from fuzzyctl.sim.settings import Settings, whole_steps
from fuzzyctl.sim.trajectory import Trajectory


@dataclass(frozen=True, kw_only=True)
class SimulationSettings(Settings):
    """How the analytic simulator integrates a closed loop: :class:`Settings` and

    Attributes:
        step: integration step h (s); the paper uses 0.01.
        mode: "rk4" (law at every stage) or "zoh" (law once per control period; the
            control period applies in this mode). ``law_at`` is MuJoCo's: the analytic
            simulator follows ``mode``.
    """

    step: float = 0.01
    mode: Literal["rk4", "zoh"] = "rk4"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not np.isfinite(self.step) or self.step <= 0:
            raise ConfigError(f"step must be finite and > 0, got {self.step}")
        if self.mode not in ("rk4", "zoh"):
            raise ConfigError(f"mode must be 'rk4' or 'zoh', got {self.mode!r}")
        self.substeps, self.noise_steps  # noqa: B018  (validates both periods)

    @property
    def substeps(self) -> int:
        """Physics steps per control period (1 in rk4 mode)."""
        if self.mode == "rk4" or self.control_period is None:
            return 1
        return whole_steps(self.control_period, self.step, "control_period")

    @property
    def noise_steps(self) -> int:
        """Steps between two noise samples."""
        if self.noise_period is None:
            return self.substeps
        return whole_steps(self.noise_period, self.step, "noise_period")

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.step))


def check_samples(settings: SimulationSettings) -> None:
    """Refuse an analytic run of fewer than two samples (a horizon shorter than one step).

    Raises:
        ConfigError: it is, with what to change."""
    if settings.n_steps < 1:
        raise ConfigError(f"simulation.duration {settings.duration:g} s is shorter than one "
                          f"step ({settings.step:g} s): a run needs at least two samples; "
                          "lengthen it or shorten simulation.step")


def describe_bad_state(x: np.ndarray, adaptive: np.ndarray, bound: np.ndarray,
                       names: tuple[str, ...]) -> str:
    """Which state broke its bound (or went non-finite), by name."""
    for i, value in enumerate(x):
        name = names[i] if i < len(names) else f"x_{i + 1}"
        if not np.isfinite(value) or abs(value) > bound[i]:
            return f"{name} = {value:.4g} left +-{bound[i]:g}"
    return "an adaptive state became non-finite"


def reference_order(law: ControlLaw) -> int:
    """How many reference derivatives to pass: y_m..y_m^(max(n, 2))."""
    return max(law.order, 2)


RK4, ZOH = 0, 1


class RK4Work(NamedTuple):
    """Work space of :func:`_simulate`: the stages' state rates, a stage's state, the
    adaptive state's stages."""

    kx: np.ndarray
    xs: np.ndarray
    stages: loop.StageWork


def _simulate(plant, law, plan, st, log, mode, x, k0, k1, work):
    """Samples k0..k1 - 1 (or to the horizon). Returns (status, k): RUNNING at the end of
    the chunk, OK at the horizon, else the failing sample (rows 0..k recorded).

    One classical RK4 step per sample over the four stages. In "rk4" mode the law runs
    at every stage on the stage's state (:func:`fuzzyctl.sim.loop.stage_begin`: the output
    disturbances held over the step, the reference at the stage's time, the adaptive
    state's own RK4 stage; its first stage is the logged sample) and the adaptive state
    takes the RK4 step; in "zoh" mode the law runs at the first stage of a control period
    and u is held. The law and the plant are each called at one place (numba inlines
    them: one copy each)."""
    n = x.shape[0]
    h = plan.h
    kx, xs, stages = work.kx, work.xs, work.stages
    for k in range(k0, min(k1, plan.steps + 1)):
        t = k * h
        due = loop.begin_sample(k, x, plan, st)
        force = generalised_force(plan.disturbances, k, t)  # held over the step
        for stage in range(4):
            c = loop.RK4_C[stage]
            for i in range(n):
                xs[i] = x[i] + c * h * kx[stage - 1, i] if stage > 0 else x[i]
            u = st.held[loop.U]
            run_law = due if stage == 0 else mode == RK4
            if run_law:  # loop.stage_law, spelled out: the law may be in Python here
                now = loop.stage_begin(t, stage, xs, plan, st, stages)
                u = loop.stage_end(stage, evaluate(law, now, st.seen, stages.adaptive, st.ref,
                                                   st.rate, st.z, st.alphas), plan, st, stages)
            if stage == 0:
                status = loop.end_sample(k, due, u, x, plan, st, log)
                if status != loop.OK:
                    return status, k
                if k == plan.steps:
                    return loop.OK, k
                u = st.held[loop.U]
            dynamics(plant, t + c * h, xs, u + input_value(plan.disturbances, k, t + c * h),
                     kx[stage])
            if force != 0.0:
                kx[stage, 1] += force / inertia(plant, xs)
        for i in range(n):
            x[i] = x[i] + h / 6 * (kx[0, i] + 2 * kx[1, i] + 2 * kx[2, i] + kx[3, i])
        if mode == RK4:
            loop.stage_rates_end(plan, st, stages)
        status = loop.after_step(x, plan, st)
        if status != loop.OK:
            return status, k
    return loop.RUNNING, min(k1, plan.steps + 1) - 1


#: one loop for every law: it reaches the law through its entry (fuzzyctl.laws.abi), whose
#: jets allocate in their own compiled code, so the loop runs without reference counting
_SIMULATE = njit(**NO_REFCOUNT)(_simulate)


class AnalyticRun:
    """One closed loop on an analytic plant, set up and advanced in pieces:
    :func:`simulate` runs it to the horizon, the Gymnasium environment
    (:mod:`fuzzyctl.envs.gym`) one control period at a time.

    A law with a compiled kernel runs in the compiled loop (``meta["engine"]`` =
    "compiled"); a law written in Python runs in the same loop's Python source (its
    compiled pieces called from Python: "python"), as everything does under
    NUMBA_DISABLE_JIT.

    Raises:
        ConfigError: x0 or the law of the wrong order.
    """

    def __init__(self, plant: StrictFeedbackPlant, law: ControlLaw, reference: SineSum,
                 x0: np.ndarray, settings: SimulationSettings, *,
                 adaptive0: np.ndarray | None = None, meta: dict | None = None) -> None:
        n = plant.order
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (n,):
            raise ConfigError(f"x0 must have {n} entries for this plant, got shape {x0.shape}")
        if law.order != n:
            raise ConfigError(
                f"the law is designed for order {law.order}, the plant has order {n}")
        self.kernel = runnable(law)
        compiled = not isinstance(self.kernel, PythonLaw) and not numba.config.DISABLE_JIT
        a0 = law.initial_adaptive_state() if adaptive0 is None else np.asarray(adaptive0,
                                                                               float)
        h, steps = settings.step, settings.n_steps
        substeps = settings.substeps if settings.mode == "zoh" else 1
        noise_steps = settings.noise_steps
        # a writable copy: a read-only array is another numba type (another compilation)
        self.bound = np.array(np.broadcast_to(np.asarray(settings.state_bound, dtype=float),
                                              (n,)))
        disturbances = pack(settings.disturbances, h=float(h), steps=steps,
                            seed=settings.seed, order=n,
                            noise_variance=settings.noise_variance, noise_steps=noise_steps)
        self.plan = loop.LoopPlan(
            h=float(h), steps=steps, substeps=substeps, noise_steps=noise_steps,
            control_bound=float(settings.control_bound), state_bound=self.bound,
            reference=reference.reference_kernel(), disturbances=disturbances,
            motor=np.zeros(0),
            control_limit=settings.limit)
        # a LawCall has its work buffers inside (the loop's alphas: a placeholder)
        self.st = loop.loop_state(a0, n, reference_order(law) + 1,
                                  np.zeros(1) if compiled else alpha_buffer(self.kernel))
        if compiled:
            self.kernel = law_call(self.kernel)
        self.log = loop.new_log(steps, n, a0.shape[0])
        self.x = x0.copy()
        self.mode = RK4 if settings.mode == "rk4" else ZOH
        self.plant, self.plant_kernel = plant, plant.kernel()
        p = a0.shape[0]
        self.work = RK4Work(np.zeros((4, n)), np.zeros(n), loop.stage_work(p))
        self.run = _SIMULATE if compiled else _simulate
        self.meta = dict(meta or {}) | {"engine": "compiled" if compiled else "python"}
        self.k, self.status, self.last = 0, loop.RUNNING, -1

    def advance(self, k1: int) -> bool:
        """Run samples up to k1 (exclusive); False once the run has ended (its horizon
        reached, or a divergence: :meth:`result` says which)."""
        if self.status == loop.RUNNING and k1 > self.k:
            self.status, self.last = self.run(self.plant_kernel, self.kernel, self.plan,
                                              self.st, self.log, self.mode, self.x, self.k,
                                              k1, self.work)
            self.k = self.last + 1
        return self.status == loop.RUNNING

    def measurement(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x as the law measures it, ref = [y_m, y_m', ...], the true x) at the next
        sample k: the loop's own :func:`fuzzyctl.sim.loop.begin_sample`, which the loop runs
        again at k and which changes nothing there."""
        loop.begin_sample(self.k, self.x, self.plan, self.st)
        return self.st.seen.copy(), self.st.ref.copy(), self.x.copy()

    def result(self) -> Trajectory:
        """The trajectory of a finished run (a partial one, not a success, if it is still
        running).

        Raises:
            DivergenceError: the run left its bounds; carries the partial trajectory.
        """
        log, last, h = self.log, self.last, self.plan.h

        def trajectory(count: int, success: bool, message: str) -> Trajectory:
            return loop.trajectory(log, count, success=success, message=message,
                                   meta=self.meta)

        if self.status == loop.OK:
            return trajectory(self.plan.steps + 1, True, "completed")
        if self.status == loop.RUNNING:
            return trajectory(last + 1, False, f"stopped at t = {last * h:.3f} s")
        t = last * h
        if self.status == loop.BAD_CONTROL:
            u = log.u[last]
            message = f"control became singular or unbounded (u = {u:.3g}) at t = {t:.3f} s"
            raise DivergenceError(f"control u = {u:.3g} at t = {t:.3f} s",
                                  trajectory(last + 1, False, message))
        bad = describe_bad_state(self.x, self.st.adaptive_next, self.bound,
                                 self.plant.state_names)
        message = f"{bad} at t = {t + h:.3f} s"
        raise DivergenceError(message, trajectory(last + 1, False, message))


def simulate(
    plant: StrictFeedbackPlant,
    law: ControlLaw,
    reference: SineSum | Waypoints,
    x0: np.ndarray,
    settings: SimulationSettings,
    *,
    adaptive0: np.ndarray | None = None,
    progress: bool = False,
    meta: dict | None = None,
) -> Trajectory:
    """Simulate ``law`` on ``plant`` tracking ``reference`` from ``x0``: compiled for a law
    with a kernel (the built-in laws, :class:`fuzzyctl.laws.kernel.CompiledLaw`), in
    Python for a law without (:class:`AnalyticRun`; ``meta["engine"]`` says which).

    Raises:
        ConfigError: x0 or the law of the wrong order, a horizon shorter than one step.
        DivergenceError: the run left its bounds; carries the partial trajectory.
    """
    check_samples(settings)
    run = AnalyticRun(plant, law, reference, x0, settings, adaptive0=adaptive0, meta=meta)
    return loop.run_to_end(run, desc="simulate", progress=progress)
