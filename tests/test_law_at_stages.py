"""``simulation.law_at = "stages"``: the continuous-time controller on MuJoCo.

The law runs at each of RK4's four stages and the adaptive (and motor) states take RK4's
step, in both engines; the reference is the analytic simulator's "rk4" mode, an RK4 of
the analytic plant (its own equations, not MuJoCo's) with the law at every stage.

Measured (MuJoCo 4.0.1, max gaps over 20 s, ``benchmarks/law_at_stages.py``): Ex. 1
cart-pole (AFBC, input disturbance on, h = 0.01) and Ex. 3 arm with the motor (AFBC, no
noise, h = 0.001) agree to round-off, 1e-16 in the angles, 4e-14 N m in the torque. With
Ex. 3's output noise the loop itself amplifies round-off (a 1e-15 rad change of x0 in the
analytic simulator alone grows to 1e-7 rad by t = 2 s), so the arm is compared without
noise here, and the noise's handling (held over the stages) is checked stage by stage.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np
import pytest

from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core.data import from_data, to_data
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.protocol import LawWrapper
from fuzzyctl.runner import mujoco_plant, mujoco_settings, rollout_mujoco
from fuzzyctl.sim.analytic import simulate
from fuzzyctl.sim.mujoco import simulate_mujoco
from fuzzyctl.sweep.spec import load_sweep

DURATION = 2.0
C = (0.0, 0.5, 0.5, 1.0)  # classical RK4's stage offsets


def _config(name: str, h: float, *overrides: str) -> ExperimentConfig:
    return load_experiment(name, ("simulation.law_at=stages", f"mujoco.timestep={h}",
                                  f"simulation.step={h}", *overrides))


CASES = {
    "cartpole": functools.partial(_config, "ex1_pendulum", 0.01),  # disturbance on
    "arm": functools.partial(_config, "ex3_arm_tracking", 0.001,
                             "simulation.noise_variance=0"),  # with the motor
}


def _analytic_rk4(cfg: ExperimentConfig, duration: float):
    settings = dataclasses.replace(cfg.simulation, duration=duration, mode="rk4")
    return simulate(cfg.build_plant(), cfg.build_controller(), cfg.reference,
                    np.array(cfg.x0), settings)


@pytest.mark.parametrize("case", sorted(CASES))
def test_stages_match_the_analytic_rk4_simulator_in_both_engines(case):
    cfg = CASES[case]()
    analytic = _analytic_rk4(cfg, DURATION)
    runs = {engine: rollout_mujoco(cfg, cfg.build_controller(), duration=DURATION,
                                   engine=engine) for engine in ("compiled", "callback")}
    for engine, traj in runs.items():
        assert traj.success and traj.meta["law_at"] == "stages"
        assert traj.meta["engine"] == engine
        np.testing.assert_array_equal(traj.t, analytic.t)
        assert np.max(np.abs(traj.x - analytic.x)) < 1e-12, engine  # measured <= 4e-14
        assert np.max(np.abs(traj.u - analytic.u)) < 1e-9, engine
        assert np.max(np.abs(traj.adaptive - analytic.adaptive)) < 1e-9, engine
    compiled, callback = runs["compiled"], runs["callback"]
    for name in ("x", "y", "u", "z", "adaptive", "qpos", "actuator_force"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(callback, name))


def test_the_default_sampled_law_is_not_the_continuous_time_one():
    """What the mode changes: with the law once per step (held u, Euler adaptation) the
    cart-pole leaves the analytic RK4 run by far more than round-off."""
    cfg = CASES["cartpole"]()
    steps = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation,
                                                                    law_at="steps"))
    traj = rollout_mujoco(steps, steps.build_controller(), duration=DURATION)
    assert traj.meta["law_at"] == "steps"
    assert np.max(np.abs(traj.x - _analytic_rk4(cfg, DURATION).x)) > 1e-7


class CountingLaw(LawWrapper):
    """A built-in law run as Python (callback engine); records every evaluation."""

    def __init__(self, law) -> None:
        self.law, self.calls = law, []

    def __call__(self, t, x, adaptive, ref):
        out = self.law(t, x, adaptive, ref)
        self.calls.append((t, np.array(x), np.array(adaptive), out))
        return out


def test_four_law_evaluations_per_rk4_step_none_on_extra_forwards():
    def extra_forwards(model, data, k):
        for _ in range(3):  # e.g. a renderer: each fires mjcb_control once more
            mujoco.mj_forward(model, data)
        mujoco.mj_step1(model, data)

    cfg = _config("ex3_arm_tracking", 0.001)  # with the motor and the output noise
    h, motor = 0.001, cfg.mujoco.motor
    runs = []
    for on_step in (None, extra_forwards):
        law = CountingLaw(cfg.build_controller())
        traj = rollout_mujoco(cfg, law, duration=0.1, on_step=on_step, engine="callback")
        steps = len(traj) - 1
        assert traj.success and steps == 100
        assert len(law.calls) == 4 * steps + 1  # four per step, one at the last sample
        for k in range(steps):
            calls = law.calls[4 * k:4 * k + 4]
            assert [c[0] for c in calls] == [k * h + c * h for c in C]
            noise = traj.y[k] - traj.x[k, 0]
            rates = [c[3].adaptive_rate for c in calls]
            torque_rates = [(c[3].u - motor.resistance * c[1][2] - motor.back_emf * c[1][1])
                            / motor.inductance for c in calls]  # Ex. 3's x_3' at the stage
            for s, (_, seen, adaptive, _out) in enumerate(calls):
                if s == 0:  # the sample itself
                    assert seen[0] == traj.y[k]
                    np.testing.assert_array_equal(seen[1:], traj.x[k, 1:])
                    np.testing.assert_array_equal(adaptive, traj.adaptive[k])
                    continue
                previous = calls[s - 1][1]
                # q_s = q_k + c_s h q'_{s-1}, plus the noise drawn at t_k (held)
                assert seen[0] == pytest.approx(
                    traj.x[k, 0] + C[s] * h * previous[1] + noise, abs=1e-15)
                # the motor's own stage, driven by the law's u at the previous stage
                assert seen[2] == pytest.approx(
                    traj.x[k, 2] + C[s] * h * torque_rates[s - 1], abs=1e-12)
                # the adaptive state's own RK4 stage
                np.testing.assert_array_equal(
                    adaptive, traj.adaptive[k] + C[s] * h * rates[s - 1])

            def rk4(y, d):  # y_k + h/6 (d_0 + 2 d_1 + 2 d_2 + d_3)
                return y + h / 6 * (d[0] + 2 * d[1] + 2 * d[2] + d[3])

            np.testing.assert_allclose(traj.adaptive[k + 1], rk4(traj.adaptive[k], rates),
                                       rtol=1e-14, atol=1e-14)
            assert traj.x[k + 1, 2] == pytest.approx(rk4(traj.x[k, 2], torque_rates),
                                                     abs=1e-12)
        assert traj.meta["law_at"] == "stages"
        runs.append(traj)
    plain, forwarded = runs
    for name in ("x", "y", "u", "z", "adaptive", "qpos"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(forwarded, name))
    compiled = rollout_mujoco(cfg, cfg.build_controller(), duration=0.1, engine="compiled")
    for name in ("x", "y", "u", "adaptive"):  # the law in Python at the stages: the same
        np.testing.assert_allclose(getattr(plain, name), getattr(compiled, name),
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize("integrator", ["Euler", "implicit", "implicitfast"])
def test_stages_need_rk4(integrator):
    message = (rf"needs mujoco.integrator = 'RK4', got '{integrator}' \(accepted with "
               r"'stages': RK4; law_at = 'steps' runs with Euler, RK4, implicit and "
               r"implicitfast\)")
    with pytest.raises(ConfigError, match=message):
        load_experiment("ex1_pendulum", ("simulation.law_at=stages",
                                         f"mujoco.integrator={integrator}"))
    # the simulator refuses it too, for a model stepped with another integrator
    cfg = load_experiment("ex1_pendulum", (f"mujoco.integrator={integrator}",))
    settings = dataclasses.replace(mujoco_settings(cfg, duration=0.1), law_at="stages")
    with pytest.raises(ConfigError, match=message):
        simulate_mujoco(mujoco_plant(cfg), cfg.build_controller(), cfg.reference,
                        np.array(cfg.x0), settings)


def test_stages_refuse_a_control_period_and_unknown_values():
    with pytest.raises(ConfigError, match="mujoco.control_period must be unset, got 0.02"):
        load_experiment("ex1_pendulum", ("simulation.law_at=stages",
                                         "mujoco.control_period=0.02"))
    with pytest.raises(ConfigError,
                       match=r"law_at must be one of \['steps', 'stages'\], got 'rk4'"):
        load_experiment("ex1_pendulum", ("simulation.law_at=rk4",))


def test_law_at_is_saved_with_the_config():
    cfg = _config("ex1_pendulum", 0.01)
    data = to_data(cfg)
    assert data["simulation"]["law_at"] == "stages"
    assert from_data(ExperimentConfig, data).simulation.law_at == "stages"
    assert load_experiment("ex1_pendulum").simulation.law_at == "steps"  # the default


def test_law_at_is_a_sweep_axis():
    sweep = load_sweep({"name": "modes", "experiment": "ex1_pendulum", "backend": "mujoco",
                        "controllers": ["afbc"],
                        "grid": {"simulation.law_at": ["steps", "stages"]}})
    assert [load_experiment("ex1_pendulum", run.overrides).simulation.law_at
            for run in sweep.runs] == ["steps", "stages"]


def test_stages_are_refused_for_several_joints_before_a_run():
    with pytest.raises(ConfigError, match="runs one joint's law at RK4's stages; "
                                          "'two_link_arm' has 2 joints"):
        load_experiment("robots/two_link_arm", ("simulation.law_at=stages",
                                                "mujoco.integrator=RK4"))
    cfg = load_experiment("robots/two_link_arm", ("simulation.duration=0.1",))
    settings = tuple(dataclasses.replace(s, law_at="stages") for s in mujoco_settings(cfg))
    with pytest.raises(ConfigError, match="with several joints"):  # the simulator's own check
        simulate_mujoco(mujoco_plant(cfg), cfg.build_controller(), cfg.references,
                        np.array(cfg.x0), settings)
