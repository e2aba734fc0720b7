"""Physics variants (fuzzyctl.plants.mujoco.variants; the physics table is
tests/test_physics_table.py).

What fails here: an override that does not reach the compiled MjModel (or reaches it with
the wrong physics: a longer pole must have the inertia of a longer uniform rod, read back
from MuJoCo's own mass matrix), a wrong name or key that is silently ignored, and an
actuator limit that does not limit.
"""

from __future__ import annotations

import dataclasses
import json
import math

import mujoco
import numpy as np
import pytest

from fuzzyctl.config.spec import load_experiment
from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.plants.mujoco.models import load_spec
from fuzzyctl.plants.mujoco.plant import build_variant_model, configured_model, variant_config
from fuzzyctl.plants.mujoco.variants import ModelOverrides, apply_overrides, parse_overrides
from fuzzyctl.runner import rollout_mujoco
from fuzzyctl.studies.physics_variants import QUICK_HORIZON, VARIANTS, Variant

EX1 = load_experiment("ex1_pendulum")
EX3 = load_experiment("ex3_arm_tracking")
POLE_MASS, POLE_LENGTH = 0.1, 1.0  # models/cartpole.xml: uniform rod, 2 l = 1 m


def _variant_of(name: str, robot: str = "cartpole") -> Variant:
    return next(v for v in VARIANTS if v.robot == robot and v.name == name)


def _build(overrides: dict, config=EX1.mujoco) -> mujoco.MjModel:
    return build_variant_model(config, parse_overrides(overrides))


def _mass_matrix(model: mujoco.MjModel, qpos: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's joint-space inertia matrix and bias forces (gravity; zero velocity) at qpos."""
    data = mujoco.MjData(model)
    for joint, value in qpos.items():
        data.qpos[model.joint(joint).qposadr[0]] = value
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return full, data.qfrc_bias.copy()


# --------------------------------------------------------------------------- overrides


def test_the_empty_overrides_compile_the_nominal_model():
    nominal = build_variant_model(EX1.mujoco, ModelOverrides())
    assert ModelOverrides().empty and ModelOverrides().summary() == "nominal"
    assert nominal.opt.timestep == EX1.mujoco.timestep
    np.testing.assert_array_equal(nominal.body_mass, _build({}).body_mass)


def test_mass_scale_and_mass_value_scale_mass_and_inertia_and_keep_the_com():
    nominal = _build({})
    pole = nominal.body("pole").id
    scaled = _build({"bodies": [{"name": "pole", "mass_scale": 1.3}]})
    assert scaled.body_mass[pole] == pytest.approx(0.13, rel=1e-12)
    np.testing.assert_allclose(scaled.body_inertia[pole], 1.3 * nominal.body_inertia[pole],
                               rtol=1e-12)
    np.testing.assert_allclose(scaled.body_ipos[pole], nominal.body_ipos[pole])
    valued = _build({"bodies": [{"name": "pole", "mass": 0.05}]})
    assert valued.body_mass[pole] == pytest.approx(0.05, rel=1e-12)
    np.testing.assert_allclose(valued.body_inertia[pole], 0.5 * nominal.body_inertia[pole],
                               rtol=1e-12)
    cart = nominal.body("cart").id
    assert scaled.body_mass[cart] == nominal.body_mass[cart]  # only the named body


def test_pole_length_plus_30_percent_is_a_longer_uniform_rod_of_the_same_mass():
    s = 1.3
    model = _build({"bodies": [{"name": "pole", "length_scale": s}]})
    pole = model.body("pole")
    length = s * POLE_LENGTH
    assert pole.mass[0] == pytest.approx(POLE_MASS, rel=1e-12)
    np.testing.assert_allclose(pole.ipos, [0.0, 0.0, length / 2], atol=1e-12)
    rod = POLE_MASS * length**2 / 12  # about the centre, perpendicular to the rod
    np.testing.assert_allclose(pole.inertia[:2], [rod, rod], rtol=1e-12)
    geom = model.geom("pole")
    assert geom.size[1] == pytest.approx(length / 2)  # capsule half-length from fromto
    assert geom.pos[2] == pytest.approx(length / 2)
    assert model.site("pole_tip").pos[2] == pytest.approx(length)
    # MuJoCo's own dynamics: the hinge's inertia is m L^2 / 3 about the end, the gravity
    # torque at 90 degrees is m g L / 2.
    full, bias = _mass_matrix(model, {"pole_hinge": math.pi / 2})
    hinge = model.joint("pole_hinge").dofadr[0]
    assert full[hinge, hinge] == pytest.approx(POLE_MASS * length**2 / 3, rel=1e-9)
    assert abs(bias[hinge]) == pytest.approx(POLE_MASS * 9.8 * length / 2, rel=1e-9)


def test_arm_length_scale_gives_d_times_s_squared_and_n_times_s():
    for s in (0.7, 1.3):
        model = _build({"bodies": [{"name": "link", "length_scale": s}]}, EX3.mujoco)
        full, bias = _mass_matrix(model, {"shoulder": math.pi / 2})
        assert full[0, 0] == pytest.approx(s * s * 1.0, rel=1e-9)  # D = 1 kg m^2
        assert abs(bias[0]) == pytest.approx(s * 10.0, rel=1e-9)  # N = 10 N m (g = 9.81)


def test_joint_geom_actuator_and_timestep_overrides_reach_the_compiled_model():
    model = _build({
        "joints": [{"name": "pole_hinge", "frictionloss": 0.01, "damping": 0.02,
                    "armature": 0.003}, {"name": "cart_slide", "damping": 1.5}],
        "geoms": [{"name": "stop_left", "contype": 4, "conaffinity": 2,
                   "pos": [-0.3, 0.0, 0.5], "friction": [0.5, 0.01, 0.001]}],
        "actuators": [{"name": "cart_force", "gear": 2.0, "ctrlrange": [-3.0, 3.0],
                       "forcerange": [-1.0, 1.0]}],
        "timestep": 0.005,
    })
    hinge, slide = model.joint("pole_hinge").dofadr[0], model.joint("cart_slide").dofadr[0]
    assert model.dof_frictionloss[hinge] == 0.01 and model.dof_frictionloss[slide] == 0.0
    assert model.dof_damping[hinge] == 0.02 and model.dof_damping[slide] == 1.5
    assert model.dof_armature[hinge] == 0.003
    stop = model.geom("stop_left")
    assert (stop.contype[0], stop.conaffinity[0]) == (4, 2)
    np.testing.assert_allclose(stop.pos, [-0.3, 0.0, 0.5])
    np.testing.assert_allclose(stop.friction, [0.5, 0.01, 0.001])
    assert model.geom("stop_right").conaffinity[0] == 0  # untouched
    actuator = model.actuator("cart_force")
    assert actuator.gear[0] == 2.0
    assert bool(actuator.ctrllimited[0]) and bool(actuator.forcelimited[0])
    np.testing.assert_allclose(actuator.ctrlrange, [-3.0, 3.0])
    np.testing.assert_allclose(actuator.forcerange, [-1.0, 1.0])
    assert model.opt.timestep == 0.005


def test_a_variant_timestep_reaches_the_rollout_through_variant_config():
    overrides = parse_overrides({"timestep": 0.005})
    cfg = dataclasses.replace(EX1, mujoco=variant_config(EX1.mujoco, overrides))
    assert cfg.mujoco.physics_step == 0.005 and cfg.mujoco.overrides == overrides
    assert variant_config(EX1.mujoco, ModelOverrides()) == EX1.mujoco
    for model in (None, build_variant_model(cfg.mujoco, overrides)):
        traj = rollout_mujoco(cfg, cfg.build_controller(), duration=0.05, model=model)
        np.testing.assert_allclose(np.diff(traj.t), 0.005)


def test_overrides_in_an_experiment_file_reach_the_compiled_model():
    cfg = load_experiment("ex1_pendulum", (
        'mujoco.overrides.bodies=[{name = "pole", mass_scale = 1.3}]',
        'mujoco.overrides.joints=[{name = "pole_hinge", frictionloss = 0.01}]'))
    model = configured_model(cfg.mujoco)
    nominal = configured_model(EX1.mujoco)
    assert model.body("pole").mass[0] == pytest.approx(1.3 * nominal.body("pole").mass[0])
    assert model.joint("pole_hinge").frictionloss[0] == 0.01
    with pytest.raises(ModelError, match="no joint named 'pole_hing'"):
        configured_model(load_experiment("ex1_pendulum", (
            'mujoco.overrides.joints=[{name = "pole_hing", damping = 1.0}]',)).mujoco)


def test_overrides_round_trip_through_plain_data():
    overrides = _variant_of("end_stops_near").overrides
    assert parse_overrides(json.loads(json.dumps(overrides.to_data()))) == overrides
    assert "stop_left: conaffinity=2, pos=(-0.5, 0, 0.5)" in overrides.summary()


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize(("kind", "entry", "names"), [
    ("bodies", {"name": "pendulum", "mass_scale": 2.0},
     r"its bodies are \['world', 'cart', 'pole'\]"),
    ("joints", {"name": "hinge", "damping": 1.0}, r"its joints are \['cart_slide', "
                                                  r"'pole_hinge'\]"),
    ("geoms", {"name": "stop", "conaffinity": 2}, r"its geoms are \['floor', 'rail', "
                                                  r"'stop_left', 'stop_right', 'cart', 'pole'\]"),
    ("actuators", {"name": "force", "gear": 2.0}, r"its actuators are \['cart_force'\]"),
])
def test_a_wrong_name_lists_the_names_of_that_kind(kind, entry, names):
    with pytest.raises(ModelError, match=rf"no \w+ named '{entry['name']}'; {names}"):
        _build({kind: [entry]})


def test_a_wrong_name_leaves_the_spec_unchanged():
    spec = load_spec("cartpole")
    overrides = parse_overrides({"joints": [{"name": "pole_hinge", "frictionloss": 0.5}],
                                 "actuators": [{"name": "nope", "gear": 3.0}]})
    with pytest.raises(ModelError, match="no actuator named 'nope'"):
        apply_overrides(spec, overrides)
    assert spec.joint("pole_hinge").frictionloss == 0.0


@pytest.mark.parametrize(("data", "message"), [
    ({"bodys": []}, r"unknown key overrides\.bodys; allowed keys here: actuators, bodies, "
                    r"geoms, joints, timestep"),
    ({"joints": [{"name": "pole_hinge", "frictionlos": 0.1}]},
     r"unknown key overrides\.joints\[0\]\.frictionlos; allowed keys here: armature, "
     r"damping, frictionloss, name"),
    ({"actuators": [{"name": "cart_force", "limit": 1.0}]},
     r"unknown key overrides\.actuators\[0\]\.limit"),
    ({"joints": [{"name": "pole_hinge", "damping": "lots"}]},
     r"overrides\.joints\[0\]\.damping must be a number"),
])
def test_unknown_keys_and_ill_typed_values_are_refused_by_name(data, message):
    with pytest.raises(ConfigError, match=message):
        parse_overrides(data)


@pytest.mark.parametrize(("data", "message"), [
    ({"joints": [{"name": "j", "damping": -1.0}]}, r"joint 'j' damping must be finite and >= 0"),
    ({"actuators": [{"name": "a", "ctrlrange": [1.0, -1.0]}]}, r"ctrlrange must be two finite"),
    ({"bodies": [{"name": "b", "mass": 1.0, "mass_scale": 2.0}]}, r"mass or mass_scale"),
    ({"bodies": [{"name": "b", "length_scale": 0.0}]}, r"length_scale must be finite and > 0"),
    ({"joints": [{"name": "j", "damping": 1.0}, {"name": "j", "frictionloss": 1.0}]},
     r"'j' is overridden twice"),
    ({"timestep": -0.01}, r"timestep must be finite and > 0"),
])
def test_bad_values_are_refused_when_the_overrides_are_built(data, message):
    with pytest.raises(ConfigError, match=message):
        parse_overrides(data)


def test_length_scale_refuses_mesh_geoms():
    spec = load_spec("cartpole")
    mesh = spec.add_mesh(name="box")
    mesh.uservert = [0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]
    spec.body("pole").add_geom(name="shell", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="box")
    with pytest.raises(ModelError, match="geom 'shell' is a mesh"):
        apply_overrides(spec, parse_overrides({"bodies": [{"name": "pole",
                                                           "length_scale": 1.3}]}))


# --------------------------------------------------------------------------- physics


def test_a_force_limit_caps_the_applied_force_while_the_law_asks_for_more():
    limit = 1.5
    variant = _variant_of("force_limit")
    assert variant.overrides.actuators[0].forcerange == (-limit, limit)
    cfg = variant.config(horizon=QUICK_HORIZON)
    model = build_variant_model(cfg.mujoco, variant.overrides)
    applied = []
    traj = rollout_mujoco(cfg, cfg.build_controller("afbc"), model=model,
                          on_step=lambda m, d, k: applied.append(float(d.actuator_force[0])))
    applied = np.abs(applied)
    asked = np.abs(traj.u[:-1])  # u held during step k -> k + 1
    assert np.max(applied) <= limit + 1e-12
    over = asked > limit + 0.05  # the disturbance is 0.01 N
    assert np.count_nonzero(over) > 0, "the law never asked for more than the limit"
    np.testing.assert_allclose(applied[over], limit, rtol=1e-12)
