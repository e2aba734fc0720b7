"""MuJoCo rollouts: physics equivalence with the analytic simulator, configuration and
name errors, and divergence.

Equivalence, analytic ``simulate`` in mode "zoh" with the same step h vs ``rollout_mujoco``
with RK4, 3 s, measured (MuJoCo 4.0.1):

* Ex. 1 cart-pole (AFBC, input disturbance 0.01 sin 5t on, h = 0.01): max |x diff| 1.2e-16
  rad/s, max |u diff| 4.4e-15 N, IAE relative difference 2e-16. Round-off: the pole's
  dynamics do not depend on the cart, so MuJoCo's RK4 of (cart, pole) with ctrl held is the
  analytic RK4 of the pole. Tolerance 1e-12 (x, IAE relative) and 1e-11 (u).
* Ex. 3 arm with the Python motor, no noise, 20 s: the motor torque is integrated at
  MuJoCo's four RK4 stages like the analytic RK4 of (q, q', tau) (fuzzyctl.sim.mujoco), so
  the two agree to round-off wherever the loop does not amplify it. Measured max gaps
  (q rad, q' rad/s, tau N m):
      ideal backstepping, h = 0.002 / 0.001 / 0.0005:  2e-16, 6e-16, 3e-15
      AFBC, h = 0.0005:  1e-16, 1e-15, 5e-14
      AFBC, h = 0.001:   2e-11, 3e-10, 6e-5 (u: 6e-3 V, at t = 14.4 s, where z crosses 0)
      AFBC, h = 0.002:   6e-5, 1e-3, 0.34 (u: 15 V)
  AFBC's robust term at h = 0.002 is a chattering held-u loop (the increment of u turns
  at 44 % of the steps once it tracks: test below), which amplifies the last bit of a
  difference in operation order; at h = 0.0005 it does not. Tolerance 1e-12 (q, q', tau).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.errors import ConfigError, DivergenceError, ModelError
from fuzzyctl.laws.protocol import LawOutput
from fuzzyctl.plants.motor import DCMotor, add_dcmotor
from fuzzyctl.plants.mujoco.models import load_model, load_spec
from fuzzyctl.plants.mujoco.plant import MujocoPlant
from fuzzyctl.runner import rollout_mujoco
from fuzzyctl.sim.analytic import simulate
from fuzzyctl.sim.trajectory import Trajectory

DURATION = 3.0


def _config(name: str, *overrides: str, **mujoco_changes) -> ExperimentConfig:
    cfg = load_experiment(name, overrides)
    if name.startswith("ex3"):
        mujoco_changes.setdefault("timestep", 0.002)  # the tests' step, whatever the file says
    return dataclasses.replace(cfg, mujoco=dataclasses.replace(cfg.mujoco, **mujoco_changes))


def _analytic(cfg: ExperimentConfig, law, duration: float = DURATION) -> Trajectory:
    """The analytic zoh run with MuJoCo's step and control period."""
    settings = dataclasses.replace(
        cfg.simulation, duration=duration, step=cfg.mujoco.timestep, mode="zoh",
        control_period=cfg.mujoco.control_period,
    )
    return simulate(cfg.build_plant(), law, cfg.reference, np.array(cfg.x0), settings)


def _gaps(mj: Trajectory, an: Trajectory) -> tuple[np.ndarray, float, float]:
    np.testing.assert_array_equal(mj.t, an.t)
    iae_mj, iae_an = compute_metrics(mj)["iae"], compute_metrics(an)["iae"]
    return (np.max(np.abs(mj.x - an.x), axis=0), float(np.max(np.abs(mj.u - an.u))),
            abs(iae_mj - iae_an) / iae_an)


# ------------------------------------------------------------------ equivalence


@pytest.mark.parametrize("controller", ["afbc", "iafc", "ideal"])
@pytest.mark.parametrize("control_period", [None, 0.02])
def test_cartpole_matches_the_analytic_zoh_simulator_to_round_off(controller, control_period):
    cfg = _config("ex1_pendulum", control_period=control_period)
    law = cfg.build_controller(controller)
    mj = rollout_mujoco(cfg, law, duration=DURATION)
    an = _analytic(cfg, law)
    assert mj.success and an.success
    dx, du, diae = _gaps(mj, an)
    assert np.all(dx < 1e-12), dx
    assert du < 1e-11, du
    assert diae < 1e-12, diae
    np.testing.assert_allclose(mj.adaptive, an.adaptive, rtol=0, atol=1e-10)
    np.testing.assert_allclose(mj.z, an.z, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(mj.y_m, an.y_m)


def test_cartpole_input_disturbance_reaches_the_cart():
    """Without MuJoCo's input disturbance the round-off match is lost: it is really applied."""
    cfg = _config("ex1_pendulum", input_disturbance=dataclasses.replace(
        load_experiment("ex1_pendulum").mujoco.input_disturbance, amplitudes=(0.0,)))
    law = cfg.build_controller()
    dx, _, _ = _gaps(rollout_mujoco(cfg, law, duration=1.0), _analytic(cfg, law, 1.0))
    assert dx[0] > 1e-6


@pytest.mark.parametrize(("controller", "h"), [("ideal", 0.002), ("ideal", 0.001),
                                               ("afbc", 0.0005)])
def test_arm_with_motor_matches_the_analytic_simulator_to_round_off(controller, h):
    cfg = _config("ex3_arm_tracking", "simulation.noise_variance=0.0", timestep=h)
    law = cfg.build_controller(controller)
    mj = rollout_mujoco(cfg, law, duration=20.0)
    assert mj.meta["stages"] == "motor"
    dx, _, _ = _gaps(mj, _analytic(cfg, law, 20.0))
    assert np.all(dx < 1e-12), dx


def test_afbc_at_the_coarse_step_is_a_chattering_held_u_loop():
    """Why AFBC at h = 0.002 is not compared to round-off: once it tracks, the increment of
    its held u turns at 44 % of the steps (a period-2 mode of the sampled robust term;
    measured), at h = 0.0005 at 0.03 %."""
    flips = {}
    for h in (0.002, 0.0005):
        cfg = _config("ex3_arm_tracking", "simulation.noise_variance=0.0", timestep=h)
        u = rollout_mujoco(cfg, cfg.build_controller(), duration=20.0).u
        du = np.diff(u[len(u) // 2:])  # the second half: tracking
        flips[h] = float(np.mean(du[1:] * du[:-1] < 0))  # share of steps where u' turns
    assert flips[0.002] > 0.3 and flips[0.0005] < 0.01, flips


def test_the_motor_under_euler_steps_once_per_physics_step():
    """Under Euler the motor torque is advanced once per step, exactly for u and q' held
    (no stages): an O(h) gap to the analytic RK4, not round-off."""
    cfg = _config("ex3_arm_tracking", "simulation.noise_variance=0.0", integrator="Euler")
    law = cfg.build_controller("ideal")
    mj = rollout_mujoco(cfg, law, duration=1.0)
    assert mj.meta["stages"] == "none"
    dx, _, _ = _gaps(mj, _analytic(cfg, law, 1.0))
    assert dx[2] > 1e-6, dx


def test_arm_noise_is_the_analytic_simulators_noise():
    """Same seed, same noise process (one sample per simulation.noise_period)."""
    cfg = _config("ex3_arm_tracking", "simulation.noise_period=0.01", "simulation.seed=7")
    law = cfg.build_controller()
    mj = rollout_mujoco(cfg, law, duration=1.0)
    an = _analytic(cfg, law, 1.0)
    # one draw every 5 steps (0.01 s / 0.002 s) from default_rng(seed), added to x_1
    draws = np.random.default_rng(7).normal(0.0, np.sqrt(0.001), size=101)
    noise = np.repeat(draws, 5)[: len(mj)]
    np.testing.assert_array_equal(mj.y, mj.x[:, 0] + noise)
    np.testing.assert_array_equal(an.y, an.x[:, 0] + noise)
    assert abs(compute_metrics(mj)["iae"] / compute_metrics(an)["iae"] - 1) < 0.01
    other = rollout_mujoco(cfg, law, duration=1.0, seed=8)
    assert not np.allclose(other.y - other.x[:, 0], noise)


def test_trajectory_records_every_physics_step_with_mujoco_meta():
    cfg = _config("ex3_arm_tracking", "simulation.noise_variance=0.0")
    traj = rollout_mujoco(cfg, cfg.build_controller(), duration=0.1)
    assert len(traj) == 51 and traj.x.shape == (51, 3) and traj.z.shape == (51, 3)
    np.testing.assert_allclose(np.diff(traj.t), 0.002, rtol=1e-12)
    np.testing.assert_array_equal(traj.x[0], cfg.x0)  # x_3(0) = the initial motor torque
    assert traj.meta["backend"] == "mujoco" and traj.meta["motor"] is True
    assert traj.meta["integrator"] == "RK4" and traj.meta["timestep"] == 0.002
    assert traj.success and traj.message == "completed"


def test_a_given_model_is_copied_and_gets_the_configs_step():
    model = load_model("cartpole")
    before = (model.opt.timestep, model.opt.integrator)
    assert before == (0.001, mujoco.mjtIntegrator.mjINT_EULER)  # the XML's own settings
    cfg = _config("ex1_pendulum")  # h = 0.01, RK4
    traj = rollout_mujoco(cfg, cfg.build_controller(), duration=0.1, model=model,
                          engine="callback")  # the compiled engine needs compiled_model
    assert (model.opt.timestep, model.opt.integrator) == before
    assert len(traj) == 11 and traj.meta["timestep"] == 0.01


# ------------------------------------------------------------------ control period


def test_control_period_must_be_a_whole_number_of_steps():
    with pytest.raises(ConfigError, match="control_period 0.015 must be a whole multiple"):
        load_experiment("ex1_pendulum", ("mujoco.control_period=0.015",))
    with pytest.raises(ConfigError, match="noise_period 0.015 must be a whole multiple"):
        cfg = load_experiment("ex1_pendulum", ("simulation.noise_period=0.015",))
        rollout_mujoco(cfg, cfg.build_controller(), duration=0.1)


def test_control_held_over_two_physics_steps():
    cfg = load_experiment("ex1_pendulum", ("mujoco.control_period=0.02",))
    traj = rollout_mujoco(cfg, cfg.build_controller(), duration=1.0)
    assert len(traj) == 101
    np.testing.assert_array_equal(traj.u[0:-1:2], traj.u[1::2])  # piecewise constant
    np.testing.assert_array_equal(traj.adaptive[0:-1:2], traj.adaptive[1::2])
    assert np.all(traj.u[2::2] != traj.u[1:-1:2])  # and it does change every period
    assert traj.meta["control_period"] == pytest.approx(0.02)


# ------------------------------------------------------------------ names and models


def test_unknown_joint_or_actuator_lists_the_models_names():
    cfg = load_experiment("ex1_pendulum", ("mujoco.joint=pole",))
    with pytest.raises(ModelError, match=r"no joint named 'pole'.*\['cart_slide', 'pole_hinge'\]"):
        rollout_mujoco(cfg, cfg.build_controller(), duration=0.1)
    cfg = load_experiment("ex1_pendulum", ("mujoco.actuator=force",))
    with pytest.raises(ModelError, match=r"no actuator named 'force'.*\['cart_force'\]"):
        rollout_mujoco(cfg, cfg.build_controller(), duration=0.1)


def test_a_joint_that_is_not_hinge_or_slide_is_refused():
    spec = load_spec("cartpole")
    body = spec.worldbody.add_body(name="ball_body", pos=[0, 0, 2])
    body.add_joint(name="swivel", type=mujoco.mjtJoint.mjJNT_BALL)
    body.add_geom(size=[0.05, 0, 0], contype=0, conaffinity=0)
    model = spec.compile()
    match = r"'swivel' is a ball joint.*hinge or slide.*\['cart_slide', 'pole_hinge'\]"
    with pytest.raises(ModelError, match=match):
        MujocoPlant(model, joint="swivel", actuator="cart_force")


def test_an_actuator_not_driving_the_joint_is_refused():
    spec = load_spec("cartpole")
    spec.add_actuator(name="pole_torque", target="pole_hinge", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    model = spec.compile()
    # the cart's force reaches the pole through the cart; a torque on the pole does not
    # drive the cart's slide
    MujocoPlant(model, joint="pole_hinge", actuator="cart_force")
    match = r"'pole_torque' drives joint 'pole_hinge'.*\['cart_force'\]"
    with pytest.raises(ModelError, match=match):
        MujocoPlant(model, joint="cart_slide", actuator="pole_torque")
    # a motor needs the actuator on the joint itself (back-EMF from that joint's velocity)
    match = r"'cart_force' drives joint 'cart_slide'.*itself.*\['pole_torque'\]"
    with pytest.raises(ModelError, match=match):
        MujocoPlant(model, joint="pole_hinge", actuator="cart_force", motor=DCMotor())


def test_the_python_motor_refuses_an_actuator_with_its_own_dynamics():
    spec = load_spec("one_link_arm")
    add_dcmotor(spec, joint="shoulder", motor=DCMotor(), name="joint_voltage")
    model = spec.compile()
    with pytest.raises(ModelError, match="own dynamics.*DCMOTOR"):
        MujocoPlant(model, joint="shoulder", actuator="joint_voltage", motor=DCMotor())
    assert MujocoPlant(model, joint="shoulder", actuator="joint_torque", motor=DCMotor()).order == 3


def test_x0_and_law_order_must_fit_the_plant():
    cfg = load_experiment("ex1_pendulum")
    with pytest.raises(ConfigError, match=r"x0 must be 2 finite numbers"):
        rollout_mujoco(dataclasses.replace(cfg, x0=(0.1, 0.0, 0.0)), cfg.build_controller(),
                       duration=0.1)
    arm = load_experiment("ex3_arm_tracking")
    with pytest.raises(ConfigError, match="law is designed for order 2.*order 3"):
        rollout_mujoco(arm, cfg.build_controller(), duration=0.1)
    with pytest.raises(ConfigError, match=r"no \[mujoco\] table"):
        plain = load_experiment("ex2_tracking")
        rollout_mujoco(plain, plain.build_controller(), duration=0.1)


# ------------------------------------------------------------------ divergence


class ConstantLaw:
    """u = value whatever happens (order 2, nothing adapted)."""

    order, n_adapted = 2, 0

    def __init__(self, value: float) -> None:
        self.value = value

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)

    def __call__(self, t, x, adaptive, ref) -> LawOutput:
        return LawOutput(self.value, np.zeros(0), np.zeros(2))


FALLEN = (np.pi / 2, 100.0)  # the pole past horizontal has fallen (per-state bounds)


def _last_sample_is_finite(traj: Trajectory) -> None:
    assert not traj.success and len(traj) >= 1
    assert np.all(np.isfinite(traj.x[-1])) and np.isfinite(traj.t[-1])
    assert np.all(np.isfinite(traj.adaptive[-1]))


def test_a_huge_control_stops_the_run_with_a_partial_trajectory():
    cfg = load_experiment("ex1_pendulum")
    with pytest.raises(DivergenceError, match="singular or unbounded") as info:
        rollout_mujoco(cfg, ConstantLaw(1e12), duration=1.0, engine="callback")
    traj = info.value.trajectory
    _last_sample_is_finite(traj)
    assert len(traj) == 1 and traj.u[-1] == 1e12 and traj.meta["backend"] == "mujoco"


def test_a_mujoco_warning_stops_the_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    cfg = load_experiment("ex1_pendulum", ("simulation.control_bound=1e300",))
    with pytest.raises(DivergenceError, match="mjWARN_BADCTRL") as info:
        rollout_mujoco(cfg, ConstantLaw(1e200), duration=1.0, engine="callback")
    _last_sample_is_finite(info.value.trajectory)


def test_leaving_the_state_bound_stops_the_run():
    cfg = _config("ex1_pendulum", state_bound=FALLEN)
    with pytest.raises(DivergenceError, match=r"left \|x\| <=") as info:
        # pushes the pole over
        rollout_mujoco(cfg, ConstantLaw(-5.0), duration=3.0, engine="callback")
    traj = info.value.trajectory
    _last_sample_is_finite(traj)
    assert np.all(np.abs(traj.x[:, 0]) <= np.pi / 2) and 0.3 < traj.t[-1] < 3.0


def test_iafc_with_an_unlucky_seed_falls_over():
    """Wang's IAFC from random parameters (seed 1) loses the pole within 3 s."""
    cfg = _config("ex1_pendulum", "iafc.seed=1", state_bound=FALLEN)
    with pytest.raises(DivergenceError) as info:
        rollout_mujoco(cfg, cfg.build_controller("iafc"), duration=3.0)
    _last_sample_is_finite(info.value.trajectory)


def test_the_trajectory_keeps_every_joint_for_rendering():
    cfg = _config("ex1_pendulum")
    traj = rollout_mujoco(cfg, cfg.build_controller(), duration=1.0)
    model = load_model("cartpole")
    slide = model.jnt_qposadr[model.joint("cart_slide").id]
    hinge = model.jnt_qposadr[model.joint("pole_hinge").id]
    assert traj.qpos.shape == (len(traj), model.nq)
    np.testing.assert_array_equal(traj.qpos[:, hinge], traj.x[:, 0])
    assert np.ptp(traj.qpos[:, slide]) > 1e-3  # the cart moves and the video shows it
