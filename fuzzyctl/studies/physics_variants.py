"""The physical variants of the physics table: what the paper never tested.

Every variant is the packaged model changed programmatically by
:mod:`fuzzyctl.plants.mujoco.variants` (no copied XML; ``mujoco.overrides`` in the config): dry
friction and extra damping on the joints, the cart's rail end stops as real contacts, actuator force
/ torque limits, a drive's voltage limit (``mujoco.motor.voltage_limit``), pole and link mass and
length +-30 %, and more sensor noise. :meth:`Variant.config_overrides` turns one into the override
strings a sweep run carries.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from fuzzyctl.config.experiment import ExperimentConfig, build_config
from fuzzyctl.config.spec import designed_data
from fuzzyctl.errors import ConfigError
from fuzzyctl.plants.mujoco.variants import ModelOverrides, parse_overrides
from fuzzyctl.sweep.spec import toml_value

#: robot -> the paper example it runs.
ROBOTS = {"cartpole": "ex1_pendulum", "arm": "ex3_arm_tracking"}
#: Horizon (s) of quick runs (tests); the full table uses each experiment's own (20 s).
QUICK_HORIZON = 2.0


@dataclass(frozen=True)
class Variant:
    """One physical variant of one robot.

    Attributes:
        robot: ``"cartpole"`` (Ex. 1) or ``"arm"`` (Ex. 3): see :data:`ROBOTS`.
        name: short identifier, unique per robot.
        changed: what changed, in words and units (the table's "what changed").
        overrides: the model changes (:class:`fuzzyctl.plants.mujoco.variants.ModelOverrides`).
        settings: experiment overrides ``"section.key=value"`` (e.g. the noise variance).
        voltage_limit: the drive's armature voltage limit (V), inside the motor model
            (``mujoco.motor.voltage_limit``): the motor state saturates, u is not clipped.
        quick: part of the quick subset.
    """

    robot: str
    name: str
    changed: str
    overrides: ModelOverrides = field(default_factory=ModelOverrides)
    settings: tuple[str, ...] = ()
    voltage_limit: float | None = None
    quick: bool = False

    def __post_init__(self) -> None:
        if self.robot not in ROBOTS:
            raise ConfigError(f"unknown robot {self.robot!r}; available: {', '.join(ROBOTS)}")
        if self.voltage_limit is not None and not (
                math.isfinite(self.voltage_limit) and self.voltage_limit > 0):
            raise ConfigError(f"voltage_limit must be finite and > 0, got {self.voltage_limit}")

    @property
    def experiment(self) -> str:
        return ROBOTS[self.robot]

    def config_overrides(self, *, horizon: float | None = None) -> tuple[str, ...]:
        """The variant as config overrides of its experiment (``section.key=value``, the
        sweep's form): its settings, the horizon if given, the model changes
        (``mujoco.overrides``, which replace the file's) and the voltage limit."""
        out = list(self.settings)
        if horizon is not None:
            out.append(f"simulation.duration={toml_value(float(horizon))}")
        if self.overrides != ModelOverrides():
            out.append(f"mujoco.overrides={toml_value(self.overrides.to_data())}")
        if self.voltage_limit is not None:
            out.append(f"mujoco.motor.voltage_limit={toml_value(float(self.voltage_limit))}")
        return tuple(out)

    def config(self, *, horizon: float | None = None) -> ExperimentConfig:
        """The experiment with :meth:`config_overrides` applied: the config the variant's
        runs use."""
        return build_config(designed_data(self.experiment),
                            self.config_overrides(horizon=horizon))


def _v(robot: str, name: str, changed: str, overrides: Mapping | None = None, *,
       settings: tuple[str, ...] = (), voltage_limit: float | None = None,
       quick: bool = False) -> Variant:
    return Variant(robot, name, changed, parse_overrides(overrides, where=f"{robot}.{name}"),
                   settings, voltage_limit, quick)


def _stops(x: float | None) -> dict:
    """Both rail end stops made solid (conaffinity 2 meets the cart's contype 2); moved to
    x = -/+ ``x`` when given (the stops' centres; the cart is 0.4 m long, a stop 0.06 m)."""
    geoms = []
    for name, sign in (("stop_left", -1.0), ("stop_right", 1.0)):
        entry: dict[str, Any] = {"name": name, "conaffinity": 2}
        if x is not None:
            entry["pos"] = [sign * x, 0.0, 0.5]
        geoms.append(entry)
    return {"geoms": geoms}


VARIANTS: tuple[Variant, ...] = (
    # ---- Ex. 1 cart-pole: pole 0.1 kg, 2 l = 1 m; cart 1 kg; u = cart force (N); h = 0.01 s
    _v("cartpole", "nominal", "none: models/cartpole.xml as shipped", quick=True),
    _v("cartpole", "hinge_friction",
       "pole hinge dry friction 0 -> 0.01 N m (20 % of the gravity torque m g l sin(pi/30) "
       "= 0.051 N m at the reference's peak)",
       {"joints": [{"name": "pole_hinge", "frictionloss": 0.01}]}),
    _v("cartpole", "slider_friction",
       "cart slider dry friction 0 -> 1 N (mu = 0.09 of the cart-pole's weight 10.8 N)",
       {"joints": [{"name": "cart_slide", "frictionloss": 1.0}]}, quick=True),
    _v("cartpole", "hinge_damping", "pole hinge viscous damping 0 -> 0.01 N m s/rad",
       {"joints": [{"name": "pole_hinge", "damping": 0.01}]}),
    _v("cartpole", "slider_damping",
       "cart slider viscous damping 0 -> 1 N s/m (the uncontrolled cart drifts at m/s, so "
       "this force is of the order of u)",
       {"joints": [{"name": "cart_slide", "damping": 1.0}]}),
    _v("cartpole", "end_stops",
       "rail end stops at x = -/+2.4 m made solid (conaffinity 0 -> 2); Ex. 1 does not "
       "control the cart, which drifts into the left stop at about 2.9 s",
       _stops(None)),
    _v("cartpole", "end_stops_near",
       "end stops moved to x = -/+0.5 m and made solid: contact at about 1.6 s",
       _stops(0.5), quick=True),
    _v("cartpole", "force_limit",
       "cart force limited to -/+1.5 N (actuator forcerange; unlimited runs peak at 1.9-2.6 N)",
       {"actuators": [{"name": "cart_force", "forcerange": [-1.5, 1.5]}]}),
    _v("cartpole", "force_limit_tight", "cart force limited to -/+1 N (actuator forcerange)",
       {"actuators": [{"name": "cart_force", "forcerange": [-1.0, 1.0]}]}),
    _v("cartpole", "pole_mass_+30%", "pole mass 0.1 -> 0.13 kg (inertia x1.3, CoM kept)",
       {"bodies": [{"name": "pole", "mass_scale": 1.3}]}),
    _v("cartpole", "pole_mass_-30%", "pole mass 0.1 -> 0.07 kg (inertia x0.7, CoM kept)",
       {"bodies": [{"name": "pole", "mass_scale": 0.7}]}),
    _v("cartpole", "pole_length_+30%",
       "pole length 1 -> 1.3 m at fixed mass: CoM 0.5 -> 0.65 m from the hinge, inertia about "
       "the centre m L^2/12 0.00833 -> 0.01408 kg m^2",
       {"bodies": [{"name": "pole", "length_scale": 1.3}]}),
    _v("cartpole", "pole_length_-30%",
       "pole length 1 -> 0.7 m at fixed mass: CoM 0.5 -> 0.35 m, inertia about the centre "
       "0.00833 -> 0.00408 kg m^2",
       {"bodies": [{"name": "pole", "length_scale": 0.7}]}),
    _v("cartpole", "sensor_noise",
       "output noise variance 0 -> 1e-4 rad^2 (sigma 0.01 rad, a fresh sample every 0.01 s)",
       settings=("simulation.noise_variance=0.0001",)),
    _v("cartpole", "sensor_noise_high",
       "output noise variance 0 -> 1e-3 rad^2 (sigma 0.032 rad: the paper's level in Ex. 2-3)",
       settings=("simulation.noise_variance=0.001",)),
    # ---- Ex. 3 arm: D = 1 kg m^2, B = 1, N = 10 N m; Python DC motor; u = voltage; h = 1 ms
    _v("arm", "nominal",
       "none: models/one_link_arm.xml as shipped (noise variance 1e-3 rad^2, as printed)",
       quick=True),
    _v("arm", "hinge_friction", "shoulder dry friction 0 -> 0.5 N m (5 % of N = 10 N m)",
       {"joints": [{"name": "shoulder", "frictionloss": 0.5}]}),
    _v("arm", "damping", "shoulder viscous damping B 1 -> 2 N m s/rad",
       {"joints": [{"name": "shoulder", "damping": 2.0}]}),
    _v("arm", "torque_limit",
       "joint torque clamped to -/+5 N m (ctrlrange of joint_torque); the motor torque x_3 "
       "the law sees is kept within it",
       {"actuators": [{"name": "joint_torque", "ctrlrange": [-5.0, 5.0]}]}),
    _v("arm", "voltage_limit",
       "the drive delivers at most -/+12 V (the motor's voltage saturates; u is not clipped)",
       voltage_limit=12.0, quick=True),
    _v("arm", "link_mass_+30%",
       "link mass 1.077 -> 1.401 kg, inertia x1.3: D 1 -> 1.3 kg m^2, N 10 -> 13 N m",
       {"bodies": [{"name": "link", "mass_scale": 1.3}]}),
    _v("arm", "link_mass_-30%",
       "link mass 1.077 -> 0.754 kg, inertia x0.7: D 1 -> 0.7 kg m^2, N 10 -> 7 N m",
       {"bodies": [{"name": "link", "mass_scale": 0.7}]}),
    _v("arm", "link_length_+30%",
       "link scaled x1.3 at fixed mass: CoM 0.946 -> 1.230 m, D 1 -> 1.69 kg m^2, "
       "N 10 -> 13 N m",
       {"bodies": [{"name": "link", "length_scale": 1.3}]}),
    _v("arm", "link_length_-30%",
       "link scaled x0.7 at fixed mass: CoM 0.946 -> 0.662 m, D 1 -> 0.49 kg m^2, N 10 -> 7 N m",
       {"bodies": [{"name": "link", "length_scale": 0.7}]}),
    _v("arm", "sensor_noise", "output noise variance 1e-3 -> 1e-2 rad^2 (sigma 0.1 rad)",
       settings=("simulation.noise_variance=0.01",)),
)



def quick_variants() -> tuple[Variant, ...]:
    """The variants marked ``quick``: the smoke test's subset."""
    return tuple(v for v in VARIANTS if v.quick)
