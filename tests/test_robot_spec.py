"""Plant specs for robots of your own (fuzzyctl.config.robot_spec): what is derived from the model,
what is refused and how it says so, pkg:// model paths, and end-to-end runs of models that
are not in models/ (a temporary MJCF, dm_control's installed suite models)."""

from __future__ import annotations

import json
import math
import re

import mujoco
import numpy as np
import pytest

from fuzzyctl.cli import main
from fuzzyctl.config.design import EX1_STEPS, HINGE_RANGE, default_afbc
from fuzzyctl.config.experiment import (
    ExperimentConfig,
    MujocoConfig,
    experiment_path,
    read_experiment_data,
)
from fuzzyctl.config.robot_check import law_slope, loop_gain
from fuzzyctl.config.robot_spec import complete_experiment_data
from fuzzyctl.config.spec import check_spec, designed_data, load_experiment, validate_mujoco
from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.plants.motor import DCMotor
from fuzzyctl.plants.mujoco.models import load_model, model_path
from fuzzyctl.plants.mujoco.plant import configured_model
from fuzzyctl.runner import rollout_mujoco
from fuzzyctl.sim.trajectory import Trajectory

ROBOT_XML = """
<mujoco model="tmp_robot">
  <compiler angle="radian"/>
  <option timestep="0.005"/>
  <worldbody>
    <body name="link">
      <joint name="hinge" type="hinge" axis="0 -1 0" range="-1 1" damping="0.5"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.02" mass="0.5"/>
    </body>
    <body name="ballbody" pos="1 0 0">
      <joint name="ball" type="ball"/>
      <geom name="ball" type="sphere" size="0.05" mass="0.1"/>
    </body>
    <body name="cart" pos="0 0 1">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <geom name="cart" type="box" size="0.1 0.1 0.1" mass="1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau" joint="hinge" gear="2" ctrlrange="-5 5"/>
    <motor name="push" joint="slide"/>
  </actuator>
</mujoco>
"""

SPEC = """
name = "tmp_robot"
x0 = [0.1, 0.0]
[reference]
amplitudes = [0.3]
frequencies = [1.0]
[simulation]
duration = 2.0
[mujoco]
model = "robot.xml"
joint = "hinge"
actuator = "tau"
timestep = 0.005
"""


@pytest.fixture
def spec(tmp_path):
    """A plant spec beside its own MJCF file, in a folder that is not models/."""
    (tmp_path / "robot.xml").write_text(ROBOT_XML)
    path = tmp_path / "robot.toml"
    path.write_text(SPEC)
    return path


def with_lines(path, *lines):
    """The spec at ``path`` with ``lines`` added to its [mujoco] table (its last table)."""
    path.write_text(path.read_text() + "\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------ what is derived


def test_a_spec_without_plant_or_afbc_gets_the_paper_controller_derived(spec):
    cfg = load_experiment(spec)
    assert cfg.plant is None and cfg.default_backend == "mujoco"
    first, second = cfg.afbc.steps
    # alpha_1 = y_m' - k_1 z_1 (exact kinematics), k_1 a fifth of the inner loop's rate
    # at the 0.005 s step: 0.5 x 0.75^2 / 0.005 / 5
    assert (first.fuzzy, first.k) == (False, pytest.approx(0.5 * 0.75**2 / 0.005 / 5))
    # Ex. 1's u carried over to this hinge's input gain G = gear / inertia: a 0.5 kg rod of
    # 0.5 m about its end, m L^2 / 3, behind gear 2 (the capsule's caps add a little)
    g = 4.0 / second.k
    assert g == pytest.approx(2.0 / (0.5 * 0.5**2 / 3), rel=0.05)
    assert second.fuzzy and (second.rate_psi * g, second.rate_theta * g) == pytest.approx(
        (70.0, 8.0), rel=1e-5)
    assert cfg.afbc.gamma_power == 1 and cfg.afbc.feedforward
    position, velocity = second.memberships
    # 0.3 sin t spans [0, 0.3] in 2 s (< pi), widened by a quarter of its span on each side,
    # at least 0.1 rad
    assert position.centres == pytest.approx((-0.1, 0.025, 0.15, 0.275, 0.4))
    assert position.widths == pytest.approx((0.0625,) * 5)  # neighbours cross at exp(-1/2)
    # its speed reaches 0.3 rad/s: x 1.25 is under the floor of a quarter of 2 rad/s
    assert velocity.centres == pytest.approx((-0.5, -0.25, 0.0, 0.25, 0.5))


def test_unlimited_joints_use_the_stated_defaults_around_the_reference_offset(spec):
    mj = MujocoConfig(model=str(spec.parent / "robot.xml"), joint="slide", actuator="push")
    _, slide = default_afbc(configured_model(mj), mj).steps
    assert slide.memberships[0].centres == pytest.approx((-1.0, -0.5, 0.0, 0.5, 1.0))  # m
    assert slide.memberships[1].centres == pytest.approx((-1.0, -0.5, 0.0, 0.5, 1.0))  # m/s
    hinge = MujocoConfig(model="one_link_arm", joint="shoulder", actuator="joint_torque")
    _, step = default_afbc(configured_model(hinge), hinge, centre=3.0).steps
    low, *_, high = step.memberships[0].centres
    assert (low, high) == pytest.approx((3.0 - HINGE_RANGE, 3.0 + HINGE_RANGE))


def test_the_motor_torque_range_comes_from_the_actuator_or_from_gravity(spec):
    arm = MujocoConfig(model="one_link_arm", joint="shoulder", actuator="joint_torque",
                       motor=DCMotor())
    steps = default_afbc(configured_model(arm), arm).steps
    assert len(steps) == 3 and (steps[2].rate_psi, steps[2].coupling) == (60.0, 1.0)
    # Unlimited: the largest holding torque over +-pi/2, N sin(pi/2) = 10 N m (Ex. 3's range).
    assert steps[2].memberships[2].centres[-1] == pytest.approx(10.0, rel=1e-9)
    limited = MujocoConfig(model=str(spec.parent / "robot.xml"), joint="hinge",
                           actuator="tau", motor=DCMotor())
    centres = default_afbc(configured_model(limited), limited).steps[2].memberships[2].centres
    assert centres == pytest.approx((-5.0, -2.5, 0.0, 2.5, 5.0))  # ctrlrange="-5 5"
    geared = load_experiment("robots/geared_arm")  # forcerange +-2 N m (the motor's), gear 20
    assert geared.afbc.steps[2].memberships[2].centres == pytest.approx((-2, -1, 0, 1, 2))


def test_a_partial_afbc_table_replaces_only_the_keys_it_gives(spec):
    with_lines(spec, "[afbc]", "feedforward = true", "[afbc.steps.1]", "k = 6.0",
               "lam = 0.3")
    cfg = load_experiment(spec, ("afbc.steps.0.k=5.0",))
    assert cfg.afbc.feedforward and cfg.afbc.steps[0].k == 5.0
    step = cfg.afbc.steps[1]
    (spec.parent / "plain.toml").write_text(SPEC)  # the same robot, nothing given
    derived = load_experiment(spec.parent / "plain.toml").afbc.steps[1]
    assert (step.k, step.lam, step.rate_psi) == (6.0, 0.3, derived.rate_psi)
    assert derived.rate_psi * 4.0 / derived.k == pytest.approx(EX1_STEPS[1]["rate_psi"],
                                                              rel=1e-5)
    assert len(step.memberships) == 2  # still derived
    made_fuzzy = load_experiment(spec, ("afbc.steps.0.fuzzy=true",)).afbc.steps[0]
    assert made_fuzzy.fuzzy and made_fuzzy.memberships[0].centres[-1] == pytest.approx(0.4)


def test_a_complete_afbc_table_is_used_as_it_is_without_loading_a_model():
    data = read_experiment_data("ex1_pendulum")
    data["mujoco"]["model"] = "no_such_model"  # would fail if anything were derived
    assert complete_experiment_data(data) == data


@pytest.mark.parametrize(("table", "message"), [
    ('steps = [{ k = 1.0 }]', r"afbc\.steps has 1 entries but the MuJoCo plant has order 2 "
                              r"\(without mujoco\.motor\); give 2 step tables"),
    ('steps = { 7 = { k = 1.0 } }', r"afbc\.steps\.7: steps are numbered 0\.\.1"),
])
def test_afbc_steps_of_the_wrong_count_are_refused(spec, table, message):
    with_lines(spec, "[afbc]", table)
    with pytest.raises(ConfigError, match=message):
        load_experiment(spec)


def test_without_a_mujoco_table_nothing_can_be_derived(tmp_path):
    path = tmp_path / "bare.toml"
    path.write_text('name = "bare"\nplant = "cartpole"\nx0 = [0.0, 0.0]\n'
                    "[reference]\n[simulation]\nduration = 1.0\n")
    with pytest.raises(ConfigError, match=r"no \[mujoco\] table to derive it from"):
        load_experiment(path)


# ------------------------------------------------------------------ what is refused


@pytest.mark.parametrize(("extra", "error", "message"), [
    (['model = "missing.xml"'], ModelError, r"no MJCF file at .*missing\.xml"),
    (['model = "broken.xml"'], ModelError,
     r"MuJoCo cannot compile .*broken\.xml: .*unknown transmission target 'nojoint'"),
    (['joint = "knee"'], ModelError,
     r"model has no joint named 'knee'; its joints are \['hinge', 'ball', 'slide'\]"),
    (['actuator = "thrust"'], ModelError,
     r"model has no actuator named 'thrust'; its actuators are \['tau', 'push'\]"),
    (['joint = "ball"'], ModelError,
     r"joint 'ball' is a ball joint; x_1 needs a single-degree-of-freedom hinge or slide "
     r"joint; the model's are \['hinge', 'slide'\]"),
    (['actuator = "push"'], ModelError,
     r"actuator 'push' drives joint 'slide'; the actuator must drive joint 'hinge' or a "
     r"joint of one of its parent bodies; the actuators that do: \['tau'\]"),
    (["control_period = 0.0125"], ConfigError,
     r"mujoco\.control_period 0\.0125 must be a whole multiple \(>= 1\) of the step 0\.005"),
    (["timestep = 0.0"], ConfigError, r"mujoco\.timestep must be finite and > 0, got 0\.0"),
    (['overrides = { actuators = [{ name = "tau", gear = -2.0 }] }'], ModelError,
     r"actuator 'tau' accelerates joint 'hinge' the negative way .*Assumption 4\.2.*"
     r'gear = 2 '),
    (["motor = { inductance = 0.05, resistance = 0.5, back_emf = 1.0 }"], ConfigError,
     r"x0 must have 3 entries \(q, q', motor torque\) for this MuJoCo plant"),
])
def test_each_problem_is_refused_with_what_to_change(spec, extra, error, message):
    (spec.parent / "broken.xml").write_text(ROBOT_XML.replace('joint="slide"/>',
                                                              'joint="nojoint"/>'))
    text = spec.read_text()
    for line in extra:  # later keys of a TOML table may not repeat: replace in place
        key = line.split("=", 1)[0].strip()
        text = re.sub(rf"^{key} = .*$", line, text, flags=re.M) if re.search(
            rf"^{key} = ", text, flags=re.M) else text + line + "\n"
    spec.write_text(text)
    with pytest.raises(error, match=message):
        check_spec(spec)


def test_check_warns_when_the_reference_leaves_the_joints_range(spec):
    xml = spec.parent / "robot.xml"  # without angle="radian", range="-1 1" is in degrees
    xml.write_text(ROBOT_XML.replace('<compiler angle="radian"/>', ""))
    report = check_spec(spec)
    assert any(re.search(r"the reference spans \[0, 0\.3\], beyond the joint's range "
                         r"\[-0\.0174533, 0\.0174533\]", w) for w in report.warnings)
    assert "warnings:" in report.text()


ACROBOT_XML = """
<mujoco model="tmp_acrobot">
  {compiler}
  <option timestep="0.01"/>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 -1 0" {shoulder}/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.02" mass="0.5" contype="0"
            conaffinity="0"/>
      <body name="lower" pos="0 0 -0.5">
        <joint name="elbow" type="hinge" axis="0 -1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.02" mass="0.5" contype="0"
              conaffinity="0"/>
      </body>
    </body>
    <body name="sled" pos="0 1 0">
      <joint name="rail" type="slide" axis="1 0 0" {rail}/>
      <geom type="box" size="0.1 0.1 0.1" mass="1" contype="2" conaffinity="0"/>
    </body>
    <geom name="stop" type="box" pos="2 1 0" size="0.05 0.2 0.2" contype="0" conaffinity="2"/>
  </worldbody>
  <actuator><motor name="elbow_motor" joint="elbow"/></actuator>
</mujoco>
"""

ACROBOT_SPEC = """
name = "tmp_acrobot"
x0 = [0.1, 0.0]
[reference]
amplitudes = [0.2]
frequencies = [1.0]
[simulation]
duration = 2.0
[mujoco]
model = "acrobot.xml"
joint = "elbow"
actuator = "elbow_motor"
timestep = 0.01
"""


def _acrobot(tmp_path, *, compiler='<compiler angle="radian"/>', shoulder="", rail="",
             spec=ACROBOT_SPEC):
    (tmp_path / "acrobot.xml").write_text(ACROBOT_XML.format(
        compiler=compiler, shoulder=shoulder, rail=rail))
    path = tmp_path / "acrobot.toml"
    path.write_text(spec)
    return path


def test_check_names_the_passive_shoulder_and_that_nothing_bounds_it(tmp_path):
    report = check_spec(_acrobot(tmp_path))
    text = report.text()
    assert ("joint 'shoulder' (hinge, 1 DOF, qpos[0]): passive: no actuator drives it; "
            "bounded by nothing") in text
    # the sled's box (contype 2) meets the stop (conaffinity 2): an end stop bounds it
    assert ("joint 'rail' (slide, 1 DOF, qpos[2]): passive: no actuator drives it; bounded "
            "by contacts it can make with stop") in text
    assert [w for w in report.warnings if "has no range and touches nothing" in w] == [
        "joint 'shoulder' (passive) has no range and touches nothing: it is free to move "
        "anywhere, no verdict criterion can fail it, and the law does not see it; give it "
        "a range (or end stops) if its travel matters"]


def test_check_gives_a_passive_joints_range_in_the_unit_the_file_used(tmp_path):
    # no angle="radian": range="-45 45" is degrees, +-pi/4 = +-0.785398 rad compiled
    report = check_spec(_acrobot(tmp_path, compiler="", shoulder='range="-45 45"'))
    assert ("joint 'shoulder' (hinge, 1 DOF, qpos[0]): passive: no actuator drives it; "
            "bounded by its range [-0.785398, 0.785398] rad (the model file's "
            'range="-45 45" is in degrees: its <compiler> has no angle="radian")') in report.text()
    assert "angles in the model file are in degrees" in report.text()
    report = check_spec(_acrobot(tmp_path, shoulder='range="-0.5 0.5"'))
    assert ("bounded by its range [-0.5, 0.5] rad (the model file gives radians: "
            'angle="radian")') in report.text()


def test_check_flags_an_x0_outside_the_joints_range_with_its_unit(spec):
    xml = spec.parent / "robot.xml"  # without angle="radian", range="-1 1" is in degrees
    xml.write_text(ROBOT_XML.replace('<compiler angle="radian"/>', ""))
    report = check_spec(spec)
    assert ("  joint 'hinge': hinge, range [-0.0174533, 0.0174533] rad (the model file's "
            'range="-1 1" is in degrees: its <compiler> has no angle="radian")') in report.text()
    warnings = report.warnings
    assert ("x0[0] = 0.1 rad is outside joint 'hinge''s range [-0.0174533, 0.0174533] rad "
            '(the model file\'s range="-1 1" is in degrees: its <compiler> has no '
            'angle="radian"): the joint starts past its limit; x0 lies inside the range read '
            'as radians: add angle="radian" to the file\'s <compiler> if it meant them'
            ) in warnings
    xml.write_text(ROBOT_XML)  # radians: x0 = 0.1 is inside [-1, 1]
    assert not any("x0[0]" in w for w in check_spec(spec).warnings)


def test_check_flags_another_joint_that_starts_outside_its_range(tmp_path):
    report = check_spec(_acrobot(tmp_path, rail='range="0.5 1"'))
    assert ("joint 'rail' starts at its qpos0 = 0 m, outside its range [0.5, 1] m"
            in report.warnings)


def test_check_flags_x0_and_reference_beyond_the_verdicts_bounds():
    # dm_control's pendulum is upright at q = 0: the verdict bounds it by +-pi/2
    report = check_spec("robots/dmc_pendulum", ("x0=[2.0, 0.0]", "reference.amplitudes=[2.0]"))
    assert "verdict bounds of x_1: [-1.571, 1.571] rad (gravity tips it: upright at 0 rad" \
        in report.text()
    assert any(w.startswith("x0[0] = 2 is outside the verdict's bounds of x_1 [-1.571, "
                            "1.571]") and w.endswith("the run fails at t = 0")
               for w in report.warnings)
    assert any(w.startswith("the reference spans [-2, 2], beyond the verdict's bounds")
               for w in report.warnings)


GAIN_XML = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.01" gravity="0 0 0"/>
  <worldbody>
    <body name="link">
      <joint name="hinge" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 -0.1" mass="0.1" diaginertia="1e-6 1e-6 1e-6"/>
    </body>
  </worldbody>
  <actuator><motor name="tau" joint="hinge" gear="{gear}"/></actuator>
</mujoco>
"""

GAIN_SPEC = """
name = "tmp_gain"
x0 = [0.0, 0.0]
[reference]
amplitudes = [0.1]
frequencies = [1.0]
[simulation]
duration = 1.0
[afbc]
gamma_power = 1
[[afbc.steps]]
k = 8.0
fuzzy = false
[[afbc.steps]]
k = 4.0
fuzzy = false
[mujoco]
model = "gain.xml"
joint = "hinge"
actuator = "tau"
timestep = 0.01
"""


@pytest.mark.parametrize("gear", [200.0, 0.01])
def test_check_estimates_the_loop_gain_that_makes_u_chatter(tmp_path, gear):
    # a known-model last step: u = -z_1 - 4 z_2, z_2 = x_2 + 8 z_1, so |du/dx_2| = 4;
    # the input gain is gear / I with I = m L^2 + I_yy = 0.1 * 0.1^2 + 1e-6 about the hinge;
    # one 0.01 s period: lambda = 0.01 * gear / I * 4
    (tmp_path / "gain.xml").write_text(GAIN_XML.format(gear=gear))
    (tmp_path / "gain.toml").write_text(GAIN_SPEC)
    report = check_spec(tmp_path / "gain.toml")
    expected = 0.01 * gear / (0.1 * 0.1**2 + 1e-6) * 4.0
    gain = loop_gain(report.config, validate_mujoco(report.config), 1)
    assert gain.law_gain == pytest.approx(4.0, rel=1e-6)
    assert gain.value == pytest.approx(expected, rel=1e-6)
    assert any(x.startswith("loop gain of one control period at x0: lambda = T g = 0.01 s x ")
               and f"= {expected:.3g} (" in x for x in report.lines)
    chatter = [w for w in report.warnings if w.startswith("the loop gain of one control")]
    if gear == 200.0:  # lambda ~ 8000: u flips every period
        assert len(chatter) == 1 and "above 2 the error grows" in chatter[0]
        assert f"below {0.01 / expected:.3g} s" in chatter[0]
    else:  # lambda ~ 0.4
        assert chatter == []


def test_check_estimates_how_far_noise_moves_u(tmp_path):
    # u = -z_1 - 4 z_2 with z_2 = x_2 + 8 z_1: du/dx_1 = -1 - 4 * 8 = -33; sigma = 0.1
    (tmp_path / "gain.xml").write_text(GAIN_XML.format(gear=1.0))
    (tmp_path / "gain.toml").write_text(GAIN_SPEC.replace(
        "duration = 1.0", "duration = 1.0\nnoise_variance = 0.01"))
    report = check_spec(tmp_path / "gain.toml")
    assert law_slope(report.config, 0) == pytest.approx(-33.0, rel=1e-6)
    assert ("measurement noise: each noise sample moves u by about |du/dx_1| sigma = 33 x 0.1 "
            "= 3.3 at x0") in report.lines


def test_a_mujoco_only_spec_refuses_the_analytic_backend_and_the_ideal_controller(spec):
    cfg = load_experiment(spec)
    with pytest.raises(ConfigError, match=r"has no analytic plant .*use --backend mujoco"):
        cfg.build_plant()
    with pytest.raises(ConfigError, match=r"no ideal controller: ideal backstepping cancels "
                                          r"the exact analytic model"):
        cfg.build_controller("ideal")
    assert cfg.available_controllers() == ["afbc"]
    data = designed_data(spec)
    del data["mujoco"]
    with pytest.raises(ConfigError, match=r"no plant and no \[mujoco\] table: nothing to run"):
        load_experiment_from(data)


def load_experiment_from(data):
    from fuzzyctl.core.data import from_data

    return from_data(ExperimentConfig, data)


def test_run_refuses_a_bad_spec_before_writing_any_results(spec, tmp_path, capsys):
    with_lines(spec, 'overrides = { actuators = [{ name = "tau", gear = -2.0 }] }')
    out = tmp_path / "out"
    assert main(["run", str(spec), "--no-video", "--out", str(out)]) == 2
    assert "the negative way" in capsys.readouterr().err and not out.exists()
    assert main(["run", str(spec), "--backend", "analytic", "--out", str(out)]) == 2
    assert "no analytic plant" in capsys.readouterr().err and not out.exists()


# ------------------------------------------------------------------ end to end


def test_a_spec_in_a_temporary_folder_runs_end_to_end(spec, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the spec's model path is relative to the spec file
    # 5 s: the verdict judges from 1 s on over half the reference's period (pi s)
    code = main(["run", spec.name, "--backend", "mujoco", "--duration", "5", "--no-video",
                 "--out", "tmp"])
    assert code == 0, capsys.readouterr().err
    (run_dir,) = (tmp_path / "tmp" / "tmp_robot").iterdir()
    traj = Trajectory.load(run_dir / "trajectory.npz")
    assert traj.success and traj.t[-1] == pytest.approx(5.0)
    assert np.max(np.abs(traj.x[:, 0] - traj.y_m)[100:]) < 0.1  # settled onto y_m
    config = json.loads((run_dir / "config.json").read_text())
    assert "plant" not in config and config["mujoco"]["model"] == str(tmp_path / "robot.xml")
    assert len(config["afbc"]["steps"]) == 2  # the derived design is recorded


def test_spec_overrides_change_the_compiled_model(spec):
    with_lines(spec, 'overrides = { bodies = [{ name = "link", mass = 0.8 }], joints = '
               '[{ name = "hinge", frictionloss = 0.3 }], timestep = 0.0025 }')
    cfg = load_experiment(spec)
    model = configured_model(cfg.mujoco)
    nominal = load_model(spec.parent / "robot.xml")
    assert model.body("link").mass[0] == pytest.approx(0.8)
    assert nominal.body("link").mass[0] == pytest.approx(0.5)
    dof = model.jnt_dofadr[model.joint("hinge").id]
    assert model.dof_frictionloss[dof] == 0.3 and nominal.dof_frictionloss[dof] == 0.0
    assert model.opt.timestep == 0.0025 and nominal.opt.timestep == 0.005


@pytest.mark.parametrize(("name", "seconds"), [("dmc_cartpole", 3.0), ("dmc_pendulum", 4.0)])
def test_dm_control_suite_models_run_from_their_specs_with_bounded_states(name, seconds):
    cfg = load_experiment(f"robots/{name}")
    assert cfg.mujoco.model.startswith("pkg://dm_control/suite/")
    traj = rollout_mujoco(cfg, cfg.build_controller(), duration=seconds)
    assert traj.success and traj.t[-1] == pytest.approx(seconds)
    assert np.max(np.abs(traj.x[:, 0])) < 0.2 and np.max(np.abs(traj.x[:, 1])) < 1.0
    assert np.all(np.isfinite(traj.adaptive)) and np.max(np.abs(traj.adaptive)) < 10
    assert np.mean(np.abs(traj.error[len(traj) // 2:])) < 0.02


def test_list_shows_the_shipped_plant_specs(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("robots/dmc_cartpole", "robots/dmc_pendulum", "robots/geared_arm"):
        assert name in out


def test_check_prints_the_derived_memberships_and_gains(capsys):
    assert main(["check", "robots/geared_arm"]) == 0
    out = capsys.readouterr().out
    assert "given in the spec: none (all derived)" in out
    assert "step 1: known model, alpha_1 = -8 z_1" in out
    assert "memberships x_1: centres [" in out
    assert "derived ranges: x_1 [" in out and "(the reference's [" in out
    assert "demand along the reference: input gain d q''/d u " in out
    assert "x_3 [-2, 2] N m (the actuator's forcerange / gain)" in out
    assert "input gain at x0: d q''/d x_3 = " in out


# ------------------------------------------------------------------ model paths


def test_pkg_paths_name_files_inside_installed_packages():
    path = model_path("pkg://dm_control/suite/cartpole.xml")
    assert path.is_file() and path.parts[-3:] == ("dm_control", "suite", "cartpole.xml")
    model = mujoco.MjModel.from_xml_path(str(path))  # its ./common/ includes resolve
    assert (model.nq, model.nu, model.actuator_gear[0, 0]) == (2, 1, 10.0)
    with pytest.raises(ModelError, match=r"no installed package 'no_such_pkg_zz'"):
        model_path("pkg://no_such_pkg_zz/x.xml")
    with pytest.raises(ModelError, match=r"no MJCF file at .*dm_control.*nope\.xml"):
        model_path("pkg://dm_control/suite/nope.xml")
    with pytest.raises(ModelError, match=r"looks like pkg://PACKAGE/path/in/it\.xml"):
        model_path("pkg://dm_control")


def test_robot_specs_resolve_by_name_under_experiments():
    path = experiment_path("robots/dmc_pendulum")
    assert path.name == "dmc_pendulum.toml" and path.parent.name == "robots"
    with pytest.raises(ConfigError, match=r"no experiment file at .*nope\.toml"):
        experiment_path("nope.toml")
    assert math.isclose(load_experiment("robots/dmc_pendulum").mujoco.timestep, 0.02)


def test_an_unnamed_actuator_addressed_by_index_gets_its_own_limits():
    """'#k' names an unnamed actuator: its limits (not the last actuator's) and the joint
    it drives are read."""
    from fuzzyctl.config.design import actuator_limits
    from fuzzyctl.plants.mujoco.bounds import model_bounds

    model = mujoco.MjModel.from_xml_string("""<mujoco><worldbody>
      <body><joint name="a" type="hinge"/><geom size=".1" mass="1"/>
        <body pos="0 0 -.5"><joint name="b" type="hinge"/><geom size=".1" mass="1"/></body>
      </body></worldbody><actuator>
      <motor joint="a" ctrlrange="-3 3"/><motor joint="b" ctrlrange="-7 7"/>
    </actuator></mujoco>""")
    assert actuator_limits(model, "#0") == {"ctrlrange": (-3.0, 3.0)}
    assert actuator_limits(model, "#1") == {"ctrlrange": (-7.0, 7.0)}
    roles = {j["name"]: j["role"] for j in model_bounds(model, "b", "#0")["joints"]}
    assert roles == {"a": "driven", "b": "controlled"}
