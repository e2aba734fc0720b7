"""Experiment configs (TOML) and the objects they build: plant, controllers, reference.

An experiment file holds every printed value of one paper example, each with the section
or equation it comes from (see ``experiments/*.toml``). The types validate it: an unknown
or ill-typed key is a :class:`ConfigError` naming it. This module reads and types; it
compiles no model (:func:`fuzzyctl.config.spec.load_experiment` reads, designs and types).

A *plant spec* (``experiments/robots/*.toml``) is an experiment for a MuJoCo model with no
analytic plant: ``plant`` is left out (MuJoCo only), and a missing or partial ``[afbc]``
table is derived from the model by the explicit design step (:func:`fuzzyctl.config.spec.design`)
before the typed config is built. A relative ``mujoco.model`` path in a file is read
relative to that file's folder.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fuzzyctl.analysis.verdict import VerdictConfig
from fuzzyctl.config.camera import VideoConfig
from fuzzyctl.config.toml import apply_overrides, read_toml
from fuzzyctl.core.data import from_data
from fuzzyctl.core.fuzzy import GaussianMemberships
from fuzzyctl.core.reference import SineSum, Waypoints
from fuzzyctl.core.resources import data_dir
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws import controllers
from fuzzyctl.laws.afbc import StepDesign
from fuzzyctl.laws.decentralised import DecentralisedAFBC
from fuzzyctl.laws.protocol import ControlLaw
from fuzzyctl.laws.registry import builtin_names, law_entry
from fuzzyctl.plants.analytic import PLANTS, StrictFeedbackPlant
from fuzzyctl.plants.motor import DCMotor
from fuzzyctl.plants.mujoco.models import PACKAGE_SCHEME, is_model_path
from fuzzyctl.plants.mujoco.variants import ModelOverrides
from fuzzyctl.sim.analytic import SimulationSettings
from fuzzyctl.sim.settings import check_law_at, whole_steps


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
    """What the paper prints for this experiment (for the comparison table).

    ``step`` is the printed integration step (0.01 s in every example); the experiment's
    own ``simulation.step`` may be smaller where the printed one diverges, and the paper
    reproduction starts from the printed one and says which it used.
    """

    figure: str = ""
    iae: float | None = None
    step: float | None = None
    note: str = ""


#: What ``mujoco.joints = "actuated"`` stands for: every hinge and slide driven by an
#: actuator of the model (through a joint transmission), in the model's joint order.
ACTUATED = "actuated"


@dataclass(frozen=True)
class JointConfig:
    """One joint of a multi-joint plant spec (``[[mujoco.joints]]``): its own chain
    x^j = (q_j, q_j'[, tau_j]), actuator, reference and AFBC design.

    Attributes:
        name: the hinge or slide joint.
        actuator: the actuator driving it (a joint transmission on this joint); "" adds
            one through MjSpec (:func:`fuzzyctl.plants.mujoco.plant.add_joint_actuators`), a
            ``<motor>`` named :attr:`actuator_name` with ``gear`` and ``ctrlrange``.
        gear, ctrlrange: the added actuator's gear (default 1) and ctrl limits (N m or N
            in ctrl units; default unlimited). Only for an added actuator: change a
            model's own with ``mujoco.overrides``.
        motor: this joint's Python DC motor (x_3 = its torque, u_j a voltage).
        reference: y_m^j as a sine sum, or
        trajectory: y_m^j through waypoints (:class:`~fuzzyctl.core.reference.Waypoints`);
            exactly one of the two.
        state_bound: |x^j_i| above this stops the run (one number, or one per state).
        control_limit: u_j is clipped to +-this (None: no limit).
        afbc: this joint's design; missing or partial: derived from the model as for a
            one-joint spec (:mod:`fuzzyctl.config.robot_spec`).
    """

    name: str
    actuator: str = ""
    gear: float | None = None
    ctrlrange: tuple[float, float] | None = None
    motor: DCMotor | None = None
    reference: SineSum | None = None
    trajectory: Waypoints | None = None
    state_bound: float | tuple[float, ...] = 1e3
    control_limit: float | None = None
    afbc: AFBCConfig | None = None

    def __post_init__(self) -> None:
        if (self.reference is None) == (self.trajectory is None):
            raise ConfigError(f"joint {self.name!r}: give a reference (a sine sum) or a "
                              "trajectory (waypoints), exactly one")
        if self.actuator and (self.gear is not None or self.ctrlrange is not None):
            raise ConfigError(
                f"joint {self.name!r}: gear and ctrlrange describe an actuator fuzzyctl adds "
                f"(actuator = \"\"); {self.actuator!r} is the model's: change it with "
                "mujoco.overrides.actuators")
        if self.gear is not None and not (np.isfinite(self.gear) and self.gear != 0):
            raise ConfigError(f"joint {self.name!r}: gear must be finite and nonzero, got "
                              f"{self.gear}")
        if self.ctrlrange is not None and not self.ctrlrange[0] < 0 < self.ctrlrange[1]:
            raise ConfigError(f"joint {self.name!r}: ctrlrange must contain 0 (lo < 0 < hi), "
                              f"got {list(self.ctrlrange)}")

    @property
    def actuator_name(self) -> str:
        """The actuator's name: the given one, or the added one's (``<joint>_fuzzyctl``)."""
        return self.actuator or f"{self.name}_fuzzyctl"

    @property
    def added(self) -> bool:
        """Whether fuzzyctl adds this joint's actuator."""
        return not self.actuator

    @property
    def path(self) -> SineSum | Waypoints:
        """y_m^j: the reference or the trajectory."""
        return self.reference if self.reference is not None else self.trajectory


@dataclass(frozen=True)
class MujocoConfig:
    """The MuJoCo backend: which model, which names, and how to step it.

    Attributes:
        model: packaged model name (``cartpole``) or path to an MJCF file.
        joint: the hinge or slide joint whose position is y = x_1 and velocity x_2.
        actuator: the actuator that applies u (or, with a motor, the motor torque x_3).
        joints: a multi-joint spec instead (joint and actuator then empty): one
            :class:`JointConfig` per controlled joint, decentralised AFBC
            (:mod:`fuzzyctl.laws.decentralised`); the file may say ``joints =
            "actuated"`` with one shared ``[mujoco.every_joint]`` table, expanded when
            the file is loaded.
        timestep: physics step h (s), written into the compiled model.
        integrator: MuJoCo integrator name.
        control_period: the law runs every this many seconds (a whole number of physics
            steps; u is held in between); None = every physics step.
        motor: adds the Python DC-motor state x_3 = torque (Eq. of Ex. 3); u is a voltage.
        input_disturbance: added to u in the actuator (Ex. 1: 0.01 sin 5t N on the cart).
        overrides: changes to the model made when it is loaded (masses, lengths, friction,
            damping, gear, actuator limits, contacts, step): :mod:`fuzzyctl.plants.mujoco.variants`.
        state_bound: |x_i| above this stops the run as diverged (one number, or one per
            state).
        reference_speed: a multi-joint spec's every joint reference run this many times
            as fast (2: twice as fast; :meth:`fuzzyctl.core.reference.Waypoints.faster`),
            on top of each trajectory's own ``speed``: one sweep axis for the whole arm.
    """

    model: str
    joint: str = ""
    actuator: str = ""
    joints: tuple[JointConfig, ...] = ()
    timestep: float = 0.01
    integrator: Literal["Euler", "RK4", "implicit", "implicitfast"] = "RK4"
    control_period: float | None = None
    motor: DCMotor | None = None
    input_disturbance: SineSum = field(default_factory=SineSum)
    state_bound: float | tuple[float, ...] = 1e3
    overrides: ModelOverrides = field(default_factory=ModelOverrides)
    reference_speed: float = 1.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.timestep) or self.timestep <= 0:
            raise ConfigError(f"mujoco.timestep must be finite and > 0, got {self.timestep}")
        if not (np.isfinite(self.reference_speed) and self.reference_speed > 0):
            raise ConfigError(f"mujoco.reference_speed must be finite and > 0 (2 = twice as "
                              f"fast), got {self.reference_speed}")
        if self.reference_speed != 1.0 and not self.joints:
            raise ConfigError("mujoco.reference_speed scales the joint references of a "
                              "multi-joint spec (mujoco.joints); a one-joint experiment's "
                              "reference is [reference]: change its frequencies")
        if self.joints:
            single = [key for key, unset in (
                ("joint", not self.joint), ("actuator", not self.actuator),
                ("motor", self.motor is None),
                ("input_disturbance", not self.input_disturbance.amplitudes),
                ("state_bound", self.state_bound == 1e3)) if not unset]
            if single:
                raise ConfigError(
                    f"mujoco.joints lists the joints of a multi-joint spec; "
                    f"mujoco.{single[0]} is a one-joint key: give it per joint in "
                    "[[mujoco.joints]] (input disturbances are one-joint only)")
            seen: dict[str, int] = {}
            for i, joint in enumerate(self.joints):
                if joint.name in seen:
                    raise ConfigError(f"joint {joint.name!r} is named twice in mujoco.joints "
                                      f"(entries {seen[joint.name] + 1} and {i + 1})")
                seen[joint.name] = i
        elif not (self.joint and self.actuator):
            raise ConfigError("the [mujoco] table needs joint and actuator (one joint), or "
                              "joints (a list of [[mujoco.joints]] tables, or \"actuated\")")
        if self.control_period is not None:
            whole_steps(self.control_period, self.physics_step, "mujoco.control_period")

    @property
    def multi(self) -> bool:
        """A multi-joint spec (:attr:`joints` given)."""
        return bool(self.joints)

    @property
    def physics_step(self) -> float:
        """The step the model runs at: ``overrides.timestep`` if set, else ``timestep``."""
        step = self.overrides.timestep
        return self.timestep if step is None else step


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig:
    """One experiment: plant, reference, initial state, simulation and controllers.

    ``plant`` names the analytic plant (:data:`fuzzyctl.plants.analytic.PLANTS`); None makes a
    MuJoCo-only experiment (a plant spec for a model of your own), which needs a
    ``[mujoco]`` table and has no analytic backend and no ``ideal`` controller.
    ``controller`` is a built-in law or a law of your own (``"module:factory"``,
    ``"file.py:factory"``: :mod:`fuzzyctl.laws.controllers`), whose factory gets
    ``controller_options`` as keyword arguments; ``laws`` lists modules or ``.py`` files
    (relative to the experiment file) to import first, whose laws register by name
    (:mod:`fuzzyctl.laws.registry`). ``video`` says where a MuJoCo run's
    video looks from (:mod:`fuzzyctl.config.camera`).
    """

    name: str
    reference: SineSum = field(default_factory=SineSum)
    x0: tuple[float, ...]
    simulation: SimulationSettings
    afbc: AFBCConfig | None = None
    plant: str | None = None
    description: str = ""
    controller: str = "afbc"
    controller_options: dict = field(default_factory=dict)
    laws: tuple[str, ...] = ()
    plant_params: dict = field(default_factory=dict)
    iafc: IAFCConfig | None = None
    ideal: IdealConfig | None = None
    paper: PaperResult = field(default_factory=PaperResult)
    mujoco: MujocoConfig | None = None
    verdict: VerdictConfig = field(default_factory=VerdictConfig)
    video: VideoConfig = field(default_factory=VideoConfig)

    def __post_init__(self) -> None:
        if self.multi:
            if self.plant is not None or self.controller != "afbc" or self.afbc is not None:
                raise ConfigError(
                    f"experiment {self.name!r} is a multi-joint spec (mujoco.joints): MuJoCo "
                    "only (no plant), controller afbc, and [afbc] per joint "
                    "([mujoco.joints.afbc]), not at the top level")
            missing = [j.name for j in self.mujoco.joints if j.afbc is None]
            if missing:
                raise ConfigError(f"joint {missing[0]!r} has no [afbc] design; load the file "
                                  "with fuzzyctl.load_experiment, which designs it (or "
                                  "design its data: fuzzyctl.config.spec.design)")
        elif self.afbc is None:
            raise ConfigError("missing required key afbc")
        if self.plant is None:
            if self.mujoco is None:
                raise ConfigError(
                    f"experiment {self.name!r} has no plant and no [mujoco] table: nothing to "
                    f"run; set plant = one of {', '.join(PLANTS)}, or add a [mujoco] table "
                    "(model, joint, actuator) for a MuJoCo-only experiment"
                )
            if self.plant_params:
                raise ConfigError(
                    f"experiment {self.name!r} has [plant_params] but no plant; plant_params "
                    "are the analytic plant's: set plant, or drop [plant_params] (a MuJoCo "
                    "model's parameters are changed with mujoco.overrides)"
                )
        elif self.plant not in PLANTS:
            raise ConfigError(f"unknown plant {self.plant!r}; available: {', '.join(PLANTS)}")
        controllers.load_laws(self.laws)  # the laws they register, before the name
        controllers.check_name(self.controller)
        if self.plant is not None:
            self.build_plant()  # validates plant_params
        if self.mujoco is not None:
            check_law_at(self.simulation.law_at, self.mujoco.integrator)
            if self.simulation.law_at == "stages" and len(self.mujoco.joints) > 1:
                raise ConfigError(
                    f"simulation.law_at = 'stages' runs one joint's law at RK4's stages; "
                    f"{self.name!r} has {len(self.mujoco.joints)} joints: use law_at = "
                    "'steps' (the sampled-data controller) with several joints")
            if self.simulation.law_at == "stages" and self.mujoco.control_period is not None \
                    and whole_steps(self.mujoco.control_period, self.mujoco.physics_step,
                                    "mujoco.control_period") != 1:
                raise ConfigError(
                    "simulation.law_at = 'stages' runs the law at every RK4 stage of every "
                    f"physics step: mujoco.control_period must be unset, got "
                    f"{self.mujoco.control_period}; a control period is law_at = 'steps'")
        seeds = {"simulation.seed (--seed)": self.simulation.seed}
        if self.iafc is not None:
            seeds["iafc.seed"] = self.iafc.seed
        for where, seed in seeds.items():
            if seed < 0:
                raise ConfigError(f"{where} must be >= 0 (numpy's random generator takes no "
                                  f"negative seed), got {seed}; give e.g. {-seed}")

    def build_plant(self) -> StrictFeedbackPlant:
        """The analytic plant.

        Raises:
            ConfigError: unknown plant_params, or a MuJoCo-only experiment (no ``plant``).
        """
        if self.plant is None:
            raise ConfigError(
                f"experiment {self.name!r} has no analytic plant (plant is not set: it is a "
                "MuJoCo-only experiment on its [mujoco] model), so it cannot run on the "
                f"analytic backend; use --backend mujoco, or set plant = one of "
                f"{', '.join(PLANTS)} if the model is one of those"
            )
        cls = PLANTS[self.plant]
        return from_data(cls, self.plant_params, where="plant_params")

    @property
    def multi(self) -> bool:
        """A multi-joint spec (``mujoco.joints``)."""
        return self.mujoco is not None and self.mujoco.multi

    @property
    def references(self) -> tuple[SineSum | Waypoints, ...]:
        """y_m of each joint of a multi-joint spec (at ``mujoco.reference_speed``);
        (reference,) for one joint."""
        if self.multi:
            return tuple(j.path.faster(self.mujoco.reference_speed)
                         for j in self.mujoco.joints)
        return (self.reference,)

    def build_controller(self, name: controllers.Controller = None
                         ) -> ControlLaw | DecentralisedAFBC:
        """The controller ``name`` (default: the experiment's own) as a pure law: a
        built-in, a law of your own by its spec (:mod:`fuzzyctl.laws.controllers`), or a law
        object (checked and returned as it is); for a multi-joint spec the decentralised AFBC
        of its joints."""
        name = name or self.controller
        if not isinstance(name, str):  # a law object (of N joints: the simulator checks)
            if not self.multi:
                controllers.check_law(name)
            return name
        if controllers.is_spec(name):  # e.g. fuzzyctl.studies.baselines:computed_torque
            return controllers.build(name, self)
        return controllers.build_registered(name, self)  # fuzzyctl.laws.registry

    @property
    def printed_step(self) -> float:
        """The paper's step (``paper.step``), else ``simulation.step``: the grid of the
        paper-style sum of |e_k| and the reproduction's first step."""
        return self.paper.step if self.paper.step is not None else self.simulation.step

    def available_controllers(self) -> list[str]:
        """The built-in laws this experiment can run, then its own controller if it is
        another (a registered law of your own or a spec)."""
        out = [n for n in builtin_names() if law_entry(n).reason_unavailable(self) is None]
        if self.controller not in out:
            out.append(self.controller)
        return out

    @property
    def default_backend(self) -> str:
        """"analytic" when the experiment has an analytic plant, else "mujoco"."""
        return "analytic" if self.plant is not None else "mujoco"


def experiments_dir() -> Path:
    """The folder of the shipped experiment files (wheel or checkout)."""
    found = data_dir("fuzzyctl._experiments", "experiments", "*.toml")
    if found is None:
        raise ConfigError("cannot find fuzzyctl's experiments/ folder; reinstall fuzzyctl")
    return found


def available_experiments() -> list[str]:
    return sorted(p.stem for p in experiments_dir().glob("*.toml"))


def experiment_path(name_or_path: str | Path) -> Path:
    """Resolve an experiment name (``ex2_tracking``, ``robots/dmc_pendulum``: a file under
    the shipped ``experiments/`` without ``.toml``) or a path to a TOML file."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        if path.is_file():
            return path
        raise ConfigError(f"no experiment file at {path}; give an existing .toml file, or an "
                          f"experiment name: {', '.join(available_experiments())}")
    candidate = experiments_dir() / f"{name_or_path}.toml"
    if candidate.exists():
        return candidate
    raise ConfigError(
        f"unknown experiment {str(name_or_path)!r} (looked for {candidate}); available: "
        f"{', '.join(available_experiments())}"
    )


def read_experiment_data(name_or_path: str | Path) -> dict[str, Any]:
    """An experiment file's data as written: parsed TOML, a relative ``mujoco.model`` path
    (and a ``file.py:factory`` controller) made relative to the file's folder. Nothing is
    compiled or derived: a plant spec's missing or partial ``[afbc]`` is derived by the
    explicit design step, :func:`fuzzyctl.config.spec.design`.

    Raises:
        ConfigError: unknown experiment, or invalid TOML.
    """
    path = experiment_path(name_or_path)
    data = read_toml(path)
    mujoco_table = data.get("mujoco")
    model = mujoco_table.get("model") if isinstance(mujoco_table, dict) else None
    if isinstance(model, str) and is_model_path(model) and not model.startswith(PACKAGE_SCHEME):
        relative = Path(model).expanduser()
        if not relative.is_absolute():
            mujoco_table["model"] = str((path.parent / relative).resolve())
    if isinstance(data.get("controller"), str):  # a file.py:factory next to the file
        data["controller"] = controllers.absolute(data["controller"], path.parent)
    if isinstance(data.get("laws"), list):  # files that register laws, next to the file
        data["laws"] = [str((path.parent / Path(m).expanduser()).resolve())
                        if isinstance(m, str) and m.endswith(".py") else m
                        for m in data["laws"]]
    return data


def build_config(data: Mapping, overrides: Sequence[str] = ()) -> ExperimentConfig:
    """An experiment from already-read TOML data (as ``load_experiment`` does from a file).

    :func:`fuzzyctl.studies.paper.reproduce_paper` reads every experiment file once, at its start,
    and builds all its configs from that snapshot: one run never mixes two versions of a file.
    """
    return from_data(ExperimentConfig, apply_overrides(dict(data), tuple(overrides)))
