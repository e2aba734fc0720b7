"""The two MuJoCo engines (compiled loop, controller in mjcb_control) against each other.

Both run the one compiled sample step (fuzzyctl.sim.loop), so their trajectories must be
equal bit for bit (assert_array_equal) for every built-in law, with the input disturbance
re-applied at MuJoCo's RK4 stages (the compiled engine's cfunc callback), held controls,
the motor, noise, and the divergence paths. Agreement with an independent model of the
physics is in test_mujoco_rollout.py (analytic simulator) and test_motor.py (MuJoCo's own
dcmotor).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.laws.afbc import DisturbanceBound
from fuzzyctl.laws.protocol import LawOutput
from fuzzyctl.plants.mujoco.callback import control_callback
from fuzzyctl.plants.mujoco.models import load_model
from fuzzyctl.runner import compiled_model, rollout_mujoco
from fuzzyctl.sim import mujoco as engines
from fuzzyctl.sim.mujoco import native

DURATION = 2.0
ARRAYS = ("t", "x", "y", "y_m", "u", "z", "adaptive", "qpos", "contacts", "limits",
          "actuator_force")


def _with_noise(cfg: ExperimentConfig, variance: float = 0.001) -> ExperimentConfig:
    return dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, noise_variance=variance))


def _with_steps(cfg: ExperimentConfig, **changes) -> ExperimentConfig:
    """Change AFBC step tables: changes = {"step2": {"bound": ...}}."""
    steps = list(cfg.afbc.steps)
    for key, fields in changes.items():
        i = int(key.removeprefix("step")) - 1
        steps[i] = dataclasses.replace(steps[i], **fields)
    return dataclasses.replace(cfg, afbc=dataclasses.replace(cfg.afbc, steps=tuple(steps)))


def _ex1(**mujoco_changes) -> ExperimentConfig:
    cfg = _with_noise(load_experiment("ex1_pendulum"))
    return dataclasses.replace(cfg, mujoco=dataclasses.replace(cfg.mujoco, **mujoco_changes))


def _jets() -> ExperimentConfig:
    """Held control, the y_m' feedforward, and a nonzero varphi_1, so that phi_2 contains
    |d alpha_1 / d x| varphi_1: the law runs on jets of order 1."""
    cfg = _ex1(control_period=0.02)
    cfg = dataclasses.replace(cfg, afbc=dataclasses.replace(cfg.afbc, feedforward=True))
    return _with_steps(cfg, step1={"bound": DisturbanceBound(constant=0.2, gain=0.5)},
                       step2={"bound": DisturbanceBound(constant=0.5, gain=2.0, state=0)})


CASES = {
    # Ex. 1: cart-pole, input disturbance 0.01 sin 5t re-applied at the RK4 stages, noise
    "ex1-afbc": (_ex1, "afbc"),
    "ex1-iafc": (_ex1, "iafc"),
    "ex1-ideal": (_ex1, "ideal"),
    # Ex. 3: arm with the motor, 25 + 125 rules, the file's noise, h = 0.001
    "ex3-afbc": (lambda: load_experiment("ex3_arm_tracking"), "afbc"),
    "ex1-held-feedforward-jets": (_jets, "afbc"),
    # a plant spec on a shipped dm_control model
    "dmc-pendulum": (lambda: load_experiment("robots/dmc_pendulum"), "afbc"),
}


def _same(a, b) -> None:
    assert a.success == b.success and a.message == b.message and len(a) == len(b)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("case", list(CASES))
def test_the_engines_are_equal_bit_for_bit(case):
    make, controller = CASES[case]
    cfg = make()
    law = cfg.build_controller(controller)
    compiled = rollout_mujoco(cfg, law, duration=DURATION)
    callback = rollout_mujoco(cfg, law, duration=DURATION, engine="callback")
    assert compiled.meta["engine"] == "compiled" and callback.meta["engine"] == "callback"
    _same(compiled, callback)
    assert compiled.success, compiled.message
    assert np.ptp(compiled.x[:, 0]) > 0  # something moved


def test_the_jets_case_really_uses_derivatives():
    assert _jets().build_controller().derivative_order == 1


def test_a_python_law_runs_on_the_callback_engine_and_says_so():
    class Constant:
        order, n_adapted = 2, 0

        def initial_adaptive_state(self):
            return np.zeros(0)

        def __call__(self, t, x, adaptive, ref):
            return LawOutput(0.5, np.zeros(0), np.array([x[0] - ref[0], 0.0]))

    cfg = load_experiment("ex1_pendulum")
    with pytest.raises(ConfigError, match="Python law.*engine='callback'"):
        rollout_mujoco(cfg, Constant(), duration=0.1, engine="compiled")
    traj = rollout_mujoco(cfg, Constant(), duration=0.1)  # the default falls back
    assert np.all(traj.u == 0.5) and traj.meta["engine"] == "callback"
    _same(traj, rollout_mujoco(cfg, Constant(), duration=0.1, engine="callback"))


def test_config_errors():
    cfg = load_experiment("ex1_pendulum")
    law = cfg.build_controller()
    with pytest.raises(ConfigError, match="unknown engine 'jit'"):
        rollout_mujoco(cfg, law, engine="jit")
    with pytest.raises(ConfigError, match="duration must be finite and > 0"):
        rollout_mujoco(cfg, law, duration=-1.0)
    arm = load_experiment("ex3_arm_tracking")
    with pytest.raises(ConfigError, match="designed for order 2, the MuJoCo plant has order 3"):
        rollout_mujoco(arm, law, duration=0.1)
    with pytest.raises(ConfigError, match="on_step"):
        rollout_mujoco(cfg, law, duration=0.1, on_step=lambda m, d, k: None, engine="compiled")
    steps = []
    traj = rollout_mujoco(cfg, law, duration=0.1, on_step=lambda m, d, k: steps.append(k))
    assert traj.meta["engine"] == "callback" and steps == list(range(10))


def test_a_given_model_is_used_unchanged_and_needs_room_for_the_callback():
    cfg = load_experiment("ex1_pendulum")
    law = cfg.build_controller()
    with pytest.raises(ConfigError, match=r"nuserdata >= \d+, it has 0.*compiled_model"):
        rollout_mujoco(cfg, law, duration=0.1, model=load_model("cartpole"), engine="compiled")
    plain = rollout_mujoco(cfg, law, duration=0.1, model=load_model("cartpole"))
    assert plain.meta["engine"] == "callback"  # the default falls back, and says so
    model = compiled_model(cfg)
    assert model.opt.timestep == cfg.mujoco.timestep
    a = rollout_mujoco(cfg, law, duration=0.5, model=model)
    b = rollout_mujoco(cfg, law, duration=0.5)
    np.testing.assert_array_equal(a.x, b.x)
    finer = dataclasses.replace(cfg, mujoco=dataclasses.replace(cfg.mujoco, timestep=0.005))
    c = rollout_mujoco(finer, law, duration=0.5, model=model)  # a copy gets 0.005
    assert len(c) == 101 and c.meta["timestep"] == 0.005
    assert model.opt.timestep == cfg.mujoco.timestep  # the given model is never changed


# ------------------------------------------------------------------ divergence, callback


def _both(cfg: ExperimentConfig, duration: float = DURATION):
    law = cfg.build_controller("afbc")
    errors = []
    for engine in engines.ENGINES:
        with pytest.raises(DivergenceError) as info:
            rollout_mujoco(cfg, law, duration=duration, engine=engine)
        errors.append(info.value)
    return errors


def _same_partial(got: DivergenceError, want: DivergenceError) -> None:
    assert str(got) == str(want)
    _same(got.trajectory, want.trajectory)
    assert not got.trajectory.success


def test_leaving_the_state_bound_stops_both_engines_at_the_same_sample():
    got, want = _both(_ex1(state_bound=(0.07, 100.0)))
    assert r"left |x| <=" in str(want)
    _same_partial(got, want)


def test_a_control_over_its_bound_stops_both_engines_at_the_same_sample():
    cfg = _ex1()
    cfg = dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, control_bound=0.5))
    got, want = _both(cfg)
    assert "singular or unbounded" in str(want)
    _same_partial(got, want)


def test_a_mujoco_warning_stops_both_engines_at_the_same_sample(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    cfg = _with_steps(_ex1(), step1={"k": 1e201})  # u ~ 1e200: finite, but a bad ctrl
    cfg = dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, control_bound=1e300))
    got, want = _both(cfg, duration=0.5)
    assert "mjWARN_BADCTRL" in str(want)
    _same_partial(got, want)


def test_the_control_limit_clips_what_is_applied_and_recorded():
    cfg = load_experiment("ex3_arm_tracking", ("simulation.duration=1.0",))
    law = cfg.build_controller()
    free = rollout_mujoco(cfg, law)
    limit = 0.5 * float(np.max(np.abs(free.u)))
    limited = dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, control_limit=limit))
    runs = [rollout_mujoco(limited, law, engine=engine) for engine in engines.ENGINES]
    _same(*runs)
    clipped = runs[0]
    assert np.max(np.abs(clipped.u)) == pytest.approx(limit, rel=1e-12)
    assert np.any(np.abs(clipped.u) == limit)
    assert not np.array_equal(clipped.x, free.x)
    with pytest.raises(ConfigError, match="control_limit must be finite and > 0"):
        load_experiment("ex3_arm_tracking", ("simulation.control_limit=0.0",))


def test_the_previous_callback_is_back_after_a_run():
    cfg = load_experiment("ex1_pendulum")
    calls = []

    def mine(model, data):
        calls.append(1)

    for engine in engines.ENGINES:
        with control_callback(mine):
            rollout_mujoco(cfg, cfg.build_controller(), duration=0.1, engine=engine)
            assert mujoco.get_mjcb_control() is mine
    assert mujoco.get_mjcb_control() is None
    assert calls == []  # neither engine hands its own steps to it


def test_the_staged_callback_ignores_data_it_does_not_own():
    cfg = load_experiment("ex1_pendulum")
    callback = native._ensure_native()["callback"].ctypes
    for model in (load_model("cartpole"), compiled_model(cfg)):  # no userdata; no tag
        data = mujoco.MjData(model)
        data.ctrl[:] = 1.5
        callback(model._address, data._address)
        assert np.all(data.ctrl == 1.5) and np.all(data.userdata == 0.0)


def test_runner_engines_give_the_same_trajectory():
    from fuzzyctl.runner import rollout

    cfg = load_experiment("ex1_pendulum", ("simulation.duration=1.0",))
    for controller in ("afbc", "iafc"):
        a = rollout(cfg, backend="mujoco", controller=controller)
        b = rollout(cfg, backend="mujoco", controller=controller, engine="callback")
        assert a.meta["engine"] == "compiled"
        _same(a, b)


def test_a_sweep_run_records_the_same_numbers_on_both_engines():
    from fuzzyctl.config.experiment import read_experiment_data
    from fuzzyctl.sweep.execute import execute_run

    payload = {"id": "x", "experiment_data": read_experiment_data("ex1_pendulum"),
               "backend": "mujoco", "controller": "afbc", "transient": 0.5,
               "overrides": ["simulation.duration=4.0"]}
    compiled = execute_run({**payload, "engine": "compiled"})
    callback = execute_run({**payload, "engine": "callback"})
    assert compiled["status"] == callback["status"] == "ok"
    assert compiled["metrics"] == callback["metrics"]


def test_a_model_variant_changes_the_run():
    cfg = load_experiment("ex1_pendulum", (
        "simulation.duration=1.0",
        'mujoco.overrides.bodies=[{name = "pole", mass_scale = 1.3, length_scale = 0.7}]',
        'mujoco.overrides.joints=[{name = "pole_hinge", frictionloss = 0.01}]'))
    nominal = load_experiment("ex1_pendulum", ("simulation.duration=1.0",))
    law = cfg.build_controller()
    _same(rollout_mujoco(cfg, law), rollout_mujoco(cfg, law, engine="callback"))
    assert not np.array_equal(rollout_mujoco(cfg, law).x, rollout_mujoco(nominal, law).x)


def test_the_same_source_runs_as_plain_python_for_debugging():
    """NUMBA_DISABLE_JIT=1 runs the kernels as Python (no compiled MuJoCo engine, so the
    default falls back to the callback engine); the numbers agree with the compiled run."""
    import json
    import os
    import subprocess
    import sys

    script = (
        "import json, numpy as np\n"
        "from fuzzyctl.config.spec import load_experiment\n"
        "from fuzzyctl.sim.analytic import simulate\n"
        "from fuzzyctl.runner import rollout_mujoco\n"
        "c = load_experiment('ex1_pendulum', ('simulation.duration=0.2',))\n"
        "a = simulate(c.build_plant(), c.build_controller(), c.reference, np.array(c.x0),"
        " c.simulation)\n"
        "m = rollout_mujoco(c, c.build_controller())\n"
        "print(json.dumps([a.x[-1].tolist(), m.x[-1].tolist(), m.meta['engine']]))\n")
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    analytic, mujoco_x, engine = json.loads(out.stdout.strip().splitlines()[-1])
    assert engine == "callback"
    from fuzzyctl.sim.analytic import simulate

    cfg = load_experiment("ex1_pendulum", ("simulation.duration=0.2",))
    a = simulate(cfg.build_plant(), cfg.build_controller(), cfg.reference, np.array(cfg.x0),
                 cfg.simulation)
    m = rollout_mujoco(cfg, cfg.build_controller())
    np.testing.assert_allclose(analytic, a.x[-1], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(mujoco_x, m.x[-1], rtol=1e-12, atol=1e-15)


def test_a_joint_leaving_the_model_bounds_stops_both_engines_where_it_left():
    """A hard stop on qpos outside the bounds (here a 1 cm rail for the cart): both engines
    stop after the step that left them, at the sample an unbounded run first exceeds it."""
    from fuzzyctl.plants.mujoco.bounds import model_bounds
    from fuzzyctl.runner import mujoco_plant, mujoco_settings
    from fuzzyctl.sim.mujoco import simulate_mujoco

    cfg = load_experiment("ex1_pendulum")
    plant = mujoco_plant(cfg)
    cart = int(plant.model.jnt_qposadr[plant.model.joint("cart_slide").id])
    free = rollout_mujoco(cfg, cfg.build_controller(), duration=DURATION)
    first = int(np.argmax(np.abs(free.qpos[:, cart]) > 0.01))
    assert first > 0
    bounds = model_bounds(plant.model, "pole_hinge", "cart_force")
    bounds["qpos_low"][cart], bounds["qpos_high"][cart] = -0.01, 0.01
    settings = dataclasses.replace(mujoco_settings(cfg, duration=DURATION), bounds=bounds)
    errors = []
    for engine in engines.ENGINES:
        with pytest.raises(DivergenceError, match="outside_bounds: joint 'cart_slide'") as info:
            simulate_mujoco(plant, cfg.build_controller(), cfg.reference, np.array(cfg.x0),
                            settings, engine=engine)
        errors.append(info.value)
    _same_partial(*errors)
    assert len(errors[0].trajectory) == first  # samples 0..first-1; x at `first` left
    np.testing.assert_array_equal(errors[0].trajectory.x, free.x[:first])
    from fuzzyctl.analysis.metrics import compute_metrics

    stop = errors[0].trajectory.meta["stop"]
    assert stop["criterion"] == "outside_bounds" and stop["t"] == pytest.approx(first * 0.01)
    metrics = compute_metrics(errors[0].trajectory)
    assert not metrics["success"] and "outside_bounds" in metrics["summary"]


def test_compiled_runs_with_their_callback_run_together_on_threads():
    """Two threads run staged compiled runs (the Ex. 1 input disturbance at RK4's stages,
    the motor at its stages) side by side with one compiling a model: they share the
    compiled callback and get the numbers they get alone; the callback from before is
    back after."""
    import threading

    from fuzzyctl.runner import compiled_model

    ex1 = load_experiment("ex1_pendulum", ("simulation.duration=1.0",))
    arm = load_experiment("ex3_arm_tracking", ("simulation.duration=0.5",))
    alone = {name: rollout_mujoco(cfg, cfg.build_controller())
             for name, cfg in (("ex1", ex1), ("arm", arm))}
    got, errors = {}, []

    def run(name, cfg):
        try:
            for _ in range(3):
                got[name] = rollout_mujoco(cfg, cfg.build_controller())
                compiled_model(cfg)  # a compile beside the other thread's steps
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    def sentinel(model, data):  # somebody else's callback, installed before
        pass

    with control_callback(sentinel):
        threads = [threading.Thread(target=run, args=item) for item in
                   (("ex1", ex1), ("arm", arm))]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert mujoco.get_mjcb_control() is sentinel
    assert not errors, errors
    for name in alone:
        assert got[name].meta["stages"] in ("force", "motor")
        _same(got[name], alone[name])
