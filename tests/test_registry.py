"""Laws registered by name (fuzzyctl.laws.registry): a law from a file outside the package
runs in both simulators, a sweep (spawned workers) and the Gymnasium environment, with
nothing in fuzzyctl edited; the registered run equals the run of the same law object."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

import fuzzyctl
from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.experiment import experiments_dir
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.registry import builtin_names, law_entry, law_names, register_law

LAWS_FILE = '''
import numpy as np
from numba import njit

import fuzzyctl
from fuzzyctl.laws.kernel import CompiledLaw
from fuzzyctl.laws.protocol import LawOutput


@njit(cache=True)
def pd_kernel(params, t, x, adaptive, ref, rate, z):
    z[0] = x[0] - ref[0]
    z[1] = x[1] - ref[1]
    return -params[0] * z[0] - params[1] * z[1]


class PD:
    def __init__(self, kp, kd):
        self.params = np.array([float(kp), float(kd)])
        self.order, self.n_adapted = 2, 0

    def initial_adaptive_state(self):
        return np.zeros(0)

    def kernel(self):
        return CompiledLaw(pd_kernel, self.params)

    def __call__(self, t, x, adaptive, ref):
        z = np.empty(2)
        u = pd_kernel(self.params, float(t), np.asarray(x, float), np.zeros(0),
                      np.asarray(ref, float), np.zeros(0), z)
        return LawOutput(float(u), np.zeros(0), z)


def build(config, kp=100.0, kd=20.0):
    return PD(kp, kd)


fuzzyctl.register_law("pd_registered", build, description="PD, registered from a file")
'''


@pytest.fixture(scope="module")
def experiment(tmp_path_factory) -> Path:
    """Ex. 1 with the PD of a file beside it, by name."""
    folder = tmp_path_factory.mktemp("own_law")
    (folder / "my_laws.py").write_text(textwrap.dedent(LAWS_FILE))
    text = (experiments_dir() / "ex1_pendulum.toml").read_text()
    text = text.replace('controller = "afbc"', 'controller = "pd_registered"\n'
                        'laws = ["my_laws.py"]', 1)  # beside the experiment file
    path = folder / "ex1_pd.toml"
    path.write_text(text + "\n[controller_options]\nkp = 90.0\nkd = 18.0\n")
    return path


def test_the_built_ins_are_registered_in_their_own_modules():
    assert builtin_names() == ("afbc", "iafc", "ideal")
    assert builtin_names() == fuzzyctl.CONTROLLERS
    assert law_entry("afbc").build.__module__ == "fuzzyctl.laws.afbc"
    assert law_entry("iafc").table == "iafc"


def test_a_registered_law_runs_on_both_simulators_as_the_law_object_does(experiment):
    config = load_experiment(experiment)
    assert "pd_registered" in law_names()
    law = config.build_controller()
    assert type(law).__name__ == "PD" and list(law.params) == [90.0, 18.0]
    for backend in ("analytic", "mujoco"):
        by_name = fuzzyctl.rollout(config, backend=backend)
        by_object = fuzzyctl.rollout(config, backend=backend, controller=law)
        assert by_name.success and by_name.meta["engine"] == "compiled"
        assert np.array_equal(by_name.y, by_object.y)
        assert np.array_equal(by_name.u, by_object.u)
    assert "pd_registered" in config.available_controllers()


def test_a_registered_law_runs_in_a_sweep_of_spawned_workers(experiment, tmp_path):
    sweep = tmp_path / "pd.toml"
    sweep.write_text(f'experiment = "{experiment}"\ncontrollers = ["pd_registered"]\n'
                     'backend = "mujoco"\noverrides = ["simulation.duration=3.0"]\n'
                     '[grid]\n"controller_options.kp" = [60.0, 120.0]\n')
    from fuzzyctl.sweep.spec import load_sweep

    result = fuzzyctl.run_sweep(load_sweep(sweep), tmp_path / "out", workers=2,
                                progress=False, pool="processes")
    # both ran in the workers (a PD may not pass the verdict: that is not the point here)
    assert result.counts["failed"] == 0 and len(result.rows) == 2, result.rows
    iae = sorted(float(r["iae"]) for r in result.rows)
    assert iae[0] < iae[1]  # the two gains give two runs


def test_a_registered_law_drives_the_gymnasium_environment(experiment):
    pytest.importorskip("gymnasium")
    from fuzzyctl.envs.gym import FuzzyctlEnv

    env = FuzzyctlEnv(str(experiment), overrides=("simulation.duration=2.0",))
    law = env.config.build_controller("pd_registered")
    obs, info = env.reset()
    while True:
        out = law(info["t"], obs[:2], np.zeros(0), obs[2:])
        obs, reward, terminated, truncated, info = env.step([out.u])
        if terminated or truncated:
            break
    episode = compute_metrics(env.trajectory())["iae"]
    config = load_experiment(experiment, ("simulation.duration=2.0",))
    run = compute_metrics(fuzzyctl.rollout(config, backend="mujoco"))["iae"]
    assert episode == pytest.approx(run, rel=1e-9)


def test_bad_registrations_are_refused_saying_why():
    with pytest.raises(ConfigError, match="identifier"):
        register_law("not a name", lambda config: None)
    with pytest.raises(ConfigError, match="registered already"):
        register_law("afbc", lambda config: None)
    with pytest.raises(ConfigError, match="available: afbc, iafc, ideal"):
        law_entry("no_such_law")
    config = load_experiment("robots/dmc_cartpole")
    with pytest.raises(ConfigError, match="no ideal controller"):
        config.build_controller("ideal")
