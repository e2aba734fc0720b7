"""The Gymnasium environment (fuzzyctl.envs.gym): Gymnasium's own checker, the observation
against hand-computed values, rewards that add up to minus the IAE, stops, the control
limit, rendering, and the paper's law through the environment giving the run's IAE."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fuzzyctl.envs.gym as gym_env
from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
SHORT = ("simulation.duration=0.5",)
A = math.pi / 30  # Ex. 1: y_m = (pi/30) sin t
H = 0.01  # Ex. 1's step and control period


def test_every_shipped_experiment_and_robot_has_an_id():
    assert gym_env.env_id("ex1_pendulum") == "fuzzyctl/Ex1Pendulum-v0"
    assert gym_env.env_id("robots/dmc_cartpole") == "fuzzyctl/DmcCartpole-v0"
    for name in ("ex1_pendulum", "ex3_arm_tracking", "robots/geared_arm"):
        ident = gym_env.env_id(name)
        assert ident in gym_env.ENV_IDS and gym.spec(ident).kwargs == {"experiment": name}


@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
def test_gymnasiums_checker_passes(backend):
    env = gym.make("fuzzyctl/Ex1Pendulum-v0", backend=backend, overrides=SHORT,
                   render_mode="rgb_array")
    check_env(env.unwrapped)  # raises on any failed check
    env.close()


def test_the_observation_is_the_measured_state_and_the_reference():
    env = gym_env.FuzzyctlEnv("ex1_pendulum", overrides=SHORT)
    obs, info = env.reset()
    # x0 = (-pi/60, 0), no noise in Ex. 1; [y_m, y_m', y_m''] at t = 0
    np.testing.assert_allclose(obs, [-math.pi / 60, 0.0, 0.0, A, 0.0], atol=1e-15)
    assert info["t"] == 0 and info["error"] == pytest.approx(-math.pi / 60)
    assert env.observation_space.contains(obs) and env.action_space.shape == (1,)
    obs, _, _, _, info = env.step([0.0])
    assert info["t"] == pytest.approx(H)
    np.testing.assert_allclose(obs[2:], [A * math.sin(H), A * math.cos(H), -A * math.sin(H)],
                               rtol=1e-14)
    # with noise: x_1 + one N(0, variance) draw of the seed's generator, the rest exact
    noisy = gym_env.FuzzyctlEnv("ex1_pendulum", overrides=(*SHORT,
                                                           "simulation.noise_variance=0.01"))
    obs, info = noisy.reset(seed=7)
    draw = np.random.default_rng(7).normal(0.0, 0.1)
    assert obs[0] == pytest.approx(-math.pi / 60 + draw, abs=1e-15) and obs[1] == 0.0
    assert info["error"] == pytest.approx(-math.pi / 60)  # the error is the true one


def pd_policy(obs: np.ndarray) -> list[float]:
    return [-100.0 * (obs[0] - obs[2]) - 20.0 * (obs[1] - obs[3])]


def test_rewards_add_up_to_minus_the_iae_and_the_horizon_truncates():
    env = gym_env.FuzzyctlEnv("ex1_pendulum", overrides=SHORT)
    obs, _ = env.reset()
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, _ = env.step(pd_policy(obs))
        assert reward <= 0 and not terminated
        total, steps = total + reward, steps + 1
        if truncated:
            break
    assert steps == 50  # 0.5 s of 0.01 s periods
    traj = env.trajectory()
    assert traj.success and len(traj) == 51 and traj.t[-1] == pytest.approx(0.5)
    e = np.abs(traj.x[:, 0] - A * np.sin(traj.t))  # the error, from the hand formula
    assert -total == pytest.approx(float(np.sum((e[1:] + e[:-1]) / 2) * H), rel=1e-12)
    assert -total == pytest.approx(compute_metrics(traj)["iae"], rel=1e-12)
    with pytest.raises(RuntimeError, match="the episode has ended"):
        env.step([0.0])


def test_a_fallen_pole_terminates_and_the_control_limit_clips():
    env = gym_env.FuzzyctlEnv("ex1_pendulum", overrides=(*SHORT, "simulation.control_limit=50"))
    obs, _ = env.reset()
    for _ in range(50):
        obs, _, terminated, truncated, info = env.step([1e3])  # clipped to 50 N
        if terminated:
            break
    assert terminated and not truncated and "left" in info["message"]
    assert env.observation_space.contains(obs)  # the last observation before the stop
    traj = env.trajectory()
    assert not traj.success and np.all(traj.u[:-1] == 50.0)
    assert compute_metrics(traj)["status"] == "failed"


def test_render_gives_the_video_frame_and_is_refused_without_a_model():
    env = gym_env.FuzzyctlEnv("ex1_pendulum", overrides=SHORT, render_mode="rgb_array",
                              width=160, height=120)
    env.reset()
    env.step([0.0])
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (120 + 48, 160, 3)  # + the strip
    assert frame.std() > 5  # not blank
    with pytest.raises(ConfigError, match="render_mode 'rgb_array' is not available for "
                                          "'ex2_tracking'"):
        gym_env.FuzzyctlEnv("ex2_tracking", overrides=SHORT, render_mode="rgb_array")


def test_the_paper_law_through_the_environment_gives_the_runs_iae():
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "gym_paper_law.py"),
                           "--quick"], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]

    def number(label: str) -> float:
        found = re.search(label + r":\s+([0-9.e+-]+)", done.stdout)
        assert found, done.stdout
        return float(found.group(1))

    run = number(r"IAE of fuzzyctl run \(rollout\)")
    assert 0.004 < run < 0.182  # as tests/test_examples.py bounds Ex. 1 over 3 s
    assert number(r"IAE through the environment \(-sum of rewards\)") == pytest.approx(
        run, rel=1e-10)
    assert number("IAE of the environment's trajectory") == pytest.approx(run, rel=1e-10)
