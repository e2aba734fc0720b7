"""An experiment's MuJoCo model and plant, compiled once per process.

Everything that needs an experiment's MjModel takes it from here: the runner, the checks
and the design of a plant spec (:mod:`fuzzyctl.config.spec`), sweeps and studies. A model is
compiled for its ``[mujoco]`` table (file and its modification time, overrides, the
actuators fuzzyctl adds, step, integrator) and the userdata the compiled engine needs for
the run's ``[simulation]`` (:func:`fuzzyctl.sim.mujoco.userdata_needed`), so a spec's
design and its run share one compiled model.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict

import mujoco

from fuzzyctl.config.experiment import ExperimentConfig, MujocoConfig
from fuzzyctl.errors import ConfigError
from fuzzyctl.plants.mujoco.models import model_path
from fuzzyctl.plants.mujoco.plant import (
    INTEGRATORS,
    JointsPlant,
    MujocoPlant,
    configured_model,
)
from fuzzyctl.sim.analytic import SimulationSettings
from fuzzyctl.sim.disturbance import count_input_terms
from fuzzyctl.sim.mujoco import userdata_needed

_MODELS: OrderedDict[tuple, mujoco.MjModel] = OrderedDict()
_MODELS_KEPT = 32
_MODELS_LOCK = threading.Lock()


def mujoco_table(config: ExperimentConfig) -> MujocoConfig:
    """The experiment's ``[mujoco]`` table.

    Raises:
        ConfigError: it has none."""
    if config.mujoco is None:
        raise ConfigError(
            f"experiment {config.name!r} has no [mujoco] table (model, joint, actuator); add "
            "one to run it on MuJoCo")
    return config.mujoco


def userdata(mj: MujocoConfig, simulation: SimulationSettings) -> int:
    """The userdata slots the compiled engine needs for a run of ``simulation`` on ``mj``."""
    terms = count_input_terms(simulation.disturbances, len(mj.input_disturbance.amplitudes))
    return userdata_needed(mj.motor, terms, mj.integrator, simulation.law_at)


def compile_model(mj: MujocoConfig, simulation: SimulationSettings) -> mujoco.MjModel:
    """``mj``'s MjModel (its overrides, the actuators fuzzyctl adds, step and integrator)
    with the userdata a run of ``simulation`` needs, compiled now."""
    return configured_model(mj, userdata=userdata(mj, simulation))


def model_for(mj: MujocoConfig, simulation: SimulationSettings) -> mujoco.MjModel:
    """:func:`compile_model`, once per process for each (file and its modification time,
    overrides, added actuators, step, integrator, userdata); callers only read it."""
    path = model_path(mj.model)
    stamp = os.stat(path).st_mtime_ns if os.path.exists(path) else None
    added = tuple((j.name, j.actuator_name, j.gear, j.ctrlrange) for j in mj.joints
                  if j.added)
    key = (str(path), stamp, repr(mj.overrides), added, mj.physics_step, mj.integrator,
           userdata(mj, simulation))
    with _MODELS_LOCK:
        model = _MODELS.get(key)
        if model is not None:
            _MODELS.move_to_end(key)
            return model
    model = compile_model(mj, simulation)
    with _MODELS_LOCK:
        _MODELS[key] = model
        while len(_MODELS) > _MODELS_KEPT:
            _MODELS.popitem(last=False)
    return model


def clear_model_cache() -> None:
    """Forget the models :func:`model_for` compiled."""
    with _MODELS_LOCK:
        _MODELS.clear()


def compiled_model(config: ExperimentConfig) -> mujoco.MjModel:
    """The experiment's MjModel with the config's step and integrator and the userdata the
    compiled engine needs: compile it once, pass it as ``model=`` to many rollouts.

    A rollout without ``model=`` takes it from a per-process cache (:func:`cached_model`),
    so sweeps and studies compile each model variant once per worker."""
    return compile_model(mujoco_table(config), config.simulation)


def cached_model(config: ExperimentConfig) -> mujoco.MjModel:
    """:func:`compiled_model`, compiled once per process (:func:`model_for`)."""
    return model_for(mujoco_table(config), config.simulation)


def plant_on(mj: MujocoConfig, model: mujoco.MjModel) -> MujocoPlant | JointsPlant:
    """``mj``'s plant on ``model``, used as it is when it has the table's step and
    integrator, else on a configured copy; a :class:`JointsPlant` for a multi-joint spec."""
    if (mj.integrator in INTEGRATORS and model.opt.timestep == mj.physics_step
            and model.opt.integrator == INTEGRATORS[mj.integrator]):
        if mj.multi:
            return JointsPlant(model, joints=[j.name for j in mj.joints],
                               actuators=[j.actuator_name for j in mj.joints],
                               motors=[j.motor for j in mj.joints])
        return MujocoPlant(model, joint=mj.joint, actuator=mj.actuator, motor=mj.motor)
    return MujocoPlant.from_config(mj, model)  # compiles here, before any callback of ours


def mujoco_plant(config: ExperimentConfig, model: mujoco.MjModel | None = None
                 ) -> MujocoPlant | JointsPlant:
    """The experiment's MuJoCo plant on ``model`` (default: :func:`cached_model`)."""
    mj = mujoco_table(config)
    return plant_on(mj, cached_model(config) if model is None else model)
