"""Callback safety: MuJoCo's process-global ``mjcb_control`` is always given back, the
controller inside it advances exactly once per physics step whatever the integrator and
however many extra ``mj_forward`` calls happen, and models are never compiled while a
Python callback is installed.

Every test installs a sentinel callback first (through ``control_callback``, which is what
restores the real previous one, None, at the end) and checks that the sentinel, not None,
is what the rollout puts back.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np
import pytest

import fuzzyctl.plants.mujoco.plant
import fuzzyctl.runner
from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.errors import DivergenceError, ModelError
from fuzzyctl.laws.protocol import LawOutput, LawWrapper
from fuzzyctl.plants.motor import DCMotor
from fuzzyctl.plants.mujoco.callback import control_callback
from fuzzyctl.plants.mujoco.models import load_model
from fuzzyctl.runner import rollout_mujoco as _rollout_mujoco
from fuzzyctl.sim.mujoco import CallbackNotCalledError

# These tests protect the controller inside mjcb_control: the callback engine.
rollout_mujoco = functools.partial(_rollout_mujoco, engine="callback")


class Sentinel:
    """A stand-in for somebody else's callback: records which models it is called for."""

    def __init__(self) -> None:
        self.calls: list[tuple[mujoco.MjModel, mujoco.MjData]] = []

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.calls.append((model, data))


class CountingLaw(LawWrapper):
    """Wraps a law; records every evaluation (t, x seen, adaptive, output)."""

    def __init__(self, law, *, fail_at: int | None = None) -> None:
        self.law, self.fail_at = law, fail_at
        self.calls: list[tuple] = []

    def __call__(self, t, x, adaptive, ref):
        if self.fail_at is not None and len(self.calls) == self.fail_at:
            raise RuntimeError(f"law failed on purpose at t = {t}")
        out = self.law(t, x, adaptive, ref)
        self.calls.append((t, np.array(x), np.array(adaptive), out))
        return out


@dataclasses.dataclass(frozen=True, kw_only=True)
class CountingMotor(DCMotor):
    """DCMotor that counts its steps (in a list: the dataclass is frozen)."""

    steps: list = dataclasses.field(default_factory=list, compare=False)

    def step(self, *, torque, voltage, velocity, dt):
        self.steps.append((torque, voltage, velocity, dt))
        return super().step(torque=torque, voltage=voltage, velocity=velocity, dt=dt)


def _cartpole(**mujoco_changes) -> ExperimentConfig:
    cfg = load_experiment("ex1_pendulum")
    return dataclasses.replace(cfg, mujoco=dataclasses.replace(cfg.mujoco, **mujoco_changes))


def _arm(**mujoco_changes) -> ExperimentConfig:
    cfg = load_experiment("ex3_arm_tracking", ("simulation.noise_period=0.01",))
    mujoco_changes.setdefault("timestep", 0.002)  # the tests' step, whatever the file says
    return dataclasses.replace(cfg, mujoco=dataclasses.replace(cfg.mujoco, **mujoco_changes))


# ------------------------------------------------------------------ the context manager


def test_control_callback_restores_the_previous_one_on_exit_and_on_error():
    model = load_model("cartpole")  # compiled before any callback is installed
    data = mujoco.MjData(model)
    outer, inner = Sentinel(), Sentinel()
    with control_callback(outer) as before:
        assert before is None
        with control_callback(inner) as previous:
            assert previous is outer and mujoco.get_mjcb_control() is inner
        assert mujoco.get_mjcb_control() is outer

        with pytest.raises(KeyError), control_callback(inner):
            raise KeyError("raised in the body")
        assert mujoco.get_mjcb_control() is outer

        def failing(model, data):
            raise ZeroDivisionError("raised in the callback")

        with pytest.raises(ZeroDivisionError), control_callback(failing):
            mujoco.mj_step(model, data)  # the callback's exception comes out of mj_step
        assert mujoco.get_mjcb_control() is outer

        with control_callback(None):
            assert mujoco.get_mjcb_control() is None
            mujoco.mj_step(model, data)
        assert mujoco.get_mjcb_control() is outer
    assert mujoco.get_mjcb_control() is None


def test_compiling_needs_the_callback_suspended():
    """Why models are compiled before entering, or inside control_callback(None)."""
    with control_callback(Sentinel()):
        with pytest.raises(ModelError, match="Python exception raised"):
            load_model("cartpole")
        with control_callback(None):
            model = load_model("cartpole")
    assert model.nu == 1
    load_model("one_link_arm")  # and nothing is left broken


# ------------------------------------------------------------------ rollouts restore it


def test_rollout_restores_the_previous_callback_after_a_normal_run():
    sentinel = Sentinel()
    with control_callback(sentinel):
        traj = rollout_mujoco(_cartpole(), load_experiment("ex1_pendulum").build_controller(),
                              duration=0.2)
        assert mujoco.get_mjcb_control() is sentinel
    assert traj.success and len(traj) == 21
    assert sentinel.calls == []  # our model's calls are ours; the sentinel saw none


def test_rollout_restores_the_previous_callback_when_the_law_raises_inside_mj_step():
    cfg = _cartpole()
    law = CountingLaw(cfg.build_controller(), fail_at=5)
    sentinel = Sentinel()
    with control_callback(sentinel):
        with pytest.raises(RuntimeError, match="law failed on purpose at t = 0.05"):
            rollout_mujoco(cfg, law, duration=1.0)
        assert mujoco.get_mjcb_control() is sentinel
    assert len(law.calls) == 5


def test_rollout_restores_the_previous_callback_when_the_body_raises():
    def on_step(model, data, k):
        if k == 3:
            raise KeyError("observer failed")

    sentinel = Sentinel()
    with control_callback(sentinel):
        with pytest.raises(KeyError, match="observer failed"):
            rollout_mujoco(_cartpole(), _cartpole().build_controller(), duration=1.0,
                           on_step=on_step)
        assert mujoco.get_mjcb_control() is sentinel

        with pytest.raises(DivergenceError):
            rollout_mujoco(_cartpole(), HugeLaw(), duration=1.0)
        assert mujoco.get_mjcb_control() is sentinel


class HugeLaw:
    order, n_adapted = 2, 0

    def initial_adaptive_state(self):
        return np.zeros(0)

    def __call__(self, t, x, adaptive, ref):
        return LawOutput(1e12, np.zeros(0), np.zeros(2))


def test_replacing_the_callback_during_a_run_is_detected():
    def rogue(model, data, k):
        if k == 2:
            mujoco.set_mjcb_control(None)  # what nobody may do behind the rollout's back

    sentinel = Sentinel()
    with control_callback(sentinel):
        with pytest.raises(CallbackNotCalledError, match="at step 3"):
            rollout_mujoco(_cartpole(), _cartpole().build_controller(), duration=1.0,
                           on_step=rogue)
        assert mujoco.get_mjcb_control() is sentinel


# ------------------------------------------------------------------ once per physics step


def _check_once_per_step(traj, law, motor, h):
    steps = len(traj) - 1
    # one law evaluation per physics step (control period = h), at t_k, plus the last sample
    assert len(law.calls) == steps + 1
    np.testing.assert_array_equal([c[0] for c in law.calls], np.arange(steps + 1) * h)
    # one forward-Euler adaptation per step, from exactly what the law saw at t_k
    for k in range(steps):
        t, seen, adaptive, out = law.calls[k]
        np.testing.assert_array_equal(adaptive, traj.adaptive[k])
        assert seen[0] == traj.y[k]  # x_1 plus the noise
        np.testing.assert_array_equal(seen[1:], traj.x[k, 1:])
        np.testing.assert_array_equal(traj.adaptive[k + 1], adaptive + h * out.adaptive_rate)
    if traj.meta["stages"] == "motor":
        return  # RK4: the motor at the step's four stages (test_mujoco_rollout: round-off
        # against the analytic RK4; extra forwards change nothing: the caller's test)
    # one exact motor step per physics step, from (tau_k, u_k, q'_k): a second step (or
    # none) inside a physics step breaks this identity (the motor is compiled into the
    # sample step, so its steps are counted through their result)
    reference = DCMotor(inductance=motor.inductance, resistance=motor.resistance,
                        back_emf=motor.back_emf)
    for k in range(steps):
        assert traj.x[k + 1, 2] == reference.step(
            torque=traj.x[k, 2], voltage=traj.u[k], velocity=traj.x[k, 1], dt=h)


@pytest.mark.parametrize("integrator", ["RK4", "Euler", "implicit", "implicitfast"])
def test_law_adaptation_and_motor_advance_once_per_physics_step(integrator):
    def extra_forwards(model, data, k):
        for _ in range(3):  # e.g. a renderer: each fires the callback once more
            mujoco.mj_forward(model, data)

    runs = []
    for on_step in (None, extra_forwards):
        motor = CountingMotor()
        cfg = _arm(integrator=integrator, motor=motor)
        law = CountingLaw(cfg.build_controller())
        traj = rollout_mujoco(cfg, law, duration=0.4, on_step=on_step)
        assert traj.success and len(traj) == 201
        _check_once_per_step(traj, law, motor, cfg.mujoco.timestep)
        assert traj.meta["stages"] == ("motor" if integrator == "RK4" else "none")
        runs.append(traj)
    plain, forwarded = runs
    for name in ("x", "y", "u", "z", "adaptive", "qpos"):  # x_3: the motor torque
        np.testing.assert_array_equal(getattr(plain, name), getattr(forwarded, name))


def test_law_runs_once_per_control_period_with_rk4_stages():
    cfg = _cartpole(control_period=0.02)
    law = CountingLaw(cfg.build_controller())
    traj = rollout_mujoco(cfg, law, duration=0.5)
    assert len(traj) == 51 and len(law.calls) == 26  # t = 0, 0.02, ..., 0.5
    np.testing.assert_allclose([c[0] for c in law.calls], np.arange(26) * 0.02, atol=1e-15)


# ------------------------------------------------------------------ compiling and nesting


def test_our_code_compiles_only_with_no_callback_installed(monkeypatch):
    seen = []
    real = fuzzyctl.plants.mujoco.plant.compile_spec  # every compile of a run's model (model_cache)

    def spy(spec):
        seen.append(mujoco.get_mjcb_control())
        return real(spec)

    monkeypatch.setattr(fuzzyctl.plants.mujoco.plant, "compile_spec", spy)
    fuzzyctl.runner.clear_model_cache()  # a rollout compiles its model once per process
    with control_callback(Sentinel()):  # even inside somebody else's callback context
        rollout_mujoco(_cartpole(), _cartpole().build_controller(), duration=0.1)
        rollout_mujoco(_cartpole(), _cartpole().build_controller(), duration=0.1)
    assert seen == [None]
    load_model("cartpole")  # and after a run, compiling just works


def test_a_rollout_nested_in_an_observer_compiles_runs_and_hands_the_callback_back():
    """An inner rollout started between two physics steps of an outer one (compiling its
    own model) leaves both exactly as if each had run alone."""
    outer_cfg, inner_cfg = _cartpole(), _arm()
    inner_alone = rollout_mujoco(inner_cfg, inner_cfg.build_controller(), duration=0.2)
    outer_alone = rollout_mujoco(outer_cfg, outer_cfg.build_controller(), duration=0.5)

    inner_runs = []

    def nested(model, data, k):
        if k in (10, 30):
            inner_runs.append(rollout_mujoco(inner_cfg, inner_cfg.build_controller(),
                                             duration=0.2))

    sentinel = Sentinel()
    with control_callback(sentinel):
        outer = rollout_mujoco(outer_cfg, outer_cfg.build_controller(), duration=0.5,
                               on_step=nested)
        assert mujoco.get_mjcb_control() is sentinel
    assert len(inner_runs) == 2
    for name in ("x", "u", "adaptive"):
        np.testing.assert_array_equal(getattr(outer, name), getattr(outer_alone, name))
        for inner in inner_runs:
            np.testing.assert_array_equal(getattr(inner, name), getattr(inner_alone, name))


def test_calls_for_another_model_go_to_the_previous_callback():
    other = load_model("one_link_arm")
    other_data = mujoco.MjData(other)

    def touch_other(model, data, k):
        mujoco.mj_forward(other, other_data)

    sentinel = Sentinel()
    cfg = _cartpole()
    with control_callback(sentinel):
        reference = rollout_mujoco(cfg, cfg.build_controller(), duration=0.3)
        traj = rollout_mujoco(cfg, cfg.build_controller(), duration=0.3, on_step=touch_other)
    assert len(sentinel.calls) == 30
    assert all(m is other and d is other_data for m, d in sentinel.calls)
    np.testing.assert_array_equal(traj.x, reference.x)
