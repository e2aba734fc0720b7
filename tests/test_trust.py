"""Trust on any robot (issue 19): the demand against a closed form, the derived design's
exact scaling, each verdict criterion on a run that shows it, and robots nobody tuned for.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fuzzyctl
from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.analysis.verdict import verdict
from fuzzyctl.config.demand import reference_demand
from fuzzyctl.config.design import EX1_STEPS, Scaling, scaled_step
from fuzzyctl.config.spec import check_spec, validate_mujoco
from fuzzyctl.core.reference import Waypoints
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.afbc import AdaptiveFuzzyBackstepping, StepDesign
from fuzzyctl.plants.two_link import TwoLinkArm
from fuzzyctl.sim.trajectory import Trajectory

RANDOM_ARM = Path(__file__).resolve().parents[2] / "shared" / "robots" / "random_arm.py"


# ------------------------------------------------------------ the demand, by closed form


def test_the_demand_of_the_two_link_arm_is_its_closed_form_inverse_dynamics():
    cfg = fuzzyctl.load_experiment("robots/two_link_arm")
    plant = validate_mujoco(cfg)
    refs = cfg.references
    demand = reference_demand(plant.model, plant.plants, refs, cfg.simulation.duration,
                              samples=41)
    arm = TwoLinkArm()
    needed, gains = np.zeros(2), [[np.inf, 0.0], [np.inf, 0.0]]
    for t in np.linspace(0.0, cfg.simulation.duration, 41):
        q, qd, qdd = (np.array([r.derivatives(t, 2)[k] for r in refs]) for k in range(3))
        m = arm.mass_matrix(q)
        tau = m @ qdd + arm.coriolis(q, qd) @ qd + arm.gravity_torque(q) + np.multiply(
            arm.damping, qd)
        needed = np.maximum(needed, np.abs(tau))  # gear 1: ctrl = torque
        inverse = np.linalg.inv(m)
        for j in range(2):
            gains[j] = [min(gains[j][0], inverse[j, j]), max(gains[j][1], inverse[j, j])]
    for j in range(2):
        assert demand[j].needed == pytest.approx(needed[j], rel=1e-6)
        assert (demand[j].gain_low, demand[j].gain_high) == pytest.approx(gains[j], rel=1e-6)
    assert demand[0].share == pytest.approx(demand[0].needed / 25.0, rel=1e-3)  # +-25 N m


# ------------------------------------------------------------ the derived design


def test_the_carried_over_step_is_the_papers_law_divided_by_the_input_gain():
    g = 37.0
    paper = dict(EX1_STEPS[1]) | {"memberships": ({"centres": (-1, 0, 1), "widths": (0.5,) * 3},
                                                  {"centres": (-2, 0, 2), "widths": (1.0,) * 3})}
    scaled = scaled_step(paper, Scaling(gain=g, needed=0.0, period=1e-3))

    def law(step: dict) -> AdaptiveFuzzyBackstepping:
        from fuzzyctl.core.data import from_data
        first = StepDesign(k=8.0, fuzzy=False)
        return AdaptiveFuzzyBackstepping([first, from_data(StepDesign, step)], gamma_power=1)

    ex1, ours = law(paper), law(scaled)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.uniform(-1, 1, 2)
        psi, theta = rng.uniform(0.1, 3.0, 2)
        ref = np.array([rng.uniform(-0.5, 0.5), 0.0, 0.0])
        a = ex1(0.0, x, np.array([0, 0, psi, theta]), ref)
        b = ours(0.0, x, np.array([0, 0, psi / g, theta / g]), ref)
        # u / G exactly, but for the design written to 6 significant digits
        assert b.u == pytest.approx(a.u / g, rel=1e-5, abs=1e-12)
        assert np.asarray(b.adaptive_rate)[2:] == pytest.approx(
            np.asarray(a.adaptive_rate)[2:] / g, rel=1e-5, abs=1e-12)  # the states / G too


def test_lambda_and_thetahat_come_from_the_needed_command_and_the_control_period():
    step = scaled_step(EX1_STEPS[1], Scaling(gain=500.0, needed=0.4, period=1e-3))
    theta0 = 1.5 * 0.4 / 1.2          # ROBUST_MARGIN U / (1 + 1/sqrt(25))
    assert step["theta_nominal"] == pytest.approx(theta0, rel=1e-5)
    linear = 1e-3 * (4.0 + 0.2 / 3.2)  # T (k + psi^0 / (4 gamma))
    assert step["lam"] == pytest.approx(1e-3 * 500 * (2 * theta0) ** 2 / (0.5 - linear),
                                        rel=1e-5)
    capped = scaled_step(EX1_STEPS[1], Scaling(gain=500.0, needed=0.4, period=1e-3,
                                               authority=0.5))
    assert capped["theta_nominal"] == pytest.approx(0.5 / 1.2, rel=1e-5)  # the actuator's


# ------------------------------------------------------------ each criterion on a run


def _run(u, *, t_end=6.0, dt=1e-3, e=None, adaptive=None, bounds=None,
         law="AdaptiveFuzzyBackstepping") -> Trajectory:
    t = np.arange(0.0, t_end + dt / 2, dt)
    y_m = 0.3 * np.sin(t)
    err = np.zeros_like(t) if e is None else e(t)
    x = np.column_stack([y_m + err, np.zeros_like(t)])
    adapt = np.full((len(t), 2), 0.5) if adaptive is None else adaptive(t)
    return Trajectory(t=t, x=x, y=x[:, 0], y_m=y_m, u=u(t), z=np.zeros_like(x),
                      adaptive=adapt, meta={"bounds": bounds, "law": law, "judging": {
                          "transient": 1.0, "window": 2.0, "control_period": dt}})


def _criteria(traj: Trajectory) -> set[str]:
    return {f["criterion"] for f in verdict(traj)["failed"]}


ACTUATOR = {"x1": {}, "joints": [], "actuator": {
    "name": "m", "command": "u", "ctrlrange": [-1.0, 1.0], "forcerange_over_gain": None}}


def test_a_smooth_command_tracks():
    assert verdict(_run(lambda t: 0.3 * np.cos(t), bounds=ACTUATOR))["status"] == "tracked"


def test_bang_bang_at_the_sample_rate_is_chattering_even_when_the_output_tracks():
    sign = lambda t: np.where(np.arange(len(t)) % 2, 1.0, -1.0)  # noqa: E731
    assert _criteria(_run(sign, bounds=ACTUATOR)) >= {"chattering", "saturated"}
    small = lambda t: 0.3 * np.cos(t) + 0.01 * sign(t)  # noqa: E731  (a 1 % dither)
    assert "chattering" not in _criteria(_run(small, bounds=ACTUATOR))


def test_a_command_on_its_limit_is_saturated():
    found = _criteria(_run(lambda t: np.clip(3 * np.cos(t), -1, 1), bounds=ACTUATOR))
    assert found == {"saturated"}


def test_a_growing_envelope_and_growing_adaptation_fail():
    grows = lambda t: 0.01 * np.exp(t) * np.cos(40 * t)  # noqa: E731
    assert "growing_command" in _criteria(_run(grows))
    ramp = lambda t: np.column_stack([0.1 * np.exp(t), np.full_like(t, 0.5)])  # noqa: E731
    assert _criteria(_run(lambda t: 0.3 * np.cos(t), adaptive=ramp)) == {"adaptation_growing"}
    settles = lambda t: np.column_stack([1 - 0.9 * np.exp(-t), np.full_like(t, 0.5)])  # noqa: E731
    assert not _criteria(_run(lambda t: 0.3 * np.cos(t), adaptive=settles))
    # a weight vector (IAFC's) is judged by its norm: one weight growing from near zero in
    # a vector that holds is not growth, the whole vector growing is
    weights = lambda t: np.column_stack([0.01 * np.exp(t / 2), np.full_like(t, 2.0)])  # noqa: E731
    assert not _criteria(_run(lambda t: 0.3 * np.cos(t), adaptive=weights, law="IAFC"))
    assert _criteria(_run(lambda t: 0.3 * np.cos(t), adaptive=weights)) == {
        "adaptation_growing"}
    assert _criteria(_run(lambda t: 0.3 * np.cos(t), adaptive=ramp, law="IAFC")) == {
        "adaptation_growing"}


def test_a_run_too_short_to_judge_is_not_judged_and_not_a_success():
    v = verdict(_run(lambda t: 0.3 * np.cos(t), t_end=2.5))  # needs 1 s + 2 s
    assert (v["status"], v["success"], v["judged_from"]) == ("not judged", False, None)
    assert "t = 3 s" in v["summary"]
    long = verdict(_run(lambda t: 0.3 * np.cos(t), t_end=3.0))
    assert (long["status"], long["judged_from"]) == ("tracked", 1.0)


def test_a_run_of_one_sample_is_refused_and_a_fast_reference_fails(tmp_path):
    with pytest.raises(ConfigError, match="at least two samples"):
        fuzzyctl.run_experiment(fuzzyctl.load_experiment(
            "ex1_pendulum", ("simulation.duration=0.001",)), backend="analytic", out=tmp_path)
    assert not any(tmp_path.iterdir())  # refused before a results folder exists
    fast = fuzzyctl.load_experiment("ex1_pendulum", ("reference.frequencies=[30.0]",
                                                     "simulation.duration=9.0"))
    m = compute_metrics(fuzzyctl.rollout(fast, backend="analytic"))
    assert not m["success"] and m["failed"][0]["criterion"] == "lost_tracking"
    assert m["transient"] == pytest.approx(0.5)  # 4 / k_1 = 4 / 8
    short = fuzzyctl.load_experiment("ex1_pendulum", ("simulation.duration=3.0",))
    m = compute_metrics(fuzzyctl.rollout(short, backend="analytic"))
    # judging needs the 0.5 s transient and half the reference's period, pi s, after it
    assert (m["status"], m["success"]) == ("not judged", False)
    assert "until t = 3.642 s" in m["summary"]


def test_the_two_link_arm_eight_times_as_fast_is_warned_about_and_fails():
    """At 8 x its speed the shoulder's reference needs twice its +-25 N m (inverse
    dynamics along it): check says so, and the run fails where at 1 x it tracks."""
    for speed, ok in ((1.0, True), (8.0, False)):
        overrides = (f"mujoco.reference_speed={speed}",)
        warned = any("'shoulder': the reference needs" in w
                     for w in check_spec("robots/two_link_arm", overrides).warnings)
        cfg = fuzzyctl.load_experiment("robots/two_link_arm", overrides)
        m = compute_metrics(fuzzyctl.rollout(cfg, backend="mujoco"))
        assert (m["success"], warned) == (ok, not ok), m["summary"]


# ------------------------------------------------------------ robots nobody tuned for


def _arm(tmp_path: Path, seed: int) -> Path:
    if not RANDOM_ARM.is_file():  # the workplace's generator: beside the clone in CI
        pytest.skip(f"needs the random-arm generator {RANDOM_ARM} (shared/ beside the clone)")
    out = subprocess.run([sys.executable, str(RANDOM_ARM), "--seed", str(seed), "--out",
                          str(tmp_path)], check=True, capture_output=True, text=True)
    return Path(out.stdout.strip())


@pytest.mark.parametrize("seed", [2, 3, 9, 15])
def test_a_random_arm_tracks_without_switching_or_is_refused_or_failed_naming_why(
        tmp_path, seed):
    spec = _arm(tmp_path, seed)
    cfg = fuzzyctl.load_experiment(spec)
    plant = validate_mujoco(cfg)
    demands = reference_demand(plant.model, plant.plants, cfg.references,
                               cfg.simulation.duration)
    feasible = all(d.feasible for d in demands)
    warnings = check_spec(spec).warnings
    m = compute_metrics(fuzzyctl.rollout(cfg, backend="mujoco"))
    if feasible:
        assert m["success"], m["summary"]
        for jm in m["joints"].values():
            assert jm["judged_saturation"] == 0.0
            assert jm["judged_chattering_hz"] < 5.0   # no switching: a few per second
    else:
        assert any("of what actuator" in w for w in warnings)
        assert not m["success"]
        assert "saturated" in {f["criterion"] for f in m["failed"]}


def test_the_papers_gains_unscaled_on_a_light_joint_chatter_and_check_says_so(tmp_path):
    spec = _arm(tmp_path, 2)  # one hinge, input gain about 2000 rad/s^2 per unit ctrl
    paper = ("mujoco.joints.0.afbc.steps.1.k=4.0", "mujoco.joints.0.afbc.steps.1.lam=0.5",
             "mujoco.joints.0.afbc.steps.1.coupling=1.0",
             "mujoco.joints.0.afbc.steps.1.rate_psi=70.0",
             "mujoco.joints.0.afbc.steps.1.rate_theta=8.0",
             "mujoco.joints.0.afbc.steps.1.sigma_psi=0.03",
             "mujoco.joints.0.afbc.steps.1.sigma_theta=0.03",
             "mujoco.joints.0.afbc.steps.1.psi_nominal=0.2",
             "mujoco.joints.0.afbc.steps.1.theta_nominal=0.2")
    assert any("loop gain of one control period is lambda" in w
               for w in check_spec(spec, paper).warnings)
    m = compute_metrics(fuzzyctl.rollout(fuzzyctl.load_experiment(spec, paper),
                                         backend="mujoco"))
    assert "chattering" in {f["criterion"] for f in m["failed"]}
    derived = compute_metrics(fuzzyctl.rollout(fuzzyctl.load_experiment(spec),
                                               backend="mujoco"))
    assert derived["success"] and derived["joints"]["j0"]["judged_chattering_hz"] < 5.0


def test_waypoints_time_scale_is_the_longest_move():
    from fuzzyctl.analysis.judging import _time_scale
    assert _time_scale(Waypoints(times=(0.0, 1.0, 4.0, 5.0),
                                 positions=(0.0, 1.0, 0.0, 0.0))) == pytest.approx(3.0)


# ------------------------------------------------------------ behaviour pinned

#: Every shipped robot spec's derived design on MuJoCo (its own horizon): the verdict, each
#: joint's IAE (rad s), the largest judged saturation and sign changes of u per second.
#: Measured with the locked MuJoCo; a derivation change that moves one fails here.
PINNED = {
    "robots/two_link_arm": ("tracked", {"shoulder": 0.0208, "elbow": 0.0884}, 0.0, 1.0),
    "robots/jaco_arm": ("tracked", {f"joint_{j}": v for j, v in zip(
        range(1, 7), (0.00450, 0.00395, 0.00391, 0.00444, 0.00475, 0.00426), strict=True)},
        0.0, 2.0),
    "robots/dmc_cartpole": ("tracked", {"hinge_1": 0.0592}, 0.0, 1.0),
    "robots/dmc_pendulum": ("tracked", {"hinge": 0.0987}, 0.0, 1.0),
    # the Python motor's voltage loop switches 47 times a second (under 0.1 of the 1 kHz
    # control rate, 13 % of max |u|): pinned, not called chattering
    "robots/geared_arm": ("tracked", {"elbow": 0.131}, 0.0, 60.0),
    # the wrist at 200 Hz: the sampled loop allows too little gain for the shoulder's
    # coupling (its tuned spec, robots/dmc_reacher_tuned, tracks)
    "robots/dmc_reacher": ("failed", {"shoulder": 0.0928, "wrist": 0.662}, 0.0, 1.0),
}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_every_shipped_robot_spec_keeps_its_verdict_iae_saturation_and_switching(name):
    status, iae, saturation, switching = PINNED[name]
    cfg = fuzzyctl.load_experiment(name)
    m = compute_metrics(fuzzyctl.rollout(cfg, backend="mujoco"))
    assert m["status"] == status, m["summary"]
    joints = m.get("joints") or {next(iter(iae)): m}
    assert {j: jm["iae"] for j, jm in joints.items()} == pytest.approx(iae, rel=0.1)
    assert max(jm["judged_saturation"] or 0.0 for jm in joints.values()) <= saturation + 0.01
    assert max(jm["judged_chattering_hz"] for jm in joints.values()) <= switching


def test_check_predicts_the_sampled_loops_error_and_the_noise():
    """The reacher's wrist at 200 Hz: check expects about 40 % of its swing (the run
    loses it: pinned above); the two-link arm's joints a few %. Noise through the law's
    gain is warned about before the run, and the run then fails chattering."""
    reacher = check_spec("robots/dmc_reacher")
    assert any("'wrist': expected rms error" in w for w in reacher.warnings)
    assert not any("expected rms error" in w for w in check_spec("robots/two_link_arm").warnings)
    assert "expected error: about" in check_spec("robots/two_link_arm").text()
    noisy = check_spec("robots/two_link_arm", ("simulation.noise_variance=1e-4",))
    assert any("each measurement noise sample moves u" in w for w in noisy.warnings)
    m = compute_metrics(fuzzyctl.rollout(fuzzyctl.load_experiment(
        "robots/two_link_arm", ("simulation.noise_variance=1e-4",)), backend="mujoco"))
    assert "chattering" in {f["criterion"] for f in m["failed"]}
    assert m["joint_order"] == ["shoulder", "elbow"]


def test_a_start_in_contact_is_warned_about(tmp_path):
    (tmp_path / "box.xml").write_text("""
<mujoco><option timestep="0.002"/><worldbody>
  <geom name="floor" type="plane" size="1 1 0.1"/>
  <body name="link" pos="0 0 0.1"><joint name="hinge" type="hinge" axis="0 1 0"
      range="-1 1"/><geom name="rod" type="capsule" fromto="0 0 0 0.3 0 0" size="0.2"/>
  </body></worldbody>
  <actuator><motor name="m" joint="hinge" ctrlrange="-5 5"/></actuator></mujoco>""")
    (tmp_path / "box.toml").write_text("""
name = "box"
x0 = [0.0, 0.0]
[simulation]
duration = 4.0
[mujoco]
model = "box.xml"
joint = "hinge"
actuator = "m"
timestep = 0.002
""")
    warnings = check_spec(tmp_path / "box.toml").warnings
    assert any(w.startswith("at x0 the model is in contact (") and "floor - rod" in w
               for w in warnings)


def test_a_warning_about_a_joint_no_controller_sees_is_given_once():
    from fuzzyctl.analysis.joints import combined_verdict
    shared = "passive joint 'ball' moved over [0, 1] rad: nothing in the model bounds it"
    joints = {name: {"success": True, "status": "tracked", "summary": "tracked",
                     "failed": [], "saturation_fraction": 0.0, "chattering_hz": 0.0,
                     "warnings": [shared, f"u of {name} changes sign"]}
              for name in ("a", "b")}
    assert combined_verdict(joints)["warnings"] == [
        shared, "joint 'a': u of a changes sign", "joint 'b': u of b changes sign"]


def test_check_names_an_actuator_no_listed_joint_uses(tmp_path):
    """dm_control's manipulator: `joints = "actuated"` takes the four arm hinges; its
    tendon actuator "grasp" drives the fingers, which no controller sees: check says so,
    and that the arm's damping leaves more error than the sampled loop can remove."""
    spec = tmp_path / "manipulator.toml"
    spec.write_text(
        'name = "manipulator"\nx0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n'
        '[simulation]\nduration = 8.0\n[mujoco]\n'
        'model = "pkg://dm_control/suite/manipulator.xml"\ntimestep = 0.002\n'
        'joints = "actuated"\n[mujoco.every_joint]\n'
        'trajectory = { times = [0.0, 2.5, 5.0], positions = [0.0, 0.3, 0.0] }\n')
    warnings = check_spec(spec).warnings
    assert any(w.startswith("actuator 'grasp' (tendon transmission) drives no listed joint")
               for w in warnings)
    assert any("expected rms error" in w for w in warnings)


def test_the_api_takes_one_override_as_a_string_and_a_config_runs_on_its_own_backend():
    one = fuzzyctl.load_experiment("ex1_pendulum", "simulation.duration=0.5")
    assert one.simulation.duration == 0.5
    assert fuzzyctl.rollout(one).meta["backend"] == "analytic"  # it has an analytic plant
    spec = fuzzyctl.load_experiment("robots/dmc_pendulum", ["simulation.duration=0.2"])
    assert fuzzyctl.rollout(spec).meta["backend"] == "mujoco"  # a plant spec: MuJoCo only


def test_review_cases_a_late_move_a_fixed_target_round_off_and_nan():
    """Cases a review found: a command that grows because the reference only moves late
    is not winding up; a joint that never reaches a fixed target has not tracked; a
    round-off dither on a large actuator is not chattering; a NaN command is non_finite."""
    hold_then_move = lambda t: np.where(t < 4.0, 0.0, np.sin(np.clip(t - 4.0, 0, None)))  # noqa: E731
    late = _run(lambda t: 0.01 + np.gradient(np.gradient(hold_then_move(t), t), t),
                bounds=ACTUATOR)
    late.y_m = hold_then_move(late.t)
    late.x[:, 0] = late.y_m
    assert "growing_command" not in _criteria(late)
    fixed = _run(lambda t: 0.0 * t)
    fixed.y_m = np.full(len(fixed.t), 0.5)
    assert _criteria(fixed) == {"lost_tracking"}
    tiny = _run(lambda t: 1e-12 * np.where(np.arange(len(t)) % 2, 1.0, -1.0),
                bounds=ACTUATOR)
    assert "chattering" not in _criteria(tiny)
    nan = _run(lambda t: np.where(t > 3.0, np.nan, 0.1))
    assert "non_finite" in _criteria(nan)


def test_the_demand_of_heavy_decoupled_joints_is_defined_however_many(tmp_path):
    """Four identical hinges of 2000 kg m^2 (input gain 5e-4 each): H_LL is diagonal and
    well conditioned, though its determinant is 6e-14; each joint needs I q'' by hand."""
    bodies = "".join(
        f'<body name="b{j}" pos="{j} 0 0"><joint name="j{j}" type="hinge" axis="0 0 1"/>'
        '<inertial pos="0 0 0" mass="1" diaginertia="2000 2000 2000"/></body>'
        for j in range(4))
    motors = "".join(f'<motor name="m{j}" joint="j{j}"/>' for j in range(4))
    (tmp_path / "heavy.xml").write_text(
        f'<mujoco><option gravity="0 0 0" timestep="0.002"/><worldbody>{bodies}'
        f"</worldbody><actuator>{motors}</actuator></mujoco>")
    joints = "".join(
        f'[[mujoco.joints]]\nname = "j{j}"\nactuator = "m{j}"\n'
        'trajectory = { times = [0.0, 2.0], positions = [0.0, 1.0] }\n' for j in range(4))
    (tmp_path / "heavy.toml").write_text(
        'name = "heavy"\nx0 = [0, 0, 0, 0, 0, 0, 0, 0]\n[simulation]\nduration = 3.0\n'
        '[mujoco]\nmodel = "heavy.xml"\ntimestep = 0.002\n' + joints)
    cfg = fuzzyctl.load_experiment(tmp_path / "heavy.toml")
    plant = validate_mujoco(cfg)
    demands = reference_demand(plant.model, plant.plants, cfg.references, 3.0)
    # minimum jerk over 1 rad in 2 s peaks at 5.77 / 4 rad/s^2: 2000 x that
    assert [d.needed for d in demands] == pytest.approx([2000 * 5.7735 / 4] * 4, rel=1e-3)
    assert demands[0].gain_high == pytest.approx(1 / 2000)


def test_a_one_sided_actuator_still_sizes_the_robust_term():
    from fuzzyctl.config.demand import JointDemand
    one_sided = JointDemand("j", "m", 10.0, 10.0, 0.4, 0.2, 1.0, 0.0,
                            {"ctrlrange": (0.0, 2.0)}, 0.2)
    step = scaled_step(EX1_STEPS[1], Scaling.of(one_sided, 1e-3))
    assert step["theta_nominal"] == pytest.approx(1.5 * 0.4 / 1.2, rel=1e-5)  # not 0
