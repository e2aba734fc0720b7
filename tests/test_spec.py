"""The explicit steps from a file to a run (fuzzyctl.config.spec): reading compiles nothing, the
design compiles a plant spec's model once, through the cache the run then uses, and that
cache tells apart models that differ only in the actuators fuzzyctl adds."""

from __future__ import annotations

import numpy as np
import pytest

import fuzzyctl.plants.mujoco.plant
from fuzzyctl.config.experiment import ExperimentConfig, read_experiment_data
from fuzzyctl.config.model_cache import cached_model, clear_model_cache, mujoco_plant
from fuzzyctl.config.spec import design, load_experiment
from fuzzyctl.core.data import from_data


@pytest.fixture
def compiles(monkeypatch):
    """The number of MJCF compilations since the fixture was made (the cache emptied)."""
    clear_model_cache()
    count = [0]
    real = fuzzyctl.plants.mujoco.plant.compile_spec

    def counted(spec):
        count[0] += 1
        return real(spec)

    monkeypatch.setattr(fuzzyctl.plants.mujoco.plant, "compile_spec", counted)
    yield count
    clear_model_cache()


def test_reading_a_plant_spec_compiles_nothing(compiles):
    data = read_experiment_data("robots/jaco_arm")  # six joints, every [afbc] left out
    assert "afbc" not in data["mujoco"]["joints"][0]
    config = load_experiment("ex1_pendulum")  # a complete design: nothing to derive
    assert design(read_experiment_data("ex1_pendulum")) == read_experiment_data("ex1_pendulum")
    assert config.mujoco is not None
    assert compiles[0] == 0


def test_the_design_and_the_run_share_one_compiled_model(compiles):
    config = load_experiment("robots/geared_arm")  # no [afbc]: derived from the model
    assert compiles[0] == 1
    assert len(config.afbc.steps) == 3  # the motor's order, from the derived design
    plant = mujoco_plant(config)  # what rollout_mujoco and check_run use
    assert compiles[0] == 1
    assert plant.model is cached_model(config)


def test_a_multi_joint_design_compiles_once_and_the_run_reuses_it(compiles):
    config = from_data(ExperimentConfig, design(read_experiment_data("robots/dmc_reacher")))
    assert compiles[0] == 1  # joints = "actuated" expanded and designed on one model
    mujoco_plant(config)
    assert compiles[0] == 1


def test_models_that_differ_only_in_an_added_actuator_are_cached_apart(compiles):
    nominal = load_experiment("robots/jaco_arm")
    weaker = load_experiment("robots/jaco_arm", ("mujoco.joints.0.ctrlrange=[-5.0, 5.0]",))
    first, second = cached_model(nominal), cached_model(weaker)
    # the actuator fuzzyctl adds on joint 1 has the ctrlrange each spec gives it
    assert np.array_equal(first.actuator_ctrlrange[0], [-30.0, 30.0])
    assert np.array_equal(second.actuator_ctrlrange[0], [-5.0, 5.0])
