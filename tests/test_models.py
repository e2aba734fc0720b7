"""Physics equivalence of the MJCF models with the analytic plants, their structure and
the loader's errors.

qacc equivalence tolerance: |qacc - x_2'| <= 1e-12 + 1e-12 |x_2'| (measured over 2000 random
states: at most 2.3e-14 rad/s^2 absolute with |x_2'| up to 46 rad/s^2, i.e. round-off).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fuzzyctl.errors import ModelError
from fuzzyctl.plants.analytic import CartPole, OneLinkArm
from fuzzyctl.plants.mujoco.models import (
    actuator_id,
    available_models,
    joint_id,
    load_model,
    load_spec,
    model_path,
)

RTOL = 1e-12
ATOL = 1e-12
N_STATES = 20


class Named:
    """A compiled model with its joint / actuator addresses resolved once, by name."""

    def __init__(self, name: str):
        self.model = load_model(name)
        self.data = mujoco.MjData(self.model)

    def qpos(self, joint: str) -> int:
        return int(self.model.jnt_qposadr[joint_id(self.model, joint)])

    def dof(self, joint: str) -> int:
        return int(self.model.jnt_dofadr[joint_id(self.model, joint)])

    def ctrl(self, actuator: str) -> int:
        return int(self.model.actuator_ctrladr[actuator_id(self.model, actuator)])


@pytest.fixture
def cartpole() -> Named:
    return Named("cartpole")


@pytest.fixture
def arm() -> Named:
    return Named("one_link_arm")


def _cartpole_qacc(m: Named, *, angle, rate, force, cart_pos=0.0, cart_vel=0.0) -> float:
    m.data.qpos[m.qpos("cart_slide")] = cart_pos
    m.data.qvel[m.dof("cart_slide")] = cart_vel
    m.data.qpos[m.qpos("pole_hinge")] = angle
    m.data.qvel[m.dof("pole_hinge")] = rate
    m.data.ctrl[m.ctrl("cart_force")] = force
    mujoco.mj_forward(m.model, m.data)
    assert m.data.ncon == 0, "nominal cart-pole motion must be contact-free"
    return float(m.data.qacc[m.dof("pole_hinge")])


# ---------------------------------------------------------------- qacc equivalence


def test_cartpole_pole_qacc_equals_wangs_x2_dot(cartpole):
    plant = CartPole(disturbance_amplitude=0.0)
    rng = np.random.default_rng(20080101)
    for _ in range(N_STATES):
        angle, rate = rng.uniform(-np.pi, np.pi), rng.uniform(-8.0, 8.0)
        force = rng.uniform(-30.0, 30.0)
        qacc = _cartpole_qacc(
            cartpole,
            angle=angle,
            rate=rate,
            force=force,
            cart_pos=rng.uniform(-2.0, 2.0),
            cart_vel=rng.uniform(-3.0, 3.0),
        )
        expected = plant.dynamics(0.0, np.array([angle, rate]), force)[1]
        assert qacc == pytest.approx(expected, rel=RTOL, abs=ATOL)


def test_cartpole_pole_qacc_ignores_cart_position_and_velocity(cartpole):
    rng = np.random.default_rng(7)
    for _ in range(5):
        angle, rate, force = rng.uniform(-1.5, 1.5), rng.uniform(-5, 5), rng.uniform(-20, 20)
        reference = _cartpole_qacc(cartpole, angle=angle, rate=rate, force=force)
        for cart_pos, cart_vel in rng.uniform(-10.0, 10.0, size=(4, 2)):
            moved = _cartpole_qacc(
                cartpole, angle=angle, rate=rate, force=force, cart_pos=cart_pos, cart_vel=cart_vel
            )
            assert moved == pytest.approx(reference, rel=RTOL, abs=ATOL)


def test_one_link_arm_qacc_equals_example3_x2_dot(arm):
    plant = OneLinkArm()
    q_adr, v_adr, u_adr = arm.qpos("shoulder"), arm.dof("shoulder"), arm.ctrl("joint_torque")
    rng = np.random.default_rng(3)
    for _ in range(N_STATES):
        x = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-8.0, 8.0), rng.uniform(-30, 30)])
        arm.data.qpos[q_adr], arm.data.qvel[v_adr], arm.data.ctrl[u_adr] = x
        mujoco.mj_forward(arm.model, arm.data)
        expected = plant.dynamics(0.0, x, 0.0)[1]  # x_2' uses x_3 = tau, not the voltage
        assert arm.data.qacc[v_adr] == pytest.approx(expected, rel=RTOL, abs=ATOL)


def test_one_link_arm_has_the_printed_d_b_n(arm):
    """D from the mass matrix, B from the passive force, N from the gravity torque."""
    q_adr, v_adr = arm.qpos("shoulder"), arm.dof("shoulder")
    arm.data.qpos[q_adr], arm.data.qvel[v_adr] = np.pi / 2, 2.0
    mujoco.mj_forward(arm.model, arm.data)
    mass = np.zeros((arm.model.nv, arm.model.nv))
    mujoco.mj_fullM(arm.model, arm.data, mass)
    assert mass[v_adr, v_adr] == pytest.approx(1.0, rel=1e-14)
    assert arm.data.qfrc_passive[v_adr] == pytest.approx(-1.0 * 2.0, rel=1e-14)
    assert arm.data.qfrc_bias[v_adr] == pytest.approx(10.0, rel=1e-14)  # N sin(pi/2)


# ---------------------------------------------------------------- sign conventions


def test_positive_pole_angle_and_positive_force_both_tip_the_pole_towards_minus_x(cartpole):
    m = cartpole
    _cartpole_qacc(m, angle=0.3, rate=0.0, force=0.0)
    tip = m.data.site("pole_tip").xpos
    pivot = m.data.body("pole").xpos
    assert tip[0] - pivot[0] == pytest.approx(-1.0 * np.sin(0.3), rel=1e-12)  # 2 l = 1 m
    assert tip[2] - pivot[2] == pytest.approx(np.cos(0.3), rel=1e-12)
    assert _cartpole_qacc(m, angle=0.0, rate=0.0, force=1.0) > 0.0
    assert m.data.qacc[m.dof("cart_slide")] > 0.0  # the force pushes the cart along +x


def test_arm_hangs_down_at_zero_and_positive_q_swings_the_tip_to_plus_x(arm):
    arm.data.qpos[arm.qpos("shoulder")] = 0.0
    mujoco.mj_forward(arm.model, arm.data)
    assert arm.data.site("tip").xpos == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)
    arm.data.qpos[arm.qpos("shoulder")] = 0.5
    mujoco.mj_forward(arm.model, arm.data)
    assert arm.data.site("tip").xpos[0] == pytest.approx(np.sin(0.5), rel=1e-12)


# ---------------------------------------------------------------- structure


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) for i in range(count)]


def test_cartpole_structure_is_pinned(cartpole):
    model = cartpole.model
    assert (model.nq, model.nv, model.nu, model.na) == (2, 2, 1, 0)
    assert _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt) == ["cart_slide", "pole_hinge"]
    assert _names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu) == ["cart_force"]
    assert model.jnt_type.tolist() == [mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE]
    assert model.body("cart").mass[0] == 1.0 and model.body("pole").mass[0] == 0.1
    assert model.opt.gravity.tolist() == [0.0, 0.0, -9.8]
    assert model.actuator_gear[0, 0] == 1.0 and not model.actuator_ctrllimited[0]
    assert model.dof_damping.tolist() == [0.0, 0.0]
    assert model.dof_frictionloss.tolist() == [0.0, 0.0]
    assert model.dof_armature.tolist() == [0.0, 0.0]
    assert model.camera("side").id >= 0
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == (1280, 720)


def test_one_link_arm_structure_is_pinned(arm):
    model = arm.model
    assert (model.nq, model.nv, model.nu, model.na) == (1, 1, 1, 0)
    assert _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt) == ["shoulder"]
    assert _names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu) == ["joint_torque"]
    assert model.dof_damping.tolist() == [1.0]
    assert model.dof_armature.tolist() == [0.0]
    assert model.actuator_gear[0, 0] == 1.0 and not model.actuator_ctrllimited[0]
    assert model.camera("side").id >= 0
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == (1280, 720)


def test_rail_stops_are_off_by_default_and_can_be_enabled():
    def contacts_at_stop(enable: bool) -> int:
        spec = load_spec("cartpole")
        if enable:
            spec.geom("stop_right").conaffinity = 2
        model = spec.compile()
        data = mujoco.MjData(model)
        data.qpos[model.jnt_qposadr[joint_id(model, "cart_slide")]] = 2.3  # cart face at 2.5
        mujoco.mj_forward(model, data)
        return int(data.ncon)

    assert contacts_at_stop(False) == 0
    assert contacts_at_stop(True) > 0


# ---------------------------------------------------------------- loader


def test_available_models_lists_the_packaged_files():
    names = available_models()
    assert {"cartpole", "one_link_arm"} <= set(names)
    assert names == sorted(names)
    for name in names:
        assert model_path(name).is_file()


def test_load_by_path_and_by_spec_give_the_same_model():
    by_name = load_model("cartpole")
    by_path = load_model(model_path("cartpole"))
    by_spec = load_spec("cartpole").compile()
    for model in (by_path, by_spec):
        assert (model.nq, model.nv, model.nu) == (by_name.nq, by_name.nv, by_name.nu)
        assert np.array_equal(model.body_inertia, by_name.body_inertia)


def test_unknown_model_name_lists_the_available_ones():
    with pytest.raises(ModelError, match=r"unknown model 'cartpol'.*'cartpole'.*'one_link_arm'"):
        load_model("cartpol")
    with pytest.raises(ModelError, match="unknown model"):
        load_spec("cartpol")


def test_missing_model_path_says_where_it_looked(tmp_path):
    missing = tmp_path / "nope.xml"
    with pytest.raises(ModelError, match=r"no MJCF file at .*nope\.xml"):
        load_model(missing)


def test_unparsable_model_is_a_model_error(tmp_path):
    broken = tmp_path / "broken.xml"
    broken.write_text(
        "<mujoco><worldbody><body><joint type='nonsense'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ModelError, match="MuJoCo cannot compile"):
        load_model(broken)


def test_wrong_joint_name_lists_the_joints(cartpole):
    with pytest.raises(ModelError, match=r"no joint named 'pole'.*'cart_slide', 'pole_hinge'"):
        joint_id(cartpole.model, "pole")


def test_wrong_actuator_name_lists_the_actuators(arm):
    with pytest.raises(ModelError, match=r"no actuator named 'motor'.*\['joint_torque'\]"):
        actuator_id(arm.model, "motor")


def test_names_resolve_to_the_right_indices(cartpole):
    assert joint_id(cartpole.model, "cart_slide") == 0
    assert joint_id(cartpole.model, "pole_hinge") == 1
    assert actuator_id(cartpole.model, "cart_force") == 0
