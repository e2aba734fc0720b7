"""How a closed loop runs: the settings both simulators share, and each one's own.

:class:`Settings` holds what every run has (horizon, control and noise periods, seed,
bounds, limit, disturbances, where the law runs) and checks it; the analytic simulator's
:class:`fuzzyctl.sim.analytic.SimulationSettings` adds its step and mode, MuJoCo's
:class:`fuzzyctl.sim.mujoco.MujocoSettings` its legacy input sine and joint bounds (the
step and the integrator are the model's). Keyword arguments only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from fuzzyctl.errors import ConfigError
from fuzzyctl.sim.disturbance import Disturbance

#: Where the MuJoCo engines evaluate the law (``simulation.law_at``).
LAW_AT = ("steps", "stages")


def check_law_at(law_at: str, integrator: str | None = None) -> None:
    """A ConfigError unless ``law_at`` is one of :data:`LAW_AT` and, for "stages", the
    MuJoCo ``integrator`` (when given) is RK4, the one integrator with stages."""
    if law_at not in LAW_AT:
        raise ConfigError(f"simulation.law_at must be one of {', '.join(map(repr, LAW_AT))}, "
                          f"got {law_at!r}")
    if law_at == "stages" and integrator is not None and integrator != "RK4":
        raise ConfigError(
            f"simulation.law_at = 'stages' evaluates the law at RK4's four stages: it needs "
            f"mujoco.integrator = 'RK4', got {integrator!r} (accepted with 'stages': RK4; "
            "law_at = 'steps' runs with Euler, RK4, implicit and implicitfast)")


def whole_steps(period: float, step: float, name: str) -> int:
    """period / step as an integer >= 1, or a ConfigError saying why it is not one."""
    ratio = period / step
    m = int(round(ratio))
    if m < 1 or abs(ratio - m) > 1e-9 * max(1.0, ratio):
        raise ConfigError(
            f"{name} {period} must be a whole multiple (>= 1) of the step {step} "
            f"(ratio {ratio:.6g})"
        )
    return m


@dataclass(frozen=True, kw_only=True)
class Settings:
    """What every closed loop has, on either simulator.

    Attributes:
        duration: horizon (s).
        control_period: the law runs every this many seconds (a whole number of steps; u
            is held in between); None = every step.
        noise_variance: variance of the Gaussian noise on the measured output (rad^2).
        noise_period: a new noise sample every this many seconds (a whole multiple of the
            step); None = one sample per control sample.
        seed: seed of the noise generator (and of the disturbances' draws).
        state_bound: |x_i| above this counts as divergence: one number for every state,
            or one per state (Ex. 1: the pole past horizontal, |x_1| > pi/2, has fallen).
        control_bound: |u| above this counts as divergence (a singular control).
        control_limit: the law's u is clipped to +-this (an amplifier's voltage or force
            limit) before it reaches the plant, at every evaluation; None = no limit.
        disturbances: on the input, the output and the dynamics, each a table
            (:class:`fuzzyctl.sim.disturbance.Disturbance`).
        law_at: where the MuJoCo engines evaluate the law (:data:`LAW_AT`): "steps" (once
            per control period, u held, Euler adaptation: a sampled-data controller) or
            "stages" (at each of RK4's four stages, the adaptive and motor states
            integrated with RK4's weights: the continuous-time controller, RK4 only).

    Raises:
        ConfigError: a value out of its range, saying which.
    """

    duration: float
    control_period: float | None = None
    noise_variance: float = 0.0
    noise_period: float | None = None
    seed: int = 0
    state_bound: float | tuple[float, ...] = 1e3
    control_bound: float = 1e8
    control_limit: float | None = None
    disturbances: tuple[Disturbance, ...] = ()
    law_at: Literal["steps", "stages"] = "steps"

    def __post_init__(self) -> None:
        for name in ("duration", "control_bound"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be finite and > 0, got {value}")
        if self.control_limit is not None and not (
                np.isfinite(self.control_limit) and self.control_limit > 0):
            raise ConfigError(f"control_limit must be finite and > 0, got {self.control_limit}")
        if np.any(~(np.asarray(self.state_bound) > 0)):
            raise ConfigError(f"state_bound must be > 0, got {self.state_bound}")
        if self.noise_variance < 0:
            raise ConfigError(f"noise_variance must be >= 0, got {self.noise_variance}")
        check_law_at(self.law_at)

    @property
    def limit(self) -> float:
        """The control limit as a number (inf for none)."""
        return np.inf if self.control_limit is None else float(self.control_limit)
