"""Experiment configs (TOML) and the objects they build: plant, controllers, reference.

An experiment file holds every printed value of one paper example, each with the section
or equation it comes from (see ``experiments/*.toml``). ``load_experiment`` validates it:
an unknown or ill-typed key is a :class:`ConfigError` naming it.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fuzzyctl.backstepping import AdaptiveFuzzyBackstepping, StepDesign
from fuzzyctl.config import apply_overrides, from_data
from fuzzyctl.control import ControlLaw
from fuzzyctl.errors import ConfigError
from fuzzyctl.fuzzy import GaussianMemberships
from fuzzyctl.iafc import IndirectAdaptiveFuzzy
from fuzzyctl.ideal import IdealBackstepping
from fuzzyctl.motor import DCMotor
from fuzzyctl.plants import PLANTS, StrictFeedbackPlant
from fuzzyctl.reference import SineSum
from fuzzyctl.resources import data_dir
from fuzzyctl.simulate import SimulationSettings, whole_steps
from fuzzyctl.variants import ModelOverrides

CONTROLLERS = ("afbc", "iafc", "ideal")


@dataclass(frozen=True)
class AFBCConfig:
    """The paper's controller: one step table per state (see :class:`StepDesign`)."""

    steps: tuple[StepDesign, ...]
    gamma_power: int = 2
    feedforward: bool = False


@dataclass(frozen=True)
class IAFCConfig:
    """Wang's IAFC (Example 1's comparison); see :class:`IndirectAdaptiveFuzzy`."""

    memberships: tuple[GaussianMemberships, ...]
    gamma_f: float = 50.0
    gamma_g: float = 1.0
    k: tuple[float, float] = (2.0, 1.0)
    p_matrix: tuple[tuple[float, float], tuple[float, float]] = ((15.0, 5.0), (5.0, 5.0))
    projection: bool = False
    epsilon: float = 0.1
    init_range: float = 2.0
    seed: int = 0


@dataclass(frozen=True)
class IdealConfig:
    """Exact-model backstepping gains k_1..k_n."""

    gains: tuple[float, ...]


@dataclass(frozen=True)
class PaperResult:
    """What the paper prints for this experiment (for the comparison table)."""

    figure: str = ""
    iae: float | None = None
    note: str = ""


@dataclass(frozen=True)
class MujocoConfig:
    """The MuJoCo backend: which model, which names, and how to step it.

    Attributes:
        model: packaged model name (``cartpole``) or path to an MJCF file.
        joint: the hinge or slide joint whose position is y = x_1 and velocity x_2.
        actuator: the actuator that applies u (or, with a motor, the motor torque x_3).
        timestep: physics step h (s), written into the compiled model.
        integrator: MuJoCo integrator name.
        control_period: the law runs every this many seconds (a whole number of physics
            steps; u is held in between); None = every physics step.
        motor: adds the Python DC-motor state x_3 = torque (Eq. of Ex. 3); u is a voltage.
        input_disturbance: added to u in the actuator (Ex. 1: 0.01 sin 5t N on the cart).
        overrides: changes to the model made when it is loaded (masses, lengths, friction,
            damping, gear, actuator limits, contacts, step): :mod:`fuzzyctl.variants`.
        state_bound: |x_i| above this stops the run as diverged (one number, or one per
            state).
    """

    model: str
    joint: str
    actuator: str
    timestep: float = 0.01
    integrator: Literal["Euler", "RK4", "implicit", "implicitfast"] = "RK4"
    control_period: float | None = None
    motor: DCMotor | None = None
    input_disturbance: SineSum = field(default_factory=SineSum)
    state_bound: float | tuple[float, ...] = 1e3
    overrides: ModelOverrides = field(default_factory=ModelOverrides)

    def __post_init__(self) -> None:
        if not np.isfinite(self.timestep) or self.timestep <= 0:
            raise ConfigError(f"mujoco.timestep must be finite and > 0, got {self.timestep}")
        if self.control_period is not None:
            whole_steps(self.control_period, self.physics_step, "mujoco.control_period")

    @property
    def physics_step(self) -> float:
        """The step the model runs at: ``overrides.timestep`` if set, else ``timestep``."""
        step = self.overrides.timestep
        return self.timestep if step is None else step


@dataclass(frozen=True)
class ExperimentConfig:
    """One experiment: plant, reference, initial state, simulation and controllers."""

    name: str
    plant: str
    reference: SineSum
    x0: tuple[float, ...]
    simulation: SimulationSettings
    afbc: AFBCConfig
    description: str = ""
    controller: str = "afbc"
    plant_params: dict = field(default_factory=dict)
    iafc: IAFCConfig | None = None
    ideal: IdealConfig | None = None
    paper: PaperResult = field(default_factory=PaperResult)
    mujoco: MujocoConfig | None = None

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ConfigError(f"unknown plant {self.plant!r}; available: {', '.join(PLANTS)}")
        if self.controller not in CONTROLLERS:
            raise ConfigError(
                f"unknown controller {self.controller!r}; available: {', '.join(CONTROLLERS)}"
            )
        self.build_plant()  # validates plant_params

    def build_plant(self) -> StrictFeedbackPlant:
        cls = PLANTS[self.plant]
        allowed = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(self.plant_params) - allowed)
        if unknown:
            raise ConfigError(
                f"unknown key plant_params.{unknown[0]}; allowed keys here: "
                f"{', '.join(sorted(allowed))}"
            )
        return from_data(cls, self.plant_params, where="plant_params")

    def build_controller(self, name: str | None = None) -> ControlLaw:
        """The controller ``name`` (default: the experiment's own) as a pure law."""
        name = name or self.controller
        if name == "afbc":
            c = self.afbc
            return AdaptiveFuzzyBackstepping(
                c.steps, gamma_power=c.gamma_power, feedforward=c.feedforward
            )
        if name == "iafc":
            if self.iafc is None:
                raise ConfigError(f"experiment {self.name!r} has no [iafc] table")
            fields = dataclasses.asdict(self.iafc)
            fields["memberships"] = self.iafc.memberships
            return IndirectAdaptiveFuzzy(**fields)
        if name == "ideal":
            if self.ideal is None:
                raise ConfigError(f"experiment {self.name!r} has no [ideal] table")
            return IdealBackstepping(self.build_plant(), self.ideal.gains)
        raise ConfigError(f"unknown controller {name!r}; available: {', '.join(CONTROLLERS)}")

    def available_controllers(self) -> list[str]:
        out = ["afbc"]
        if self.iafc is not None:
            out.append("iafc")
        if self.ideal is not None:
            out.append("ideal")
        return out


def experiments_dir() -> Path:
    """The folder of the shipped experiment files (wheel or checkout)."""
    found = data_dir("fuzzyctl._experiments", "experiments", "*.toml")
    if found is None:
        raise ConfigError("cannot find fuzzyctl's experiments/ folder; reinstall fuzzyctl")
    return found


def available_experiments() -> list[str]:
    return sorted(p.stem for p in experiments_dir().glob("*.toml"))


def experiment_path(name_or_path: str | Path) -> Path:
    """Resolve an experiment name (``ex2_tracking``) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.exists():
        return path
    candidate = experiments_dir() / f"{name_or_path}.toml"
    if candidate.exists():
        return candidate
    raise ConfigError(
        f"unknown experiment {str(name_or_path)!r} (looked for {candidate}); available: "
        f"{', '.join(available_experiments())}"
    )


def read_experiment_data(name_or_path: str | Path) -> dict[str, Any]:
    path = experiment_path(name_or_path)
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def load_experiment(name_or_path: str | Path, overrides: tuple[str, ...] = ()) -> ExperimentConfig:
    """Load, override (``section.key=value``) and validate an experiment."""
    data = apply_overrides(read_experiment_data(name_or_path), overrides)
    return from_data(ExperimentConfig, data)
