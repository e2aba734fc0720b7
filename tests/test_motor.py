"""The Python DC-motor layer against the paper's equation and MuJoCo's built-in dcmotor.

Cross-check tolerance (2 s of random voltage steps, h = 1 ms): q within 1e-12 rad, q'
within 1e-11 rad/s, tau within 1e-10 N m (measured: 4e-16, 7e-15, 1.2e-13 with |tau| up to
~20 N m, i.e. round-off). The match is tight because both integrate the current exactly with
q' held over the step and both apply the end-of-step torque (MuJoCo's dcmotor is actearly).
Applying the start-of-step torque instead is an O(h) scheme: it misses by ~1 N m here.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.plants.analytic import OneLinkArm
from fuzzyctl.plants.motor import DCMotor, add_dcmotor
from fuzzyctl.plants.mujoco.models import actuator_id, joint_id, load_model, load_spec

X0 = (0.4, 0.2, -0.2)  # Example 3's x(0) = (q, q', tau)
STEPS = 2000


def _dcmotor_arm(motor: DCMotor) -> mujoco.MjModel:
    spec = load_spec("one_link_arm")
    spec.delete(spec.actuator("joint_torque"))
    add_dcmotor(spec, joint="shoulder", motor=motor, name="joint_voltage")
    return spec.compile()


def _voltages(seed: int = 3) -> np.ndarray:
    """Random steps held 10 physics steps each (the paper's 0.01 s control period)."""
    return np.repeat(np.random.default_rng(seed).uniform(-30.0, 30.0, STEPS // 10), 10)


def _run_pair(motor: DCMotor, *, end_of_step_torque: bool) -> np.ndarray:
    """Max |difference| of (q, q', tau) between the dcmotor arm and the Python-motor arm."""
    builtin = _dcmotor_arm(motor)
    python = load_model("one_link_arm")
    assert builtin.opt.timestep == python.opt.timestep
    h = python.opt.timestep
    data_b, data_p = mujoco.MjData(builtin), mujoco.MjData(python)
    jb, jp = joint_id(builtin, "shoulder"), joint_id(python, "shoulder")
    qb, vb = builtin.jnt_qposadr[jb], builtin.jnt_dofadr[jb]
    qp, vp = python.jnt_qposadr[jp], python.jnt_dofadr[jp]
    ub = builtin.actuator_ctrladr[actuator_id(builtin, "joint_voltage")]
    up = python.actuator_ctrladr[actuator_id(python, "joint_torque")]
    current = builtin.actuator_actadr[actuator_id(builtin, "joint_voltage")]

    data_b.qpos[qb] = data_p.qpos[qp] = X0[0]
    data_b.qvel[vb] = data_p.qvel[vp] = X0[1]
    data_b.act[current] = X0[2] / motor.back_emf  # MuJoCo's state is the current i = tau/K
    torque = X0[2]
    worst = np.zeros(3)
    for voltage in _voltages():
        data_b.ctrl[ub] = voltage
        mujoco.mj_step(builtin, data_b)
        new = motor.step(torque=torque, voltage=voltage, velocity=data_p.qvel[vp], dt=h)
        data_p.ctrl[up] = new if end_of_step_torque else torque
        mujoco.mj_step(python, data_p)
        torque = new
        gap = [
            data_b.qpos[qb] - data_p.qpos[qp],
            data_b.qvel[vb] - data_p.qvel[vp],
            data_b.act[current] * motor.back_emf - torque,
        ]
        worst = np.maximum(worst, np.abs(gap))
    return worst


def test_python_motor_matches_mujoco_dcmotor_to_round_off():
    worst = _run_pair(DCMotor(), end_of_step_torque=True)
    assert worst[0] < 1e-12 and worst[1] < 1e-11 and worst[2] < 1e-10, worst


def test_start_of_step_torque_is_only_first_order_close():
    """Why the cross-check applies tau_{k+1}: with tau_k the gap is O(h), not round-off."""
    worst = _run_pair(DCMotor(), end_of_step_torque=False)
    assert worst[2] > 1e-3


def test_dcmotor_force_is_k_times_current_and_its_state_matches_step():
    motor = DCMotor()
    model = _dcmotor_arm(motor)
    data = mujoco.MjData(model)
    data.qvel[0], data.act[0], data.ctrl[0] = 0.3, 0.1, 2.0
    mujoco.mj_step(model, data)
    expected = motor.step(torque=1.0, voltage=2.0, velocity=0.3, dt=model.opt.timestep)
    assert data.act[0] * motor.back_emf == pytest.approx(expected, rel=1e-13)
    assert data.actuator_force[0] == pytest.approx(expected, rel=1e-13)  # actearly


def test_mujoco_parameters_map_k_r_l():
    motor = DCMotor(inductance=0.05, resistance=0.5, back_emf=10.0)
    assert motor.mujoco_parameters() == pytest.approx(
        {"motorconst": 10.0, "resistance": 5.0, "inductance": 0.5}
    )
    model = _dcmotor_arm(motor)
    index = actuator_id(model, "joint_voltage")
    assert model.actuator_dyntype[index] == mujoco.mjtDyn.mjDYN_DCMOTOR
    assert model.actuator_gainprm[index, :2].tolist() == pytest.approx([5.0, 10.0])  # R, K
    assert model.actuator_dynprm[index, 0] == pytest.approx(motor.time_constant)  # L/R = M/H
    assert (model.nu, model.na) == (1, 1)
    assert not model.actuator_ctrllimited[index]


# ---------------------------------------------------------------- the Python layer


def test_torque_rate_is_example3_x3_dot():
    plant = OneLinkArm()
    motor = DCMotor.from_plant(plant)
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.uniform(-5.0, 5.0, size=3)
        u = rng.uniform(-30.0, 30.0)
        expected = plant.dynamics(0.0, x, u)[2]
        got = motor.torque_rate(torque=x[2], voltage=u, velocity=x[1])
        assert got == pytest.approx(expected, rel=1e-13, abs=1e-12)


def test_step_is_exact_for_held_inputs():
    """Exact: two half steps equal one step, and it matches a fine RK4 of tau'."""
    motor = DCMotor()
    args = {"voltage": 7.0, "velocity": -0.4}
    one = motor.step(torque=-0.2, dt=0.01, **args)
    half = motor.step(torque=motor.step(torque=-0.2, dt=0.005, **args), dt=0.005, **args)
    assert half == pytest.approx(one, rel=1e-14)

    tau, h = -0.2, 0.01 / 100
    for _ in range(100):
        k1 = motor.torque_rate(torque=tau, **args)
        k2 = motor.torque_rate(torque=tau + h / 2 * k1, **args)
        k3 = motor.torque_rate(torque=tau + h / 2 * k2, **args)
        k4 = motor.torque_rate(torque=tau + h * k3, **args)
        tau += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert one == pytest.approx(tau, rel=1e-12)


def test_step_limits():
    motor = DCMotor()
    assert motor.step(torque=1.5, voltage=3.0, velocity=0.1, dt=0.0) == 1.5
    settled = motor.step(torque=1.5, voltage=3.0, velocity=0.1, dt=100 * motor.time_constant)
    assert settled == pytest.approx(motor.steady_torque(voltage=3.0, velocity=0.1), rel=1e-14)
    assert motor.steady_torque(voltage=3.0, velocity=0.1) == pytest.approx((3.0 - 1.0) / 0.5)


@pytest.mark.parametrize("field", ["inductance", "resistance", "back_emf"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan])
def test_bad_motor_parameters_are_config_errors(field, value):
    with pytest.raises(ConfigError, match=rf"DCMotor\.{field} must be a finite number > 0"):
        DCMotor(**{field: value})


def test_bad_step_is_a_config_error():
    with pytest.raises(ConfigError, match=r"dt must be a finite number >= 0.*-0\.001"):
        DCMotor().step(torque=0.0, voltage=0.0, velocity=0.0, dt=-0.001)


def test_motor_is_frozen_and_keyword_only():
    motor = DCMotor()
    with pytest.raises(AttributeError):
        motor.back_emf = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        DCMotor(0.05, 0.5, 10.0)  # type: ignore[misc]


def test_add_dcmotor_names_the_joints_when_the_joint_is_wrong():
    spec = load_spec("one_link_arm")
    with pytest.raises(ModelError, match=r"no joint named 'elbow'.*\['shoulder'\]"):
        add_dcmotor(spec, joint="elbow", motor=DCMotor())


def test_add_dcmotor_refuses_a_duplicate_actuator_name():
    spec = load_spec("one_link_arm")
    with pytest.raises(ModelError, match=r"already has an actuator named 'joint_torque'"):
        add_dcmotor(spec, joint="shoulder", motor=DCMotor(), name="joint_torque")


def _analytic_example3(voltages: np.ndarray, *, period: float, h: float) -> np.ndarray:
    """x(T) of Example 3 by classical RK4 of the full (q, q', tau) plant, u held per period."""
    plant = OneLinkArm()
    x = np.array(X0)
    for u in voltages:
        for _ in range(round(period / h)):
            k1 = plant.dynamics(0.0, x, u)
            k2 = plant.dynamics(0.0, x + h / 2 * k1, u)
            k3 = plant.dynamics(0.0, x + h / 2 * k2, u)
            k4 = plant.dynamics(0.0, x + h * k3, u)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _mujoco_example3(voltages: np.ndarray, *, period: float, h: float) -> np.ndarray:
    """x(T) of the MuJoCo arm driven through the Python motor layer, physics step h."""
    motor = DCMotor.from_plant(OneLinkArm())
    spec = load_spec("one_link_arm")
    spec.option.timestep = h
    model = spec.compile()
    data = mujoco.MjData(model)
    joint = joint_id(model, "shoulder")
    q, v = model.jnt_qposadr[joint], model.jnt_dofadr[joint]
    u_adr = model.actuator_ctrladr[actuator_id(model, "joint_torque")]
    data.qpos[q], data.qvel[v] = X0[0], X0[1]
    torque = X0[2]
    for u in voltages:
        for _ in range(round(period / h)):
            torque = motor.step(torque=torque, voltage=u, velocity=data.qvel[v], dt=h)
            data.ctrl[u_adr] = torque
            mujoco.mj_step(model, data)
    return np.array([data.qpos[q], data.qvel[v], torque])


def test_mujoco_arm_with_python_motor_converges_to_the_analytic_plant_at_first_order():
    """Same equations as the analytic simulator (RK4 of the plant); the MuJoCo side's only
    discretisation error is O(h) (Euler step, q' held over the motor step): halving h halves
    the gap (measured after 1 s: 2.1e-3 rad/s in q' at h = 1 ms, 1.06e-3 at 0.5 ms)."""
    voltages = np.random.default_rng(3).uniform(-30.0, 30.0, 100)  # 1 s, held 0.01 s each
    reference = _analytic_example3(voltages, period=0.01, h=5e-4)  # RK4 error ~1e-11 here
    gap_1ms = np.abs(_mujoco_example3(voltages, period=0.01, h=1e-3) - reference)
    gap_half = np.abs(_mujoco_example3(voltages, period=0.01, h=5e-4) - reference)
    assert np.all(gap_1ms < 5e-3), gap_1ms
    assert np.all((gap_1ms / gap_half > 1.8) & (gap_1ms / gap_half < 2.2)), gap_1ms / gap_half


# ------------------------------------------------------------------ limits of a real drive


def test_a_drive_delivers_at_most_its_voltage_and_torque_by_hand():
    motor = DCMotor(voltage_limit=10.0, torque_limit=5.0)
    # 100 V asked, 10 V delivered: tau_inf = 10 / 0.5 = 20, after 0.01 s 20 (1 - e^-0.1)
    assert motor.step(torque=0.0, voltage=100.0, velocity=0.0, dt=0.01) == pytest.approx(
        20.0 * (1.0 - math.exp(-0.1)), rel=1e-14)
    # settled it would be 20 N m; the current limit holds it at 5
    assert motor.step(torque=0.0, voltage=100.0, velocity=0.0, dt=10.0) == 5.0
    assert motor.step(torque=0.0, voltage=-100.0, velocity=0.0, dt=10.0) == -5.0
    # the actuator's own range narrows it further
    assert motor.kernel(0.01, (-2.0, 3.0))[4:].tolist() == [-2.0, 3.0]
    with pytest.raises(ConfigError, match="torque range .* must contain 0"):
        motor.kernel(0.01, (1.0, 3.0))
    with pytest.raises(ConfigError, match="voltage_limit must be a finite number > 0"):
        DCMotor(voltage_limit=0.0)


def _limited_arm(integrator: str):
    import dataclasses

    from fuzzyctl.config.spec import load_experiment

    cfg = load_experiment("ex3_arm_tracking", ("simulation.noise_variance=0.0",))
    motor = dataclasses.replace(cfg.mujoco.motor, voltage_limit=40.0, torque_limit=6.0)
    return dataclasses.replace(cfg, mujoco=dataclasses.replace(
        cfg.mujoco, motor=motor, integrator=integrator, timestep=0.001))


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_the_arm_with_a_limited_drive_saturates_in_the_motor_state(integrator):
    """Ex. 3 asks for more than 40 V and 6 N m at first: the motor state x_3 (what the law
    measures) stays within +-6 N m, every step follows a hand integration of the motor
    with the voltage clipped (RK4: each stage torque clipped too), the law's u is not
    clipped, both engines give the same run, and the verdict counts the saturation."""
    from fuzzyctl.analysis.metrics import compute_metrics
    from fuzzyctl.runner import rollout_mujoco

    cfg = _limited_arm(integrator)
    law = cfg.build_controller()
    runs = [rollout_mujoco(cfg, law, duration=2.0, engine=e) for e in ("compiled", "callback")]
    traj = runs[0]
    for name in ("x", "u", "actuator_force"):
        np.testing.assert_array_equal(getattr(runs[0], name), getattr(runs[1], name))
    assert np.max(np.abs(traj.x[:, 2])) == 6.0 and np.max(np.abs(traj.u)) > 40.0
    h = 0.001

    def clip(v, limit):
        return min(max(v, -limit), limit)

    def f(x, v):
        return np.array([x[1], x[2] - x[1] - 10.0 * math.sin(x[0]),
                         (clip(v, 40.0) - 0.5 * x[2] - 10.0 * x[1]) / 0.05])

    for k in range(0, len(traj) - 1, 7):
        x, v = traj.x[k], traj.u[k]
        if integrator == "Euler":
            want = DCMotor(voltage_limit=40.0, torque_limit=6.0).step(
                torque=x[2], voltage=v, velocity=x[1], dt=h)
            assert traj.x[k + 1, 2] == pytest.approx(want, rel=1e-12, abs=1e-12)
            continue
        ks, stage = [], x.copy()
        for c in (0.0, 0.5, 0.5, 1.0):
            stage = x + c * h * ks[-1] if ks else x.copy()
            stage[2] = clip(stage[2], 6.0)
            ks.append(f(stage, v))
        want = x + h / 6 * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3])
        want[2] = clip(want[2], 6.0)
        np.testing.assert_allclose(traj.x[k + 1], want, rtol=1e-12, atol=1e-12,
                                   err_msg=f"step {k}")
    metrics = compute_metrics(traj)
    assert metrics["saturation_fraction"] > 0.01


def test_the_motor_state_stays_inside_the_actuators_force_range():
    """The geared arm's motor (forcerange +-2 N m at the motor shaft): x_3, the torque the
    law measures, never exceeds what MuJoCo applies."""
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import rollout_mujoco

    cfg = load_experiment("robots/geared_arm", ("simulation.duration=3.0",))
    traj = rollout_mujoco(cfg, cfg.build_controller())
    assert np.max(np.abs(traj.x[:, 2])) <= 2.0
    assert np.max(np.abs(traj.actuator_force)) <= 2.0
