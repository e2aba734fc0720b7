"""Verdicts (fuzzyctl.analysis.verdict): bounds derived from hand-written models against
hand-computed
values, every criterion on a hand-built trajectory whose failure time is known, and real
physics: a Gymnasium-like inverted pendulum whose cart and pole end on their limits fails,
the paper's Examples 1 and 3 on MuJoCo track."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.analysis.signals import chattering_hz, saturation_fraction
from fuzzyctl.analysis.verdict import verdict
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.plants.mujoco.bounds import (
    LIMIT_TOLERANCE,
    TIP_BOUND,
    bound_arrays,
    model_bounds,
    upright_angle,
)
from fuzzyctl.plants.mujoco.plant import configured_model
from fuzzyctl.runner import rollout
from fuzzyctl.sim.trajectory import Trajectory

# ------------------------------------------------------------------ models and bounds


def _pole(*, tilt: float = 0.0, hanging: bool = False, gravity: str = "0 0 -9.81",
          hinge: str = 'limited="false"', slide: str = 'limited="false"',
          ctrlrange: str = "", compiler: str = '<compiler angle="radian"/>') -> mujoco.MjModel:
    """A cart on a slide with a pole on a hinge (axis +y); the pole's CoM 0.5 m from the
    axis, ``tilt`` rad from vertical at q = 0, pointing down when ``hanging``."""
    z = -0.5 if hanging else 0.5
    com = f"{0.5 * math.sin(tilt):.17g} 0 {z * math.cos(tilt):.17g}"
    return mujoco.MjModel.from_xml_string(f"""
<mujoco>
  {compiler}
  <option gravity="{gravity}" timestep="0.01"/>
  <worldbody>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0" {slide}/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <body name="pole">
        <joint name="hinge" type="hinge" axis="0 1 0" {hinge}/>
        <inertial pos="{com}" mass="0.1" diaginertia="0.001 0.001 0.001"/>
      </body>
    </body>
    <body name="other" pos="2 0 0">
      <joint name="free_hinge" type="hinge" axis="1 0 0" limited="false"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
    </body>
  </worldbody>
  <actuator><motor name="push" joint="slider" {ctrlrange}/></actuator>
</mujoco>""")


def _joint(bounds: dict, name: str) -> dict:
    return next(j for j in bounds["joints"] if j["name"] == name)


def test_upright_pole_on_unlimited_hinge_is_bounded_by_pi_over_2():
    b = model_bounds(_pole(), "hinge", "push")
    assert b["x1"]["low"] == pytest.approx(-math.pi / 2, abs=1e-9)
    assert b["x1"]["high"] == pytest.approx(math.pi / 2, abs=1e-9)
    assert "gravity tips it" in b["x1"]["source"]
    roles = {j["name"]: j["role"] for j in b["joints"]}
    assert roles == {"slider": "driven", "hinge": "controlled", "free_hinge": "passive"}
    json.dumps(b, allow_nan=False)  # plain JSON: unbounded is null, never inf


def test_upright_found_where_the_com_is_above_the_axis():
    # rotation q about +y maps the CoM (sin a, cos a) to x' = sin a cos q + cos a sin q,
    # which is 0 at q = -a: the top of a pole tilted by a is at -a
    a = 0.3
    top = upright_angle(_pole(tilt=a), "hinge")
    assert top == pytest.approx(-a, abs=1e-9)
    b = model_bounds(_pole(tilt=a), "hinge")
    assert b["x1"]["low"] == pytest.approx(-a - math.pi / 2, abs=1e-9)
    assert b["x1"]["high"] == pytest.approx(-a + math.pi / 2, abs=1e-9)


@pytest.mark.parametrize("model", [
    pytest.param(_pole(hanging=True), id="hanging: gravity restores it"),
    pytest.param(_pole(gravity="0 0 0"), id="no gravity"),
])
def test_hinge_that_gravity_does_not_tip_is_unbounded(model):
    b = model_bounds(model, "hinge")
    assert b["x1"]["low"] is None and b["x1"]["high"] is None
    assert b["qpos_low"][1] is None and b["qpos_high"][1] is None


def test_a_passive_hinge_that_gravity_tips_is_bounded_around_upright():
    # an acrobot upright at zero: the passive shoulder carries the controlled elbow's link
    model = mujoco.MjModel.from_xml_string("""
<mujoco>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 0.5" mass="1" diaginertia="0.01 0.01 0.01"/>
      <body name="lower" pos="0 0 1">
        <joint name="elbow" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0.5" mass="1" diaginertia="0.01 0.01 0.01"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor name="elbow" joint="elbow"/></actuator>
</mujoco>""")
    b = model_bounds(model, "elbow", "elbow")
    shoulder = _joint(b, "shoulder")
    assert shoulder["role"] == "passive"
    assert [shoulder["low"], shoulder["high"]] == pytest.approx([-math.pi / 2, math.pi / 2])
    assert model_bounds(model, "elbow", tip_bound=None)["qpos_high"] == [None, None]


def test_tip_bound_none_leaves_the_hinge_unbounded():
    b = model_bounds(_pole(), "hinge", tip_bound=None)
    assert b["x1"] == {"low": None, "high": None, "source": "unlimited: nothing bounds it"}


def test_degree_range_compiled_to_radians_with_tolerance():
    # no angle="radian": MJCF's range="-30 60" is in degrees
    model = _pole(compiler="", hinge='range="-30 60"', slide='range="-1 1"')
    b = model_bounds(model, "hinge", "push")
    lo, hi = -30 * math.pi / 180, 60 * math.pi / 180
    tol = 0.02 * (hi - lo)
    assert LIMIT_TOLERANCE == 0.02
    h = _joint(b, "hinge")
    assert h["range"] == pytest.approx([lo, hi])
    # the tipping bound (+-pi/2 around 0) is wider than the range here: the range wins
    assert [h["low"], h["high"]] == pytest.approx([lo - tol, hi + tol])
    s = _joint(b, "slider")
    assert [s["low"], s["high"]] == pytest.approx([-1.04, 1.04])
    low, high = bound_arrays(b)
    assert low.tolist() == pytest.approx([-1.04, lo - tol, -math.inf])
    assert high.tolist() == pytest.approx([1.04, hi + tol, math.inf])


def test_limited_upright_hinge_gets_the_tighter_of_range_and_tip_bound():
    b = model_bounds(_pole(hinge='range="-2 2"'), "hinge")
    assert [b["x1"]["low"], b["x1"]["high"]] == pytest.approx([-math.pi / 2, math.pi / 2])


def test_actuator_limits_in_bounds():
    b = model_bounds(_pole(ctrlrange='ctrlrange="-3 3"'), "hinge", "push")
    assert b["actuator"] == {"name": "push", "command": "u", "ctrlrange": [-3.0, 3.0],
                             "forcerange_over_gain": None}


# ------------------------------------------------------------------ hand-built runs

H = 0.01


def _traj(duration: float = 10.0, *, x1=None, u=None, success: bool = True,
          message: str = "completed", meta: dict | None = None, **physics) -> Trajectory:
    """A run whose reference is x_1 itself (no tracking error: the other criteria alone)."""
    t = np.arange(round(duration / H) + 1) * H
    x = np.zeros((len(t), 2))
    if x1 is not None:
        x[:, 0] = x1(t)
    u_values = np.full(len(t), 0.5) if u is None else u(t)
    return Trajectory(t=t, x=x, y=x[:, 0].copy(), y_m=x[:, 0].copy(), u=u_values,
                      z=np.zeros((len(t), 2)), adaptive=np.zeros((len(t), 1)),
                      success=success, message=message,
                      meta={"duration": duration} | (meta or {}), **physics)


def _bounds() -> dict:
    """A cart on a rail [-1, 1] m (driven) and an upright pole (controlled), ctrl +-3."""
    return model_bounds(_pole(slide='range="-1 1"', ctrlrange='ctrlrange="-3 3"'),
                        "hinge", "push")


def _criteria(v: dict) -> list[str]:
    return [f["criterion"] for f in v["failed"]]


def test_a_quiet_analytic_run_tracks_with_the_criteria_that_apply():
    v = verdict(_traj(x1=lambda t: 0.1 * np.sin(t)))
    assert v["success"] is True and v["status"] == "tracked" and v["summary"] == "tracked"
    assert v["criteria"] == ["non_finite", "stopped_early", "lost_tracking", "saturated",
                             "chattering", "growing_command", "adaptation_growing"]
    assert v["saturation_fraction"] is None  # no limit to saturate at
    json.dumps(v, allow_nan=False)


def test_stopped_early_fails_at_its_last_sample():
    v = verdict(_traj(3.0, success=False, message="state left |x| <= 1.57 at t = 3.010 s",
                      meta={"duration": 20.0}))
    assert _criteria(v) == ["stopped_early"]
    assert v["failed"][0]["t"] == pytest.approx(3.0)
    assert v["summary"] == "failed: stopped_early at t = 3.000 s"


def test_non_finite_state_fails_at_its_first_sample():
    traj = _traj()
    traj.x[437, 1] = np.nan
    v = verdict(traj)
    assert _criteria(v) == ["non_finite"]
    assert v["failed"][0]["t"] == pytest.approx(4.37)


def test_fallen_pole_fails_outside_bounds_when_it_passes_horizontal():
    # x_1 = 0.2 t passes pi/2 at t = 7.8540 s: the first sample beyond is t = 7.86 s
    v = verdict(_traj(x1=lambda t: 0.2 * t), _bounds())
    assert _criteria(v) == ["outside_bounds"]
    assert v["failed"][0]["t"] == pytest.approx(7.86)
    assert v["summary"] == "failed: outside_bounds at t = 7.860 s"
    assert verdict(_traj(x1=lambda t: 0.15 * t), _bounds())["success"] is True  # 1.5 rad


def test_cart_past_its_rail_fails_passive_outside_limits():
    # the cart's bound is 1 + 0.02 * 2 = 1.04 m; 0.1003 t passes it at t = 10.369 s
    traj = _traj(20.0)
    traj.qpos = np.column_stack([0.1003 * traj.t, np.zeros(len(traj.t)),
                                 np.zeros(len(traj.t))])
    v = verdict(traj, _bounds())
    assert "passive_outside_limits" in _criteria(v)
    f = next(f for f in v["failed"] if f["criterion"] == "passive_outside_limits")
    assert f["t"] == pytest.approx(10.37)
    assert "'slider'" in f["detail"]
    assert v["passive_ranges"]["slider"] == pytest.approx([0.0, 0.1003 * 20])


def test_resting_on_a_limit_fails_when_the_time_on_it_passes_the_fraction():
    # limits active from t = 5 s; 0.0255 of the 10 s horizon = 0.255 s, passed at the
    # 26th active sample: t = 5.25 s
    limits = (np.arange(1001) >= 500).astype(int)
    v = verdict(_traj(limits=limits), _bounds(), limit_fraction=0.0255)
    assert _criteria(v) == ["on_limit"]
    assert v["failed"][0]["t"] == pytest.approx(5.25)
    assert "first touch at t = 5.000 s" in v["failed"][0]["detail"]


def test_a_bounce_off_a_limit_is_not_resting_on_it():
    limits = ((np.arange(1001) >= 500) & (np.arange(1001) < 510)).astype(int)  # 0.1 s
    assert verdict(_traj(limits=limits), _bounds())["success"] is True


def test_on_limit_from_qpos_when_the_run_recorded_no_limits():
    # no limits array (an older run): the cart past its range's end from t = 2 s is on it
    traj = _traj()
    cart = np.where(traj.t >= 2.0, 1.001, 0.0)
    traj.qpos = np.column_stack([cart, np.zeros(len(cart)), np.zeros(len(cart))])
    v = verdict(traj, _bounds())
    assert _criteria(v) == ["on_limit"]
    assert v["failed"][0]["t"] == pytest.approx(2.2)  # 0.02 * 10 s passed after 21 samples
    assert "(slider)" in v["failed"][0]["detail"]


def test_new_contacts_fail_contacts_present_from_the_start_do_not():
    base = np.ones(1001, dtype=int)
    assert verdict(_traj(contacts=base), _bounds())["success"] is True
    hit = base + (np.arange(1001) >= 300)
    v = verdict(_traj(contacts=hit), _bounds())
    assert _criteria(v) == ["contact"]
    assert v["failed"][0]["t"] == pytest.approx(3.2)


def test_failures_sorted_and_summary_counts_the_rest():
    limits = (np.arange(1001) >= 100).astype(int)
    traj = _traj(x1=lambda t: 0.2 * t, limits=limits)
    v = verdict(traj, _bounds())
    assert _criteria(v) == ["on_limit", "outside_bounds"]
    assert v["summary"] == "failed: on_limit at t = 1.200 s (+1 more)"


def test_a_hard_stop_that_names_its_criterion_is_reported_as_it():
    stop = {"criterion": "outside_bounds", "t": 3.01, "detail": "joint 'hinge' left"}
    v = verdict(_traj(3.0, success=False, message="failed: outside_bounds ...",
                      meta={"duration": 20.0, "stop": stop}))
    assert v["failed"] == [{"criterion": "outside_bounds", "t": 3.01,
                            "detail": "joint 'hinge' left"}]
    assert v["summary"] == "failed: outside_bounds at t = 3.010 s"


def test_an_unbounded_passive_joint_that_moves_is_named_in_a_warning():
    # the acrobot's case: a passive joint with no range swings; no criterion can judge it
    traj = _traj()
    swing = 5.9 * traj.t / 10.0
    traj.qpos = np.column_stack([np.zeros(len(swing)), np.zeros(len(swing)), swing])
    v = verdict(traj, _bounds())
    assert v["success"] is True
    assert v["passive_ranges"]["free_hinge"] == pytest.approx([0.0, 5.9])
    assert ("passive joint 'free_hinge' moved over [0, 5.9] rad: nothing in the model bounds "
            "it and the controller does not see it, so no criterion judges it") in v["warnings"]


def test_limits_disabled_by_the_model_are_marked_not_enforced():
    model = _pole(slide='range="-1 1"')
    assert _joint(model_bounds(model, "hinge"), "slider")["enforced"] is True
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    slider = _joint(model_bounds(model, "hinge"), "slider")
    assert slider["enforced"] is False and "not enforced" in slider["source"]


def test_saturation_fraction_at_ctrlrange_and_control_limit():
    # u = 3 (the ctrlrange's end) for t < 4 s, 1 after: 400 of 1001 samples
    v = verdict(_traj(u=lambda t: np.where(t < 4.0 - 1e-9, 3.0, 1.0)), _bounds())
    assert v["saturation_fraction"] == pytest.approx(400 / 1001)
    assert saturation_fraction(_traj(u=lambda t: np.where(t < 1.0 - 1e-9, -2.0, 1.0)),
                               None, control_limit=2.0) == pytest.approx(100 / 1001)
    assert saturation_fraction(_traj(), None, control_limit=2.0) == 0.0


def test_saturation_of_the_motor_torque_against_forcerange_over_gain():
    traj = _traj()
    traj.x = np.column_stack([traj.x, np.where(traj.t >= 9.0, 2.0, 0.5)])
    bounds = {"actuator": {"name": "m", "command": "x_3", "ctrlrange": None,
                           "forcerange_over_gain": [-2.0, 2.0]}}
    assert saturation_fraction(traj, bounds) == pytest.approx(101 / 1001)


def test_chattering_counts_sign_changes_per_second():
    assert chattering_hz(_traj(1.0, u=lambda t: (-1.0) ** np.arange(len(t)))) == \
        pytest.approx(100.0)
    # sin(2 pi t + 0.1) changes sign twice a second
    assert chattering_hz(_traj(u=lambda t: np.sin(2 * np.pi * t + 0.1))) == pytest.approx(2.0)
    v = verdict(_traj(1.0, u=lambda t: (-1.0) ** np.arange(len(t))))
    assert any("changes sign" in w for w in v["warnings"])
    assert v["status"] == "not judged"  # 1 s: too short to judge the switching
    v = verdict(_traj(u=lambda t: (-1.0) ** np.arange(len(t))))  # 10 s of it: judged
    assert [f["criterion"] for f in v["failed"]] == ["chattering"]


def test_compute_metrics_carries_the_verdict_and_the_bounds_in_meta():
    traj = _traj(x1=lambda t: 0.2 * t, meta={"bounds": _bounds()})
    m = compute_metrics(traj)
    assert m["success"] is False and m["status"] == "failed"
    assert m["summary"] == "failed: outside_bounds at t = 7.860 s"
    assert m["max_control"] == 0.5 and m["control_energy"] == pytest.approx(2.5)
    json.dumps(m, allow_nan=False)


def test_the_verdict_survives_a_saved_and_loaded_trajectory(tmp_path):
    limits = (np.arange(1001) >= 100).astype(int)
    traj = _traj(x1=lambda t: 0.2 * t, limits=limits, meta={"bounds": _bounds()})
    traj.qpos = np.zeros((len(traj.t), 3))
    back = Trajectory.load(traj.save(tmp_path / "run.npz"))
    assert verdict(back) == verdict(traj)
    assert verdict(back)["summary"] == "failed: on_limit at t = 1.200 s (+1 more)"


# ------------------------------------------------------------------ real physics

GYM_XML = """
<mujoco model="gym_like_inverted_pendulum">
  <compiler inertiafromgeom="true"/>
  <default>
    <joint armature="0" damping="1" limited="true"/>
    <geom contype="0" friction="1 0.1 0.1"/>
  </default>
  <option gravity="0 0 -9.81" integrator="RK4" timestep="0.02"/>
  <worldbody>
    <geom name="rail" pos="0 0 0" quat="0.707 0 0.707 0" size="0.02 1" type="capsule"/>
    <body name="cart" pos="0 0 0">
      <joint axis="1 0 0" name="slider" pos="0 0 0" range="-1 1" type="slide"/>
      <geom name="cart" pos="0 0 0" quat="0.707 0 0.707 0" size="0.1 0.1" type="capsule"/>
      <body name="pole" pos="0 0 0">
        <joint axis="0 1 0" name="hinge" pos="0 0 0" range="-90 90" type="hinge"/>
        <geom fromto="0 0 0 0.001 0 0.6" name="cpole" size="0.049 0.3" type="capsule"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor ctrllimited="true" ctrlrange="-3 3" gear="100" joint="slider" name="slide"/>
  </actuator>
</mujoco>
"""

GYM_SPEC = """
name = "gym_like"
x0 = [-0.05235987755982988, 0.0]
[reference]
amplitudes = [0.10471975511965977]
frequencies = [1.0]
[simulation]
duration = 20.0
[mujoco]
model = "gym_pendulum.xml"
joint = "hinge"
actuator = "slide"
timestep = 0.02
overrides = { actuators = [{ name = "slide", gear = -100.0 }] }
"""


def _judged_run(config) -> tuple[Trajectory, dict]:
    """The run (partial if a hard stop ended it) and its metrics, its bounds in meta."""
    traj = rollout(config, backend="mujoco", engine="callback")
    mj = config.mujoco
    traj.meta.setdefault("bounds", model_bounds(
        configured_model(mj), mj.joint, mj.actuator, motor=mj.motor is not None))
    return traj, compute_metrics(traj)


def test_gymnasium_like_pendulum_on_its_limits_fails(tmp_path):
    (tmp_path / "gym_pendulum.xml").write_text(GYM_XML)
    (tmp_path / "gym.toml").write_text(GYM_SPEC)
    traj, m = _judged_run(load_experiment(tmp_path / "gym.toml"))
    assert m["success"] is False and m["status"] == "failed"
    assert m["summary"].startswith("failed: ")
    # the cart reached its 1 m rail end (a joint limit active) before the pole fell
    assert np.max(traj.qpos[:, 0]) >= 1.0 and np.max(traj.limits) > 0
    first = m["failed"][0]
    assert first["t"] < 3.0
    # judged the same whether the run went on to the horizon (the pole then lies on its
    # -90/+90 degree limit) or a hard stop ended it when the pole passed horizontal
    criteria = {f["criterion"] for f in m["failed"]}
    assert criteria & {"outside_bounds", "stopped_early", "on_limit"}
    if traj.success:
        assert {"outside_bounds", "on_limit"} <= criteria
    else:
        assert "outside_bounds" in traj.message


ACROBOT_SPEC = """
name = "dmc_acrobot"
x0 = [0.1, 0.0]
[reference]
amplitudes = [0.2]
frequencies = [1.0]
[simulation]
duration = 5.0
[mujoco]
model = "pkg://dm_control/suite/acrobot.xml"
joint = "elbow"
actuator = "elbow"
timestep = 0.01
"""


def test_acrobot_whose_passive_shoulder_falls_fails(tmp_path):
    # dm_control's acrobot is upright at zero; the law holds the elbow, nothing holds the
    # shoulder: it falls (the run swung it over 0-5.9 rad and reported success)
    (tmp_path / "acrobot.toml").write_text(ACROBOT_SPEC)
    traj, m = _judged_run(load_experiment(tmp_path / "acrobot.toml"))
    assert m["success"] is False
    shoulder = traj.qpos[:, 0]
    fell = np.flatnonzero(np.abs(shoulder) > math.pi / 2)
    if traj.success:  # ran on: judged from the samples
        f = next(f for f in m["failed"] if f["criterion"] == "passive_outside_limits")
        assert f["t"] == pytest.approx(traj.t[fell[0]])
    else:  # a hard stop at the bound ended it just after its last sample
        assert "'shoulder'" in traj.message and fell.size == 0
        assert np.abs(shoulder[-1]) > 1.4


@pytest.mark.parametrize("name", ["ex1_pendulum", "ex3_arm_tracking"])
def test_paper_examples_on_mujoco_track_ex3_only_without_its_noise(name):
    """Ex. 3's printed output noise (variance 0.001) through its gains makes u switch sign
    about 660 times a second at a third of its peak: the verdict says chattering; without
    the noise the same law tracks with a smooth command."""
    traj, m = _judged_run(load_experiment(name))
    if name == "ex3_arm_tracking":
        assert [f["criterion"] for f in m["failed"]] == ["chattering"], m["failed"]
        assert m["judged_chattering_hz"] > 300 and m["switching_amplitude"] > 0.1
        _, quiet = _judged_run(load_experiment(name, ("simulation.noise_variance=0.0",)))
        assert quiet["status"] == "tracked" and quiet["judged_chattering_hz"] < 10
    else:
        assert m["success"] is True and m["status"] == "tracked", m["failed"]
    x1 = traj.meta["bounds"]["x1"]
    if name == "ex1_pendulum":  # the upright pole is bounded by +-pi/2: it was judged
        assert [x1["low"], x1["high"]] == pytest.approx([-TIP_BOUND, TIP_BOUND], abs=1e-9)
    else:  # Ex. 3's arm hangs (gravity restores it) and is unlimited: nothing bounds it
        assert x1["low"] is None and x1["high"] is None


def test_a_run_that_lags_far_behind_the_reference_has_lost_tracking():
    """After the transient, rms(e) against the reference's rms swing (0.5 sin t over
    5-10 s: about 0.35): an offset of 0.05 (about 14 %) tracks, 0.2 (about 57 %) does not
    (threshold 25 %)."""
    def run(error: float) -> Trajectory:
        traj = _traj(x1=lambda t: 0.5 * np.sin(t) + error)
        traj.y_m = 0.5 * np.sin(traj.t)
        return traj

    assert compute_metrics(run(0.05), transient=5.0)["success"] is True
    lost = compute_metrics(run(0.2), transient=5.0)
    assert lost["success"] is False
    (failure,) = lost["failed"]
    assert failure["criterion"] == "lost_tracking" and failure["t"] == pytest.approx(5.0)
    swing = float(np.std(0.5 * np.sin(np.arange(500, 1001) * 0.01)))
    assert f"{100 * 0.2 / swing:.0f} %" in failure["detail"]
    # a window shorter than the run's own (here 5 s) is not judged: a piece of a slow sine
    # has no fair swing, and a run too short to judge is not a success either
    short = run(0.2)
    keep = short.t <= 9.0
    for name in ("t", "x", "y", "y_m", "u", "z", "adaptive"):
        setattr(short, name, getattr(short, name)[keep])
    short.meta["judging"] = {"window": 5.0}
    m = compute_metrics(short, transient=5.0)
    assert (m["status"], m["success"], m["failed"]) == ("not judged", False, [])
    # regulation (a constant reference) is judged against the initial error: a joint on
    # its target tracks, one that never reaches it does not
    assert compute_metrics(_traj(x1=lambda t: 0.3 + 0 * t), transient=5.0)["success"] is True
    stuck = _traj(x1=lambda t: 0 * t)
    stuck.y_m = np.full(len(stuck.t), 0.5)
    m = compute_metrics(stuck, transient=5.0)
    assert [f["criterion"] for f in m["failed"]] == ["lost_tracking"]
    assert "100 % of the larger of the initial error" in m["failed"][0]["detail"]
