"""The integration step of the paper reproduction, chosen in the open, and checked.

The paper prints 0.01 s. With its gains and the seeded output noise some runs diverge
there (the tanh term's gain (thetahat phi)^2 / lambda grows until RK4 at 0.01 s is
unstable). :func:`choose_step` runs the printed step first and, only if that diverges,
successively smaller steps, holding each noise sample for the printed step
(``simulation.noise_period``) so the noise process stays the paper's. Every attempt is
returned and written to the table: which step was used, and why. :func:`check_resolution`
repeats the chosen run at the next smaller step: bounded is not resolved.

Every rollout goes through the runner (:func:`fuzzyctl.runner.rollout`), on the analytic
simulator.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.errors import ConfigError
from fuzzyctl.runner import rollout
from fuzzyctl.sim.analytic import SimulationSettings
from fuzzyctl.sim.trajectory import Trajectory

STEP_CANDIDATES = (0.01, 0.005, 0.002, 0.001)

# --------------------------------------------------------------------------- step choice


@dataclass(frozen=True)
class Attempt:
    """One rollout tried by :func:`choose_step`.

    Attributes:
        step: integration step (s).
        noise_period: noise sample hold (s), the printed step.
        success: the rollout reached the horizon.
        message: the simulator's message ("completed" or why it stopped).
        t_reached: last simulated time (s).
        wall_time: seconds of computation.
        warnings: distinct floating-point warnings raised during the run (e.g. overflow
            just before a divergence), and ``n_warnings`` how many in all.
    """

    step: float
    noise_period: float | None
    success: bool
    message: str
    t_reached: float
    wall_time: float
    warnings: tuple[str, ...] = ()
    n_warnings: int = 0

    def describe(self) -> str:
        if self.success:
            return f"{self.step:g} s: bounded to t = {self.t_reached:g} s"
        return f"{self.step:g} s: {self.message}"

    def to_data(self) -> dict:
        data = dataclasses.asdict(self)
        data["warnings"] = list(self.warnings)
        return data


class StepChoice(NamedTuple):
    """What :func:`choose_step` returns; unpacks as ``(step, trajectory, tried)``.

    ``step`` is the largest step whose rollout stayed bounded; when none did, the step of
    the rollout that got furthest, and ``trajectory.success`` is False.
    """

    step: float
    trajectory: Trajectory
    tried: tuple[Attempt, ...]

    @property
    def bounded(self) -> bool:
        return bool(self.trajectory.success)

    @property
    def diverged_steps(self) -> list[float]:
        return [a.step for a in self.tried if not a.success]

    @property
    def reason(self) -> str:
        """One sentence for the table: which step, and why."""
        if not self.tried[0].success:
            prefix = "printed step diverged; " if self.bounded else "every step diverged; "
        else:
            prefix = "printed step bounded; "
        return prefix + "; ".join(a.describe() for a in self.tried)


def step_ladder(printed: float, candidates: Iterable[float]) -> list[float]:
    """The printed step, then every smaller candidate, largest first."""
    smaller = sorted({float(c) for c in candidates if c < printed * (1 - 1e-9)}, reverse=True)
    return [float(printed), *smaller]


def run_once(
    config: ExperimentConfig,
    controller: str,
    settings: SimulationSettings,
    *,
    progress: bool = False,
    meta: Mapping | None = None,
) -> tuple[Trajectory, Attempt]:
    """One rollout of ``controller`` on ``config``'s analytic plant with ``settings``
    (the config's ``[simulation]`` replaced), through :func:`fuzzyctl.runner.rollout`.

    A divergence is not an error here: the partial trajectory comes back with
    ``success=False`` and the :class:`Attempt` records where and why it stopped.
    """
    meta = {
        "experiment": config.name,
        "controller": controller,
        "step": settings.step,
        "noise_period": settings.noise_period,
        "noise_seed": settings.seed,
        "duration": settings.duration,
        **(meta or {}),
    }
    if controller == "iafc" and config.iafc is not None:
        meta |= {"iafc_seed": config.iafc.seed, "iafc_projection": config.iafc.projection}
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        traj = rollout(dataclasses.replace(config, simulation=settings), backend="analytic",
                       controller=controller, progress=progress)
    traj.meta = {**traj.meta, **meta}
    seen = tuple(dict.fromkeys(str(w.message) for w in caught if w.category is RuntimeWarning))
    attempt = Attempt(
        step=settings.step,
        noise_period=settings.noise_period,
        success=bool(traj.success),
        message=traj.message,
        t_reached=float(traj.t[-1]) if len(traj.t) else 0.0,
        wall_time=time.perf_counter() - start,
        warnings=seen,
        n_warnings=len(caught),
    )
    return traj, attempt


def choose_step(
    config: ExperimentConfig,
    candidates: Sequence[float] = STEP_CANDIDATES,
    *,
    controller: str | None = None,
    progress: bool = False,
) -> StepChoice:
    """Run at the printed step; if that diverges, at each smaller candidate in turn.

    The printed step is ``config.paper.step`` (else ``config.simulation.step``). Every
    attempt holds a noise sample for ``noise_period`` = the printed step (or the config's
    own ``noise_period``), so the noise sequence is the same at every step. Stops at the
    first bounded rollout.

    Returns:
        ``StepChoice(step, trajectory, tried)``: the largest bounded step and its
        trajectory, and every :class:`Attempt` in order. If no step is bounded, the
        furthest-reaching attempt (``trajectory.success`` is False).

    Raises:
        ConfigError: no candidate could be run (each was refused by
            :class:`SimulationSettings`, e.g. not dividing the noise period).
    """
    controller = controller or config.controller
    base = config.simulation
    printed = config.printed_step
    noise_period = base.noise_period if base.noise_period is not None else printed
    tried: list[Attempt] = []
    best: tuple[float, float, Trajectory] | None = None  # (t_reached, -step, trajectory)
    for step in step_ladder(printed, candidates):
        try:
            settings = dataclasses.replace(base, step=step, noise_period=noise_period)
        except ConfigError as exc:
            tried.append(Attempt(step, noise_period, False, f"skipped: {exc}", 0.0, 0.0))
            continue
        traj, attempt = run_once(config, controller, settings, progress=progress,
                                 meta={"printed_step": printed})
        tried.append(attempt)
        if attempt.success:
            return StepChoice(step, traj, tuple(tried))
        if best is None or (attempt.t_reached, -step) > best[:2]:
            best = (attempt.t_reached, -step, traj)
    if best is None:
        raise ConfigError(
            f"{config.name}: no step of {list(candidates)} could be run: "
            + "; ".join(a.message for a in tried)
        )
    return StepChoice(-best[1], best[2], tuple(tried))


#: A bounded step counts as resolved when the next smaller candidate changes the IAE by at
#: most IAE_TOLERANCE and the final adaptive estimates by at most ADAPTIVE_TOLERANCE.
IAE_TOLERANCE = 0.05
ADAPTIVE_TOLERANCE = 0.10


@dataclass(frozen=True)
class ResolutionCheck:
    """The chosen step's rollout repeated at the next smaller candidate step.

    Bounded is not resolved: close to RK4's stability limit a rollout can stay bounded
    while its control chatters and its estimates drift far from the small-step solution
    (the high-gain tanh term acts like a switching term, so the chattering, and the |z_i|
    that feeds thetahat_i', scale with the step). Changes are relative to the smaller step.

    Attributes:
        step: the smaller step (s).
        success: that rollout reached the horizon too.
        message: its simulator message.
        iae_change: |IAE(chosen) - IAE(smaller)| / IAE(smaller).
        max_control_change: the same for max |u|.
        adaptive_change: ||a(T; chosen) - a(T; smaller)|| / ||a(T; smaller)|| for the final
            adaptive state (None for a law without one).
        wall_time: seconds of computation.
    """

    step: float
    success: bool
    message: str
    iae_change: float | None
    max_control_change: float | None
    adaptive_change: float | None
    wall_time: float

    @property
    def resolved(self) -> bool:
        if not self.success or self.iae_change is None or self.iae_change > IAE_TOLERANCE:
            return False
        return self.adaptive_change is None or self.adaptive_change <= ADAPTIVE_TOLERANCE

    def _changes(self, space: str = "") -> str:
        parts = [f"IAE {100 * self.iae_change:.1f}{space}%"]
        if self.adaptive_change is not None:
            parts.append(f"final estimates {100 * self.adaptive_change:.0f}{space}%")
        parts.append(f"max |u| {100 * self.max_control_change:.0f}{space}%")
        return ", ".join(parts)

    def describe(self) -> str:
        verdict = "resolved" if self.resolved else "NOT resolved"
        if not self.success:
            return f"at {self.step:g} s: {self.message} ({verdict})"
        return f"vs {self.step:g} s: {self._changes()} ({verdict})"

    def plain(self) -> str:
        """:meth:`describe` for a figure title: what the rerun at a smaller step changed."""
        if not self.success:
            return f"rerun at {self.step:g} s: {self.message}"
        verdict = "small enough" if self.resolved else "NOT small enough"
        return f"rerun at {self.step:g} s changes {self._changes(' ')}: the step is {verdict}"

    def to_data(self) -> dict:
        return dataclasses.asdict(self) | {"resolved": self.resolved}


def _relative(value: float, reference: float) -> float:
    return abs(value - reference) / max(abs(reference), 1e-12)


def check_resolution(
    config: ExperimentConfig,
    choice: StepChoice,
    candidates: Sequence[float] = STEP_CANDIDATES,
    *,
    controller: str | None = None,
    progress: bool = False,
) -> ResolutionCheck | None:
    """Re-run ``choice`` at the next candidate below its step and compare.

    None when the choice is not bounded or no smaller candidate exists.
    """
    smaller = step_ladder(choice.step, candidates)[1:]
    if not choice.bounded or not smaller:
        return None
    controller = controller or config.controller
    ref_traj = choice.trajectory
    settings = dataclasses.replace(config.simulation, step=smaller[0],
                                   noise_period=ref_traj.meta.get("noise_period"))
    traj, attempt = run_once(config, controller, settings, progress=progress,
                             meta={"purpose": "resolution check"})
    if not attempt.success:
        return ResolutionCheck(smaller[0], False, attempt.message, None, None, None,
                               attempt.wall_time)
    grid = config.printed_step
    mine = compute_metrics(ref_traj, sample_period=grid)
    theirs = compute_metrics(traj, sample_period=grid)
    adaptive = None
    if traj.adaptive.shape[1]:
        adaptive = float(np.linalg.norm(ref_traj.adaptive[-1] - traj.adaptive[-1])
                         / max(np.linalg.norm(traj.adaptive[-1]), 1e-12))
    return ResolutionCheck(
        step=smaller[0], success=True, message=attempt.message,
        iae_change=_relative(mine["iae"], theirs["iae"]),
        max_control_change=_relative(mine["max_control"], theirs["max_control"]),
        adaptive_change=adaptive, wall_time=attempt.wall_time,
    )


@dataclass
class RunResult:
    """One (experiment, controller) run of :func:`reproduce_paper`."""

    config: ExperimentConfig
    controller: str
    choice: StepChoice
    file: str
    check: ResolutionCheck | None = None

