"""The paper's law as a policy in fuzzyctl's Gymnasium environment: the same IAE as
``fuzzyctl run``.

The policy is AFBC itself (``config.build_controller("afbc")``): at each step it reads the
measured state and the reference from the observation, returns u as the action, and
integrates its two adapted scalars per step by forward Euler over the control period, as
the testbed's loop does. The environment runs the same loop with the action in the law's
place, so the episode's IAE (minus the sum of the rewards) equals the IAE of
``fuzzyctl.rollout`` (what ``fuzzyctl run`` simulates) to round-off. Needs Gymnasium
(``pip install "fuzzyctl[gym]"``).

    python examples/gym_paper_law.py [--quick] [--experiment ex1_pendulum]
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import fuzzyctl
import fuzzyctl.envs.gym  # registers the ids: fuzzyctl/Ex1Pendulum-v0, ...


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 s instead of 20 s")
    parser.add_argument("--experiment", default="ex1_pendulum",
                        help="a shipped experiment with a [mujoco] table")
    args = parser.parse_args()
    overrides = (f"simulation.duration={3.0 if args.quick else 20.0}",)
    env = gym.make(fuzzyctl.envs.gym.env_id(args.experiment), overrides=overrides)
    config = env.unwrapped.config
    law = config.build_controller("afbc")
    n, period = law.order, env.unwrapped.period
    adaptive = law.initial_adaptive_state()
    obs, info = env.reset()
    total, steps = 0.0, 0
    while True:
        out = law(info["t"], obs[:n], adaptive, obs[n:])  # measured x, [y_m, y_m', ...]
        obs, reward, terminated, truncated, info = env.step([out.u])
        adaptive = adaptive + period * out.adaptive_rate  # the loop's forward Euler
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    episode = env.unwrapped.trajectory()
    env_iae = fuzzyctl.compute_metrics(episode)["iae"]
    run = fuzzyctl.rollout(config, backend="mujoco")  # what `fuzzyctl run` simulates
    run_iae = fuzzyctl.compute_metrics(run)["iae"]
    print(f"{env.spec.id}: {steps} steps of {period:g} s, engine {info['engine']}")
    print(f"IAE through the environment (-sum of rewards): {-total:.12g}")
    print(f"IAE of the environment's trajectory:          {env_iae:.12g}")
    print(f"IAE of fuzzyctl run (rollout):                {run_iae:.12g}")
    print(f"relative difference: {abs(env_iae - run_iae) / run_iae:.3g}")
    env.close()


if __name__ == "__main__":
    main()
