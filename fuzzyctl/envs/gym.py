"""Gymnasium environments for every experiment and plant spec (``pip install
"fuzzyctl[gym]"``).

Importing this module registers one id per shipped experiment and robot
(:func:`register_envs`): ``fuzzyctl/Ex1Pendulum-v0``, ``fuzzyctl/Ex3ArmTracking-v0``,
``fuzzyctl/DmcCartpole-v0`` (``robots/dmc_cartpole``), ...; any other experiment file
or plant spec is ``FuzzyctlEnv("path/to/spec.toml")``::

    import gymnasium as gym
    import fuzzyctl.envs.gym  # registers the ids

    env = gym.make("fuzzyctl/Ex1Pendulum-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

One ``step`` is one control period of the experiment's closed loop, run by the same
simulators and engines as ``fuzzyctl run`` (:class:`fuzzyctl.sim.mujoco.MujocoRun`,
:class:`fuzzyctl.sim.analytic.AnalyticRun`) with the action in place of the law: the
measurement noise, the input disturbance, the motor, the control limit and the stops are
the run's, so a policy that computes the paper's law from the observations gets the
trajectory and the IAE of ``fuzzyctl run`` (``examples/gym_paper_law.py``).

=====================  ==========================================================
observation index      what (n = the experiment's order, r = max(n, 2))
=====================  ==========================================================
0 .. n-1               the measured state: x_1 + measurement noise, x_2 .. x_n (the
                       joint position and velocity, and with a motor its torque)
n .. n+r               the reference y_m, y_m', ..., y_m^(r) at the sample's time
=====================  ==========================================================

The action is the actuator command u (N, N m, or V with a motor), one number, held over
the period and clipped to ``simulation.control_limit`` as the run clips it. The reward is
minus the integral of |x_1 - y_m| (the true output) over the period, trapezoids on the
physics steps, so the rewards of a whole episode add up to minus the run's IAE.
``terminated``: the run stopped (a divergence, a joint outside the model's bounds; the
observation is then the last one before the stop); ``truncated``: the horizon
(``simulation.duration``) is reached. ``env.unwrapped.trajectory()`` is the episode as a
:class:`fuzzyctl.Trajectory` (for ``compute_metrics``, plots, videos). ``reset(seed=s)``
draws the measurement noise from seed s (default: the experiment's seed).
``render_mode="rgb_array"`` gives the frame :func:`fuzzyctl.outputs.render.render_video` would
draw at the current sample (experiments with a MuJoCo model).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as exc:  # an optional dependency
    raise ImportError('fuzzyctl.envs.gym needs Gymnasium: pip install "fuzzyctl[gym]"') from exc

from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.laws.protocol import LawOutput

#: The namespace of the registered ids.
NAMESPACE = "fuzzyctl"


class CommandLaw:
    """The "law" of an environment: u is the action, written into ``command`` before each
    control period; compiled (:class:`fuzzyctl.laws.kernel.CommandKernel`) like any law."""

    def __init__(self, order: int) -> None:
        self.order, self.n_adapted = order, 0
        self.command = np.zeros(1)

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)

    def kernel(self):
        from fuzzyctl.laws.kernel import CommandKernel

        return CommandKernel(self.command)

    def __call__(self, t, x, adaptive, ref) -> LawOutput:
        return LawOutput(float(self.command[0]), np.zeros(0), np.full(self.order, np.nan))


def _reference_bounds(reference, count: int) -> np.ndarray:
    """|y_m^(j)| <= |offset| [j = 0] + sum_k |a_k| w_k^j, j = 0..count-1."""
    a = np.abs(np.asarray(reference.amplitudes, dtype=float))
    w = np.abs(np.asarray(reference.frequencies, dtype=float))
    bounds = [(abs(reference.offset) if j == 0 else 0.0) + float(np.sum(a * w**j))
              for j in range(count)]
    return np.array(bounds) * (1 + 1e-9) + 1e-12  # sin's rounding stays inside


def _largest_offsets(plan, order: int) -> np.ndarray:
    """The largest |offset| the output disturbances (the measurement noise among them) add
    to each measured state over the run: the run's own draws, every sample."""
    from fuzzyctl.sim.disturbance import ENTRY, OUTPUT, measurement

    out, largest = np.zeros(order), np.zeros(order)
    if np.any(plan.disturbances.rows[:, ENTRY] == OUTPUT):
        for k in range(plan.steps + 1):
            measurement(plan.disturbances, k, k * plan.h, out)
            np.maximum(largest, np.abs(out), out=largest)
    return largest


class FuzzyctlEnv(gym.Env):
    """A fuzzyctl experiment or plant spec as a Gymnasium environment (module docstring).

    Args:
        experiment: an experiment name (``ex1_pendulum``, ``robots/dmc_cartpole``) or a
            path to an experiment file or plant spec.
        backend: "mujoco" (default where the experiment has a [mujoco] table) or
            "analytic".
        overrides: ``--set`` strings applied to the experiment (``("simulation.duration=5",)``).
        engine: the MuJoCo engine ("compiled", the default, or "callback").
        render_mode: None or "rgb_array".
        width, height: the rendered view's size in pixels (the plot strip goes below it).

    Raises:
        ConfigError: an unknown experiment or backend, a render mode the experiment cannot
            give (no MuJoCo model), or any check ``fuzzyctl run`` makes before a run.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, experiment: str = "ex1_pendulum", *, backend: str | None = None,
                 overrides: tuple[str, ...] = (), engine: str | None = None,
                 render_mode: str | None = None, width: int = 320,
                 height: int = 240) -> None:
        from fuzzyctl.config.spec import check_run, load_experiment
        from fuzzyctl.runner import check_backend

        self.config = config = load_experiment(experiment, tuple(overrides))
        self.backend = backend or ("mujoco" if config.mujoco is not None else "analytic")
        check_backend(config, self.backend)
        renderable = config.mujoco is not None
        self.metadata = {**self.metadata, "render_modes": ["rgb_array"] if renderable else []}
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode {render_mode!r} is not available for {config.name!r}; "
                f"available: {self.metadata['render_modes'] or 'none (no MuJoCo model)'}")
        self.render_mode, self.engine, self.size = render_mode, engine, (width, height)
        if self.backend == "mujoco":
            from fuzzyctl.runner import mujoco_plant

            order = mujoco_plant(config).order
        else:
            order = config.build_plant().order
        self.law = CommandLaw(order)
        check_run(config, self.backend, self.law)  # orders, x0, the MuJoCo side, memory
        self._run = self._new_run(config.simulation.seed)  # the spaces come from its plan
        plan = self._run.plan
        self.period = plan.substeps * plan.h
        self.metadata["render_fps"] = max(1, round(1.0 / self.period))
        n_ref = self._run.st.ref.shape[0]
        state = np.array(plan.state_bound, dtype=float) + _largest_offsets(plan, order)
        high = np.concatenate([state, _reference_bounds(config.reference, n_ref)])
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)
        limit = min(plan.control_limit, plan.control_bound)
        self.action_space = spaces.Box(-limit, limit, shape=(1,), dtype=np.float64)
        self._obs: np.ndarray | None = None

    # ------------------------------------------------------------------ the loop

    def _new_run(self, seed: int):
        from fuzzyctl.runner import with_cli_settings

        config = with_cli_settings(self.config, seed=seed)
        meta = {"experiment": config.name, "controller": "gymnasium", "backend": self.backend}
        if self.backend == "mujoco":
            from fuzzyctl.runner import mujoco_plant, mujoco_settings
            from fuzzyctl.sim.mujoco import MujocoRun

            return MujocoRun(mujoco_plant(config), self.law, config.reference,
                             np.array(config.x0, dtype=float), mujoco_settings(config),
                             engine=self.engine, meta=meta)
        from fuzzyctl.sim.analytic import AnalyticRun

        return AnalyticRun(config.build_plant(), self.law, config.reference,
                           np.array(config.x0, dtype=float), config.simulation, meta=meta)

    def _observe(self) -> tuple[np.ndarray, float]:
        seen, ref, true = self._run.measurement()
        return np.concatenate([seen, ref]), float(true[0] - ref[0])

    def _info(self, error: float) -> dict[str, Any]:
        run = self._run
        return {"t": run.k * run.plan.h, "error": error, "engine": run.meta["engine"]}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._run = self._new_run(self.config.simulation.seed if seed is None else seed)
        self._obs, self._error = self._observe()
        return self._obs.copy(), self._info(self._error)

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        run = self._run
        if not self._running() or run.k >= run.plan.steps:
            raise RuntimeError("the episode has ended (terminated or truncated): call reset()")
        u = np.asarray(action, dtype=float).reshape(-1)
        if u.shape != (1,):
            raise ValueError(f"the action is one number (the actuator command), got shape "
                             f"{np.shape(action)}")
        self.law.command[0] = u[0]
        k0, h, steps = run.k, run.plan.h, run.plan.steps
        k1 = min(k0 + run.plan.substeps, steps)
        running = run.advance(k1)
        done = run.k  # samples recorded: 0 .. done - 1
        errors = np.abs(run.log.x[k0:done, 0] - run.log.y_m[k0:done])
        if running:
            self._obs, self._error = self._observe()
            errors = np.append(errors, abs(self._error))
        area = h * (np.sum(errors) - 0.5 * (errors[0] + errors[-1])) if errors.size > 1 else 0.0
        terminated = not running
        truncated = running and run.k >= steps
        if truncated:  # the last sample, as the run records it (u held)
            run.advance(steps + 1)
        info = self._info(self._error)
        if terminated:
            info["message"] = self.trajectory().message
        return self._obs.copy(), -float(area), terminated, truncated, info

    def trajectory(self):
        """The episode so far as a :class:`fuzzyctl.Trajectory` (its samples up to the last
        one recorded; ``success`` as the run's)."""
        try:
            return self._run.result()
        except DivergenceError as exc:
            return exc.trajectory

    # ------------------------------------------------------------------ rendering

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the environment with "
                            "render_mode='rgb_array'")
            return None
        from fuzzyctl.outputs.render import render_frame
        from fuzzyctl.runner import cached_model

        traj = self._now()
        width, height = self.size
        return render_frame(traj, cached_model(self.config), joint=self.config.mujoco.joint,
                            width=width, height=height)

    def _now(self):
        """The episode so far with the current sample appended (what the agent sees)."""
        run = self._run
        traj = self.trajectory()
        if not self._running() and len(traj):  # ended: the last recorded sample is current
            return traj
        seen, ref, true = run.measurement()
        row = {"t": [run.k * run.plan.h], "x": [true], "y": [seen[0]], "y_m": [ref[0]],
               "u": [self.law.command[0]], "z": [np.full(true.shape[0], np.nan)],
               "adaptive": np.zeros((1, 0))}
        if traj.qpos is not None:
            row |= {"qpos": [run.data.qpos.copy()], "contacts": [0], "limits": [0],
                    "actuator_force": [0.0]}
        return dataclasses.replace(traj, **{
            name: np.concatenate([getattr(traj, name), np.asarray(value)])
            for name, value in row.items()})

    def _running(self) -> bool:
        from fuzzyctl.sim.loop import RUNNING

        return self._run.status == RUNNING


# ---------------------------------------------------------------------- registration


def env_id(experiment: str) -> str:
    """The registered id of a shipped experiment: ``ex1_pendulum`` ->
    ``fuzzyctl/Ex1Pendulum-v0``, ``robots/dmc_cartpole`` -> ``fuzzyctl/DmcCartpole-v0``."""
    stem = experiment.rpartition("/")[2]
    return f"{NAMESPACE}/{''.join(part.capitalize() for part in stem.split('_'))}-v0"


def shipped_experiments() -> list[str]:
    """The shipped experiments and robots (``robots/NAME``)."""
    from fuzzyctl.config.experiment import available_experiments, experiments_dir

    return available_experiments() + sorted(
        f"robots/{p.stem}" for p in experiments_dir().glob("robots/*.toml"))


def register_envs() -> list[str]:
    """Register an id for every shipped experiment and robot (again: no change); returns
    the ids."""
    ids = []
    for name in shipped_experiments():
        ident = env_id(name)
        if ident not in gym.registry:
            gym.register(id=ident, entry_point="fuzzyctl.envs.gym:FuzzyctlEnv",
                         kwargs={"experiment": name})
        ids.append(ident)
    return ids


ENV_IDS = register_envs()
