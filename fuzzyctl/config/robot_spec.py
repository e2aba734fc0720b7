"""Bring your own robot: the paper's controller derived from an MJCF model, and checked.

A *plant spec* is an experiment file for a MuJoCo model that has no analytic plant: name,
x0, reference, simulation and a ``[mujoco]`` table (model, joint, actuator, optionally a
motor, overrides). Everything the controller needs that the file leaves out is derived
here from the compiled model at the design step (:func:`complete_experiment_data`, called
by :func:`fuzzyctl.config.spec.design`), and :func:`~fuzzyctl.config.robot_check.check_spec` reports
on the whole spec without running it (``fuzzyctl check``, through
:func:`fuzzyctl.config.spec.check_spec`).

What is derived, and every default, is :mod:`fuzzyctl.config.design`; what
:func:`~fuzzyctl.config.robot_check.check_spec` reports, :mod:`fuzzyctl.config.robot_check`.

An ``[afbc]`` table in the spec may give any part of this: its keys replace the derived
ones; ``steps`` is a list of n tables, or a table keyed by the 0-based step index
(``[afbc.steps.1]``), each holding only the keys it changes. A step made fuzzy without
memberships gets the derived ones (its other constants are :class:`StepDesign`'s defaults
unless given). A table that already gives every step's ``k`` (and the fuzzy steps'
memberships) is used as it is and nothing is derived.

When: :func:`fuzzyctl.config.spec.load_experiment` designs after the ``--set`` overrides (a
changed joint, motor or actuator limit shapes the design); a sweep designs its base file as
written (:func:`fuzzyctl.config.spec.designed_data`), so every run of it keeps that one design
while its axes change the robot.

What :func:`~fuzzyctl.config.robot_check.check_spec` refuses, each with what to change: a model file
that is missing or does not compile (MuJoCo's message kept); a joint or actuator that does not exist
(the model's names listed); a joint that is not one hinge or slide; an actuator that does not
drive that joint (or, without a motor, one of its parent joints); a physics step <= 0, a
control or noise period that is not a whole number of physics steps, a horizon shorter
than one step; an x0 or an ``[afbc]`` of the wrong order; and an actuator that pushes the
joint the negative way at x0 (d q''/d u <= 0: the paper's Assumption 4.2 needs g > 0; the
message gives the gear override that flips it).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.config.demand import JointDemand
from fuzzyctl.config.design import control_period, derived_table, design_demand, gear_of
from fuzzyctl.config.experiment import ExperimentConfig, MujocoConfig
from fuzzyctl.config.model_cache import model_for, plant_on
from fuzzyctl.core.data import from_data
from fuzzyctl.core.reference import SineSum
from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.plants.mujoco.callback import callbacks_suspended
from fuzzyctl.plants.mujoco.models import joint_id
from fuzzyctl.plants.mujoco.plant import JointsPlant, MujocoPlant
from fuzzyctl.sim.analytic import SimulationSettings
from fuzzyctl.sim.settings import whole_steps


def afbc_is_complete(table: Any) -> bool:
    """Whether an ``[afbc]`` table gives every step's ``k`` and every fuzzy step's
    memberships (then it is used as it is)."""
    if not isinstance(table, Mapping) or not isinstance(table.get("steps"), list):
        return False
    steps = table["steps"]
    return bool(steps) and all(
        isinstance(s, Mapping) and "k" in s and (s.get("fuzzy", True) is False
                                                 or "memberships" in s)
        for s in steps)


def order_note(mujoco_config: MujocoConfig) -> str:
    return "with mujoco.motor" if mujoco_config.motor is not None else "without mujoco.motor"


def _given_steps(given: Any, n: int, mujoco_config: MujocoConfig) -> dict[int, Mapping]:
    if given is None:
        return {}
    if isinstance(given, list):
        if len(given) != n:
            raise ConfigError(
                f"afbc.steps has {len(given)} entries but the MuJoCo plant has order {n} "
                f"({order_note(mujoco_config)}); give {n} step tables (each may hold only the "
                "keys it changes), or none to derive them all"
            )
        pairs = list(enumerate(given))
    elif isinstance(given, Mapping):
        pairs = []
        for key, entry in given.items():
            if not (str(key).isdigit() and int(key) < n):
                raise ConfigError(
                    f"afbc.steps.{key}: steps are numbered 0..{n - 1} for this plant of order "
                    f"{n} ({order_note(mujoco_config)})"
                )
            pairs.append((int(key), entry))
    else:
        raise ConfigError(f"afbc.steps must be a list of tables or a table keyed by step "
                          f"index, got {given!r}")
    out = {}
    for i, entry in pairs:
        if not isinstance(entry, Mapping):
            raise ConfigError(f"afbc.steps.{i} must be a table, got {entry!r}")
        out[i] = entry
    return out


def _plant_for(data: Mapping[str, Any]) -> tuple[MujocoConfig, MujocoPlant]:
    """The [mujoco] table of ``data`` and its plant on the model the run will use
    (:func:`fuzzyctl.config.model_cache.model_for`: one compile for the design and the run)."""
    table = data.get("mujoco")
    if table is None:
        raise ConfigError(
            "[afbc] is missing or partial and there is no [mujoco] table to derive it from; "
            "give [afbc] in full (every step's k, and memberships for the fuzzy steps) or add "
            "a [mujoco] table (model, joint, actuator)"
        )
    mujoco_config = from_data(MujocoConfig, table, where="mujoco")
    return mujoco_config, plant_on(mujoco_config, model_for(mujoco_config, simulation_of(data)))


def simulation_of(data: Mapping[str, Any]) -> SimulationSettings:
    """The ``[simulation]`` table of an experiment's data (what its model's userdata needs)."""
    return from_data(SimulationSettings, data.get("simulation", {}), where="simulation")


def complete_experiment_data(data: Mapping[str, Any]) -> dict[str, Any]:
    """A one-joint spec's ``data`` with its ``[afbc]`` table derived where it is missing or
    partial (:func:`fuzzyctl.config.spec.design` calls it).

    Derived values come from the compiled model (the run's, with its overrides); keys the
    table gives replace them (module docstring). A complete table is returned untouched,
    without loading any model.

    Raises:
        ConfigError: no [mujoco] table to derive from, or steps of the wrong count.
        ModelError: the model cannot be loaded, or its joint or actuator does not fit.
    """
    given = data.get("afbc")
    if afbc_is_complete(given):
        return dict(data)
    if given is not None and not isinstance(given, Mapping):
        raise ConfigError(f"afbc must be a table, got {given!r}")
    mujoco_config, plant = _plant_for(data)
    reference = from_data(SineSum, data.get("reference", {}), where="reference")
    duration = simulation_of(data).duration
    demand = design_demand(plant, (reference,), duration)[0]
    out = dict(data)
    out["afbc"] = completed_afbc(plant, given, mujoco_config, reference=reference,
                                 duration=duration, demand=demand,
                                 period=control_period(mujoco_config, plant.model))
    return out


def completed_afbc(plant: MujocoPlant, given: Mapping | None, owner: Any, *, reference: Any,
                   duration: float, demand: JointDemand | None, period: float
                   ) -> dict[str, Any]:
    """The derived [afbc] table of one joint's plant (for ``reference`` over ``duration``,
    scaled by its ``demand`` at the control ``period``) with the given keys replacing the
    derived ones; ``owner``: its config (a MujocoConfig or JointConfig), for messages."""
    table, inputs = derived_table(plant, reference, duration, demand=demand, period=period)
    given = dict(given or {})
    steps = table.pop("steps")
    for i, entry in _given_steps(given.pop("steps", None), plant.order, owner).items():
        steps[i] = {**steps[i], **copy.deepcopy(dict(entry))}
    for i, step in enumerate(steps):
        if step.get("fuzzy", True) and "memberships" not in step:
            step["memberships"] = copy.deepcopy(inputs[: i + 1])
    return {**table, **copy.deepcopy(given), "steps": steps}


# --------------------------------------------------------------------------- checking


@dataclass(frozen=True)
class SpecReport:
    """What :func:`~fuzzyctl.config.robot_check.check_spec` found: the loaded config and what to
    tell the user."""

    path: Path
    config: ExperimentConfig
    model_file: Path
    lines: tuple[str, ...]
    warnings: tuple[str, ...]

    def text(self) -> str:
        out = list(self.lines)
        if self.warnings:
            out.append("warnings:")
            out += [f"  - {w}" for w in self.warnings]
        return "\n".join(out)


def input_gain(plant: MujocoPlant, x0: np.ndarray) -> float:
    """d q''/d u of the joint at state x0 (u = ctrl; with a motor, the torque x_3), measured
    with two ``mj_forward`` calls inside the actuator's ctrlrange."""
    model = plant.model
    data = mujoco.MjData(model)
    aid = plant.actuator_id
    dof = int(model.jnt_dofadr[joint_id(model, plant.joint)])
    base = float(x0[2]) if plant.motor is not None else 0.0
    lo, hi = (-math.inf, math.inf)
    if model.actuator_ctrllimited[aid]:
        lo, hi = (float(v) for v in model.actuator_ctrlrange[aid])
    base = min(max(base, lo), hi)
    step = 1e-3 * (hi - lo) if math.isfinite(hi - lo) else 1e-3 * max(1.0, abs(base))
    if base + step > hi:
        step = -step
    qacc = []
    plant.set_state(data, x0)
    with callbacks_suspended():
        for u in (base, base + step):
            plant.apply(data, u)
            mujoco.mj_forward(model, data)
            qacc.append(float(data.qacc[dof]))
    return (qacc[1] - qacc[0]) / step


def check_timing(config: ExperimentConfig, plant: MujocoPlant | JointsPlant) -> None:
    """The physics step against the control and noise periods and the horizon.

    Raises:
        ConfigError: a period that is not a whole number of physics steps, a horizon
            shorter than one step.
    """
    mj, sim, h = config.mujoco, config.simulation, plant.timestep
    if mj.control_period is not None:
        whole_steps(mj.control_period, h, "mujoco.control_period")
    if sim.noise_period is not None:
        whole_steps(sim.noise_period, h, "simulation.noise_period")
    if sim.duration < h:
        raise ConfigError(f"simulation.duration {sim.duration} s is shorter than one physics "
                          f"step ({h} s); lengthen it or shorten mujoco.timestep")


def validate_joint(config: ExperimentConfig, plant: MujocoPlant) -> MujocoPlant:
    """The one-joint checks of the module docstring on the plant the run will use
    (:func:`fuzzyctl.config.spec.validate_mujoco` runs them).

    Raises:
        ConfigError: x0 or [afbc] of the wrong order.
        ModelError: an input gain d q''/d u <= 0 at x0.
    """
    mj = config.mujoco
    names = "(q, q')" if plant.motor is None else "(q, q', motor torque)"
    if len(config.x0) != plant.order:
        raise ConfigError(
            f"x0 must have {plant.order} entries {names} for this MuJoCo plant "
            f"({order_note(mj)}), got {len(config.x0)}: {list(config.x0)}"
        )
    if len(config.afbc.steps) != plant.order:
        raise ConfigError(
            f"[afbc] has {len(config.afbc.steps)} steps, the MuJoCo plant has order "
            f"{plant.order} ({order_note(mj)}); give {plant.order} steps, or leave [afbc] "
            "out to derive it"
        )
    check_input_gain(plant, np.asarray(config.x0, dtype=float))
    return plant


def check_input_gain(plant: MujocoPlant, x0: np.ndarray) -> float:
    """:func:`input_gain` at x0, which must be > 0 (Assumption 4.2).

    Raises:
        ModelError: it is not, with the gear override that flips the actuator.
    """
    gain = input_gain(plant, x0)
    if not gain > 0:
        aid = plant.actuator_id
        gear = gear_of(plant.model, aid)
        what = "x_3 (the motor torque)" if plant.motor is not None else "u"
        if abs(gain) < 1e-12:
            raise ModelError(
                f"actuator {plant.actuator!r} does not accelerate joint {plant.joint!r} at x0 "
                f"(d q''/d {what} = {gain:.3g}): the paper's law needs an input gain g > 0 "
                "(Assumption 4.2); choose another actuator or x0"
            )
        raise ModelError(
            f"actuator {plant.actuator!r} accelerates joint {plant.joint!r} the negative way "
            f"at x0 (d q''/d {what} = {gain:.3g}), but the paper's law needs g > 0 "
            f"(Assumption 4.2); flip the actuator in the spec's [mujoco] table: overrides = "
            f'{{ actuators = [{{ name = "{plant.actuator}", gear = {-gear:g} }}] }}'
        )
    return gain
