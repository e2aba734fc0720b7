"""Experiment files: validation, overrides, and every shipped file loads."""

import pytest

from fuzzyctl.config.experiment import ExperimentConfig, available_experiments, read_experiment_data
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.config.toml import apply_overrides, parse_override
from fuzzyctl.core.data import from_data, to_data
from fuzzyctl.errors import ConfigError


@pytest.mark.parametrize("name", available_experiments())
def test_every_shipped_experiment_loads_and_round_trips(name):
    cfg = load_experiment(name)
    assert cfg.name == name
    again = from_data(ExperimentConfig, to_data(cfg))
    assert again == cfg
    for controller in cfg.available_controllers():
        assert cfg.build_controller(controller).order == cfg.build_plant().order


def test_paper_values_are_in_the_configs():
    assert load_experiment("ex2_tracking").paper.iae == 91.15
    assert load_experiment("ex3_arm_regulation").paper.iae == 6.88
    ex1 = load_experiment("ex1_pendulum")
    assert [s.k for s in ex1.afbc.steps] == [8.0, 4.0]
    assert ex1.afbc.steps[1].rate_psi == 70.0 and ex1.iafc.gamma_f == 50.0


def test_unknown_key_names_it_and_the_allowed_keys():
    with pytest.raises(ConfigError, match=r"unknown key simulation\.stepp; allowed keys here: "
                                          r".*duration.*step"):
        load_experiment("ex1_pendulum", ("simulation.stepp=0.1",))
    with pytest.raises(ConfigError, match=r"unknown key afbc\.steps\[1\]\.kk"):
        load_experiment("ex1_pendulum", ("afbc.steps.1.kk=2",))
    with pytest.raises(ConfigError, match=r"unknown key plant_params\.mass"):
        load_experiment("ex1_pendulum", ("plant_params.mass=2",))


def test_ill_typed_values_name_the_key():
    with pytest.raises(ConfigError, match=r"simulation\.duration must be a number, got 'long'"):
        load_experiment("ex1_pendulum", ('simulation.duration="long"',))
    with pytest.raises(ConfigError, match=r"afbc\.steps\[1\]\.fuzzy must be true or false"):
        load_experiment("ex1_pendulum", ("afbc.steps.1.fuzzy=1",))
    with pytest.raises(ConfigError, match=r"simulation\.mode must be one of \['rk4', 'zoh'\]"):
        load_experiment("ex1_pendulum", ('simulation.mode="euler"',))
    with pytest.raises(ConfigError, match="gamma must be finite and > 0"):
        load_experiment("ex1_pendulum", ("afbc.steps.1.gamma=0",))
    with pytest.raises(ConfigError, match="lam must be finite and > 0"):
        load_experiment("ex1_pendulum", ("afbc.steps.1.lam=-1",))
    with pytest.raises(ConfigError, match="unknown controller 'pid'"):
        load_experiment("ex1_pendulum", ('controller="pid"',))


def test_overrides_reach_nested_lists_and_do_not_touch_the_original():
    data = read_experiment_data("ex2_tracking")
    overrides = ("afbc.steps.0.k=6.5", "simulation.seed=9", "afbc.feedforward=true")
    out = apply_overrides(data, overrides)
    assert out["afbc"]["steps"][0]["k"] == 6.5 and data["afbc"]["steps"][0]["k"] == 4.0
    assert out["simulation"]["seed"] == 9 and out["afbc"]["feedforward"] is True
    with pytest.raises(ConfigError, match="index 7 outside 0..1"):
        apply_overrides(data, ("afbc.steps.7.k=1",))
    with pytest.raises(ConfigError, match="must look like section.key=value"):
        parse_override("afbc.steps")
    assert parse_override("name=hello") == (["name"], "hello")
