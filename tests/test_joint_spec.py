"""Multi-joint plant specs (issue 12): loading, added actuators, refusals, check, and the
shipped robots bounded with a verdict per joint."""

from __future__ import annotations

import dataclasses
import textwrap

import mujoco
import numpy as np
import pytest

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.spec import check_run, check_spec, load_experiment
from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.laws.decentralised import DecentralisedAFBC
from fuzzyctl.runner import compiled_model, rollout

ARM = textwrap.dedent("""\
    <mujoco><compiler angle="radian"/><option timestep="0.002"/>
    <worldbody>
      <body name="l1"><joint name="j1" type="hinge" axis="0 -1 0" range="-2 2"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.03" mass="1" contype="0"
          conaffinity="0"/>
        <body name="l2" pos="0 0 -0.5"><joint name="j2" type="hinge" axis="0 -1 0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.02" mass="0.5" contype="0"
            conaffinity="0"/>
          <body name="ball" pos="0 0 -0.5"><joint name="b" type="ball"/>
            <geom size="0.05" mass="0.1" contype="0" conaffinity="0"/></body>
        </body>
      </body>
    </worldbody>
    <actuator><motor name="m1" joint="j1" gear="2"/></actuator>
    </mujoco>
    """)


def _spec(tmp_path, joints: str, x0: str = "[0.1, 0.0, 0.2, 0.0]") -> str:
    (tmp_path / "arm.xml").write_text(ARM)
    path = tmp_path / "arm.toml"
    path.write_text(textwrap.dedent(f"""\
        name = "arm"
        x0 = {x0}
        [simulation]
        duration = 1.0
        [mujoco]
        model = "arm.xml"
        timestep = 0.002
        """) + textwrap.dedent(joints))
    return str(path)


TWO = """\
    [[mujoco.joints]]
    name = "j1"
    actuator = "m1"
    reference = { amplitudes = [0.3], frequencies = [1.0] }
    [[mujoco.joints]]
    name = "j2"
    gear = 2.5
    ctrlrange = [-4.0, 6.0]
    trajectory = { times = [0.0, 1.0], positions = [0.2, 0.6], kind = "cubic" }
    afbc = { feedforward = true, steps = { 1 = { k = 6.0 } } }
    """


def test_a_multi_joint_spec_loads_with_an_added_actuator_and_per_joint_designs(tmp_path):
    cfg = load_experiment(_spec(tmp_path, TWO))
    assert cfg.multi and [j.name for j in cfg.mujoco.joints] == ["j1", "j2"]
    model = compiled_model(cfg)
    added = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "j2_fuzzyctl")
    assert added >= 0 and model.nu == 2  # the model's m1 and the one added for j2
    assert int(model.actuator_trnid[added, 0]) == mujoco.mj_name2id(
        model, mujoco.mjtObj.mjOBJ_JOINT, "j2")
    assert model.actuator_gear[added, 0] == 2.5
    assert model.actuator_ctrllimited[added] and list(model.actuator_ctrlrange[added]) == [
        -4.0, 6.0]
    j1, j2 = (j.afbc for j in cfg.mujoco.joints)
    # memberships over what each reference visits in the 1 s horizon, widened by a quarter
    # of its span on each side, at least 0.1 rad: j1's 0.3 sin t spans [0, 0.3 sin 1], j2's
    # path [0.2, 0.6]
    top = 0.3 * np.sin(1.0)
    np.testing.assert_allclose(j1.steps[1].memberships[0].centres,
                               np.linspace(-0.1, top + 0.1, 5))
    np.testing.assert_allclose(j2.steps[1].memberships[0].centres, np.linspace(0.1, 0.7, 5))
    assert (j2.feedforward, j2.steps[1].k, j1.feedforward) == (True, 6.0, True)
    # j1's step carried over by its input gain: the printed ratios stay (Ex. 1: 70 / 4)
    assert j1.steps[1].rate_psi / j1.steps[1].k == pytest.approx(70.0 / 4.0, rel=1e-5)
    law = cfg.build_controller()
    assert isinstance(law, DecentralisedAFBC) and law.names == ("j1", "j2")
    report = check_spec(_spec(tmp_path, TWO)).text()
    assert "actuator 'j2_fuzzyctl' ADDED by fuzzyctl" in report
    assert "actuator 'm1' (the model's), gear 2" in report
    assert "coupling at x0" in report and "cubic trajectory through 2 waypoints" in report
    assert "joint 'b' (ball, 3 DOF" in report  # the passive ball joint is reported


def test_bad_joint_lists_are_refused_with_what_to_change(tmp_path):
    twice = TWO.replace('name = "j2"', 'name = "j1"')
    with pytest.raises(ConfigError, match="joint 'j1' is named twice in mujoco.joints"):
        load_experiment(_spec(tmp_path, twice))
    ball = TWO.replace('name = "j2"', 'name = "b"')
    with pytest.raises(ModelError, match="'b' is a ball joint.*hinge or slide"):
        load_experiment(_spec(tmp_path, ball))
    outside = """\
        [[mujoco.joints]]
        name = "j2"
        actuator = "m1"
        reference = { amplitudes = [0.3], frequencies = [1.0] }
        """
    with pytest.raises(ModelError, match="'m1' \\(listed for joint 'j2'\\) drives joint "
                                         "'j1', which is not in the joint list"):
        load_experiment(_spec(tmp_path, outside, x0="[0.0, 0.0]"))
    with pytest.raises(ConfigError, match="reference.*or a trajectory.*exactly one"):
        load_experiment(_spec(tmp_path, TWO.replace(
            'reference = { amplitudes = [0.3], frequencies = [1.0] }', "")))
    with pytest.raises(ConfigError, match="gear and ctrlrange describe an actuator fuzzyctl "
                                          "adds"):
        load_experiment(_spec(tmp_path, TWO.replace('actuator = "m1"',
                                                    'actuator = "m1"\ngear = 3.0')))
    cfg = load_experiment(_spec(tmp_path, TWO, x0="[0.1, 0.0]"))
    with pytest.raises(ConfigError, match="x0 must have 4 entries, each joint's in turn"):
        check_run(cfg, "mujoco")  # as `fuzzyctl run` does before it makes a results folder
    with pytest.raises(ConfigError, match="x0 must be 4 finite numbers, each joint's"):
        rollout(cfg, backend="mujoco")
    with pytest.raises(ConfigError, match="mujoco.joint is a one-joint key"):
        load_experiment(_spec(tmp_path, 'joint = "j1"\n' + TWO))


def test_actuated_expands_to_every_driven_hinge():
    cfg = load_experiment("robots/dmc_reacher")
    assert [(j.name, j.actuator) for j in cfg.mujoco.joints] == [
        ("shoulder", "shoulder"), ("wrist", "wrist")]
    assert all(j.trajectory is not None for j in cfg.mujoco.joints)


@pytest.mark.parametrize("spec, duration", [("robots/two_link_arm", 4.0),
                                            ("robots/jaco_arm", 4.0)])
def test_the_shipped_robots_stay_bounded_with_a_verdict_per_joint(spec, duration):
    cfg = load_experiment(spec, (f"simulation.duration={duration}",))
    traj = rollout(cfg, backend="mujoco")
    assert traj.success, traj.message
    metrics = compute_metrics(traj)  # judged from 1 s over a waypoint move (2-2.5 s)
    names = [j.name for j in cfg.mujoco.joints]
    assert list(metrics["joints"]) == names
    for name in names:
        m = metrics["joints"][name]
        assert m["success"], (name, m["summary"])
        assert m["max_error_after_transient"] < 0.2, name
    assert metrics["success"] and metrics["summary"] == "tracked"
    # the verdict is per joint: a reference past joint 1's range fails that joint only
    if spec == "robots/two_link_arm":
        first = cfg.mujoco.joints[0]
        far = dataclasses.replace(first, trajectory=dataclasses.replace(
            first.trajectory, positions=(0.0, 3.2, 3.2, 3.2)))
        bad = dataclasses.replace(cfg, mujoco=dataclasses.replace(
            cfg.mujoco, joints=(far, *cfg.mujoco.joints[1:])))
        judged = compute_metrics(rollout(bad, backend="mujoco"))
        assert not judged["joints"]["shoulder"]["success"]
        assert judged["summary"].startswith("failed: joint 'shoulder'")


def test_a_multi_joint_run_writes_per_joint_metrics_plots_and_a_video(tmp_path):
    from fuzzyctl.core.io import read_json
    from fuzzyctl.runner import run_experiment

    cfg = load_experiment("robots/two_link_arm", ("simulation.duration=0.5",))
    record = run_experiment(cfg, backend="mujoco", out=tmp_path, video=True)
    assert {"response.png", "video.mp4", "metrics.json"} <= set(record.files)
    assert (record.path / "video.mp4").stat().st_size > 1000
    metrics = read_json(record.path / "metrics.json")
    assert set(metrics["joints"]) == {"shoulder", "elbow"} and len(metrics["iae"]) == 2
    manifest = read_json(record.path / "manifest.json")
    assert manifest["engine"] == "compiled" and manifest["summary"] == metrics["summary"]
