"""From an experiment file to a run that can run: read, design, validate.

Three explicit steps, each in one place:

1. :func:`fuzzyctl.config.experiment.read_experiment_data` reads the file (and ``--set``
   overrides apply to its data); nothing is compiled.
2. :func:`design` derives what a plant spec leaves to its MuJoCo model: a missing or
   partial ``[afbc]`` (:mod:`fuzzyctl.config.robot_spec`), ``joints = "actuated"`` and each
   joint's design (:mod:`fuzzyctl.config.joint_spec`). It compiles the model through the
   per-process cache the run then uses (:mod:`fuzzyctl.config.model_cache`), and compiles nothing
   for an experiment whose design is complete (the paper's examples).
3. :func:`check_run` makes every check that can be made before a run starts (the plant,
   x0, the controller's order, disturbances, memory), so that a results folder is only
   made for a run that can run.

:func:`load_experiment` is 1 and 2 and the typed config; :func:`check_spec` is
``fuzzyctl check``. A sweep designs its base file once (:func:`designed_data`), so every
run of it keeps that one design while its axes change the robot.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from fuzzyctl.config.camera import check_camera
from fuzzyctl.config.experiment import ExperimentConfig, experiment_path, read_experiment_data
from fuzzyctl.config.joint_spec import check_joints, complete_joints, validate_joints
from fuzzyctl.config.model_cache import mujoco_plant
from fuzzyctl.config.robot_check import check_spec as check_joint_spec
from fuzzyctl.config.robot_spec import (
    SpecReport,
    check_timing,
    complete_experiment_data,
    validate_joint,
)
from fuzzyctl.config.toml import apply_overrides
from fuzzyctl.core.data import from_data
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws import controllers
from fuzzyctl.plants.mujoco.plant import JointsPlant, MujocoPlant
from fuzzyctl.sim.analytic import check_samples
from fuzzyctl.sim.disturbance import check as check_disturbances


def design(data: Mapping[str, Any]) -> dict[str, Any]:
    """An experiment's data with everything its plant spec leaves to the model derived
    (module docstring, step 2); complete data is returned as it is, nothing compiled.

    Raises:
        ConfigError: no [mujoco] table to derive from, steps of the wrong count.
        ModelError: the model cannot be loaded, or a joint or actuator does not fit.
    """
    table = data.get("mujoco")
    if isinstance(table, Mapping) and "joints" in table:
        return complete_joints(data)
    return complete_experiment_data(data)


def designed_data(name_or_path: str | Path) -> dict[str, Any]:
    """An experiment file's data, designed as the file is written (:func:`design`)."""
    return design(read_experiment_data(name_or_path))


def load_experiment(name_or_path: str | Path,
                    overrides: str | tuple[str, ...] | list[str] = ()) -> ExperimentConfig:
    """Read, override (``section.key=value``; one string is one override), design and
    validate an experiment.

    The design follows the overrides, so ``--set`` changes to the model (joint, motor,
    actuator limits) shape the derived controller.
    """
    if isinstance(overrides, str):
        overrides = (overrides,)
    data = apply_overrides(read_experiment_data(name_or_path), tuple(overrides))
    return from_data(ExperimentConfig, design(data))


def validate_mujoco(config: ExperimentConfig) -> MujocoPlant | JointsPlant:
    """Every check of a MuJoCo run of ``config`` on the plant the run will use (its cached
    model: no recompile); the plant if it passes.

    Raises:
        ConfigError: no [mujoco] table, inconsistent steps, x0 or [afbc] of the wrong order.
        ModelError: model, joint or actuator problems, or an input gain d q''/d u <= 0.
    """
    plant = mujoco_plant(config)
    check_timing(config, plant)
    if config.multi:
        return validate_joints(config, plant)
    return validate_joint(config, plant)


def check_run(config: ExperimentConfig, backend: str,
              controller: controllers.Controller = None) -> None:
    """Every check of a run of ``config`` on ``backend`` that can be made before it starts:
    the controller, the plant and x0 (analytic: their orders; MuJoCo:
    :func:`validate_mujoco` and the video's camera), the disturbances (bodies, states,
    periods), and the memory its trajectory will take.

    Raises:
        ConfigError, ModelError: the message names what to change.
    """
    law = config.build_controller(controller)
    model = None
    if backend == "mujoco":
        plant = validate_mujoco(config)
        order, step = plant.order, plant.timestep
        extra = plant.model.nq + 3  # qpos, contacts, limits, actuator force
        model = plant.model
        if config.video.camera:  # the video's camera, named before a results folder
            check_camera(model, config.video.camera)
    else:
        analytic = config.build_plant()
        order, step, extra = analytic.order, config.simulation.step, 0
        check_samples(config.simulation)
        if len(config.x0) != order:
            raise ConfigError(
                f"x0 has {len(config.x0)} {'entry' if len(config.x0) == 1 else 'entries'} "
                f"{list(config.x0)}, the {config.plant} plant "
                f"has {order} states; give x0 = [{', '.join(analytic.state_names)}]"
            )
    if law.order != order:
        raise ConfigError(
            f"the {controllers.label(controller or config.controller)} controller is "
            f"designed for order {law.order}, the {backend} plant of {config.name!r} has "
            f"order {order}; use another controller or plant"
        )
    check_disturbances(config.simulation.disturbances, h=step, order=order, model=model)
    check_memory(config.simulation.duration, step, 5 + 2 * order + law.n_adapted + extra)


def check_spec(name_or_path: str | Path, overrides: tuple[str, ...] = ()) -> SpecReport:
    """Load and validate a spec for MuJoCo without running it; report what was derived
    (``fuzzyctl check``).

    Raises:
        ConfigError, ModelError: the first problem found, saying what to change.
    """
    path = experiment_path(name_or_path)
    raw = apply_overrides(read_experiment_data(path), overrides)
    config = from_data(ExperimentConfig, design(raw))
    plant = validate_mujoco(config)
    name = (f"robots/{path.stem}" if path.parent.name == "robots" and config.multi
            else str(name_or_path))
    if config.multi:
        return check_joints(path, name, config, raw, plant)
    return check_joint_spec(path, name, config, raw, plant)


def check_memory(duration: float, step: float, floats_per_sample: int) -> None:
    """Refuse a horizon whose trajectory cannot fit in the memory available now.

    The estimate counts the trajectory twice (the simulator's log and the saved copy).
    """
    samples = int(round(duration / step)) + 1
    need = 2 * 8 * samples * floats_per_sample
    available = _available_memory()
    if available is not None and need > available:
        raise ConfigError(
            f"simulation.duration {duration:g} s at a step of {step:g} s is {samples:.3g} "
            f"samples, whose trajectory needs about {_bytes(need)} of memory; "
            f"{_bytes(available)} is available: shorten the duration (--duration) or "
            "lengthen the step (--step)"
        )


def _available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux: MemAvailable), or None."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def _bytes(count: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if count < 1024 or unit == "TiB":
            return f"{count:.3g} {unit}"
        count /= 1024
    raise AssertionError  # unreachable
