"""Decentralised AFBC on N joints (issue 12): the multi-joint loop in both MuJoCo engines.

What protects what:
* N = 1: a decentralised controller on one joint is the single-joint law bit for bit, as
  a law and as a closed loop (with the motor under RK4, noise; and without a motor);
* N = 2 on two physically decoupled pendulums in one model: each joint's run equals the
  single-joint run of that pendulum alone (an independent check that nothing leaks
  between the chains and that each joint gets its own plan, noise and adaptation);
* the two engines equal bit for bit on a coupled arm, a motor on one joint, held u;
* verdicts per joint, divergence naming the joint, and the plant's refusals.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core.fuzzy import GaussianMemberships
from fuzzyctl.core.reference import SineSum
from fuzzyctl.errors import ConfigError, DivergenceError, ModelError
from fuzzyctl.laws.afbc import AdaptiveFuzzyBackstepping, StepDesign
from fuzzyctl.laws.decentralised import DecentralisedAFBC
from fuzzyctl.plants.motor import DCMotor
from fuzzyctl.plants.mujoco.models import load_model
from fuzzyctl.plants.mujoco.plant import JointsPlant
from fuzzyctl.runner import mujoco_plant, mujoco_settings, rollout_mujoco
from fuzzyctl.sim.mujoco import MujocoSettings, simulate_mujoco
from fuzzyctl.sim.trajectory import Trajectory

ARRAYS = ("t", "x", "y", "y_m", "u", "z", "adaptive", "qpos", "contacts", "limits",
          "actuator_force")


def _memberships(lo: float, hi: float) -> GaussianMemberships:
    c = np.linspace(lo, hi, 5)
    return GaussianMemberships(tuple(c), ((c[1] - c[0]) / 2,) * 5)


def _law(span: float = 2.0, k: float = 4.0, motor: bool = False
         ) -> AdaptiveFuzzyBackstepping:
    """Ex. 1's gains (n = 2) or Ex. 3's (n = 3, with a motor) on the given ranges."""
    fuzzy = {"gamma": 0.8, "lam": 0.5, "rate_psi": 70.0, "rate_theta": 8.0,
             "psi_nominal": 0.2, "theta_nominal": 0.2}
    ranges = [_memberships(-span, span), _memberships(-3.0, 3.0)]
    steps = [StepDesign(k=8.0, fuzzy=False), StepDesign(k=k, memberships=tuple(ranges), **fuzzy)]
    if motor:
        ranges.append(_memberships(-10.0, 10.0))
        steps.append(StepDesign(k=4.0, memberships=tuple(ranges), **fuzzy))
    return AdaptiveFuzzyBackstepping(steps, gamma_power=1)


def _same(a: Trajectory, b: Trajectory) -> None:
    assert a.success == b.success and a.message == b.message and len(a) == len(b)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def _one_joint(traj: Trajectory) -> Trajectory:
    """A multi-joint run of one joint in the single-joint layout."""
    view = traj.joint(0)
    return dataclasses.replace(view, meta={})


# ------------------------------------------------------------------------------ N = 1


def test_the_decentralised_law_on_one_joint_is_the_single_joint_law_bit_for_bit():
    law = _law(motor=True)
    one = DecentralisedAFBC([law])
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, adaptive = rng.normal(size=3), rng.uniform(0, 2, size=6)
        ref = rng.normal(size=4)
        got, want = one(0.0, x, adaptive, [ref]), law(0.0, x, adaptive, ref)
        assert got.u.tobytes() == np.float64(want.u).tobytes()
        assert got.adaptive_rate.tobytes() == want.adaptive_rate.tobytes()
        assert got.z.tobytes() == want.z.tobytes()


@pytest.mark.parametrize("experiment", ["ex3_arm_tracking", "robots/dmc_pendulum"])
def test_a_one_joint_plant_runs_the_single_joint_loop_bit_for_bit(experiment):
    cfg = load_experiment(experiment, ("simulation.duration=1.0",))
    law = cfg.build_controller()
    single = rollout_mujoco(cfg, law)
    plant = mujoco_plant(cfg)
    joints = JointsPlant(plant.model, joints=[plant.joint], actuators=[plant.actuator],
                         motors=[plant.motor])
    for engine in ("compiled", "callback"):
        multi = simulate_mujoco(joints, DecentralisedAFBC([law]), [cfg.reference],
                                np.array(cfg.x0), mujoco_settings(cfg), engine=engine)
        assert multi.u.shape == (len(single), 1)
        _same(_one_joint(multi), dataclasses.replace(single, meta={}))
        assert multi.meta["joints"][0]["bounds"] == single.meta["bounds"]


# ------------------------------------------------- N = 2: decoupled, then coupled

_TWO_PENDULUMS = """<mujoco><compiler angle="radian"/><option timestep="0.002"/>
<worldbody>
  <body name="a" pos="0 0 0"><joint name="qa" type="hinge" axis="0 -1 0" damping="0.5"
      range="-1.2 1.2"/>
    <geom type="capsule" fromto="0 0 0 0 0 -0.6" size="0.03" mass="1" contype="0"
      conaffinity="0"/></body>
  <body name="b" pos="1 0 0"><joint name="qb" type="hinge" axis="0 -1 0" damping="0.2"/>
    <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.02" mass="0.5" contype="0"
      conaffinity="0"/></body>
</worldbody>
<actuator><motor name="ma" joint="qa" gear="2"/><motor name="mb" joint="qb"/></actuator>
</mujoco>"""

_ONE_PENDULUM = """<mujoco><compiler angle="radian"/><option timestep="0.002"/>
<worldbody>{body}</worldbody><actuator>{actuator}</actuator></mujoco>"""


def _alone(which: str) -> mujoco.MjModel:
    """Pendulum ``which`` of _TWO_PENDULUMS in a model of its own."""
    xml = _TWO_PENDULUMS
    body = xml[xml.index(f'<body name="{which}"'):]
    body = body[:body.index("</body>") + len("</body>")]
    actuator = f'<motor name="m{which}" joint="q{which}"' + (' gear="2"/>' if which == "a"
                                                             else "/>")
    return mujoco.MjModel.from_xml_string(_ONE_PENDULUM.format(body=body, actuator=actuator))


_REFS = [SineSum((0.4,), (1.0,), (0.0,), 0.2), SineSum((0.3,), (2.0,), (0.5,), -0.1)]


def test_each_joint_of_two_decoupled_pendulums_is_that_pendulum_alone():
    from fuzzyctl.plants.mujoco.plant import MujocoPlant

    model = mujoco.MjModel.from_xml_string(_TWO_PENDULUMS)
    plant = JointsPlant(model, joints=["qa", "qb"], actuators=["ma", "mb"])
    laws = [_law(1.2), _law(1.5, k=6.0)]
    settings = [MujocoSettings(duration=1.0, noise_variance=1e-6, seed=7, control_period=0.01,
                               state_bound=(1.5, 50.0)),
                MujocoSettings(duration=1.0, noise_variance=4e-6, seed=11)]
    x0 = np.array([0.1, 0.0, -0.2, 0.3])
    both = simulate_mujoco(plant, DecentralisedAFBC(laws), _REFS, x0, settings)
    assert both.success and both.u.shape == (501, 2) and both.x.shape == (501, 4)
    for j, which in enumerate("ab"):
        alone = MujocoPlant(_alone(which), joint=f"q{which}", actuator=f"m{which}")
        want = simulate_mujoco(alone, laws[j], _REFS[j], x0[2 * j:2 * j + 2], settings[j])
        got = both.joint(j)
        for name in ("x", "y", "y_m", "u", "z", "adaptive", "actuator_force"):
            np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0,
                                       atol=1e-12, err_msg=f"joint {which}: {name}")
        assert np.ptp(got.u) > 0.1  # it did something
    # one settings for all: joint j's noise from seed + j, the stacked state bound split
    shared = simulate_mujoco(plant, DecentralisedAFBC(laws), _REFS, x0, MujocoSettings(
        duration=0.2, noise_variance=1e-6, seed=7, state_bound=(1.5, 50.0, 2.0, 60.0)))
    noise = shared.y - shared.x[:, [0, 2]]
    assert not np.allclose(noise[:, 0], noise[:, 1])
    assert shared.meta["joints"][1]["seed"] == 8


def _arm(motor_on_elbow: bool = False) -> tuple[JointsPlant, DecentralisedAFBC, np.ndarray]:
    model = load_model("two_link_arm")
    motors = [None, DCMotor(inductance=0.025, resistance=8.0, back_emf=2.0)
              if motor_on_elbow else None]
    if motor_on_elbow:
        model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        model.opt.timestep = 0.001
    plant = JointsPlant(model, joints=["shoulder", "elbow"],
                        actuators=["shoulder_motor", "elbow_motor"], motors=motors)
    law = DecentralisedAFBC([_law(2.6), _law(2.6, motor=motor_on_elbow)], names=plant.joints)
    x0 = [0.2, 0.0, 0.5, 0.0] + ([0.0] if motor_on_elbow else [])
    return plant, law, np.array(x0)


@pytest.mark.parametrize("motor_on_elbow", [False, True])
def test_the_engines_are_equal_bit_for_bit_on_a_coupled_arm(motor_on_elbow):
    plant, law, x0 = _arm(motor_on_elbow)
    settings = MujocoSettings(duration=1.0, noise_variance=1e-6, control_period=0.004)
    runs = [simulate_mujoco(plant, law, _REFS, x0, settings, engine=e)
            for e in ("compiled", "callback")]
    _same(*runs)
    assert runs[0].meta["engine"] == "compiled" and runs[1].meta["engine"] == "callback"
    assert runs[0].success and np.ptp(runs[0].x[:, 2]) > 0.05
    if motor_on_elbow:  # the elbow's x^2 = (q, q', tau): its torque is what MuJoCo applied
        np.testing.assert_array_equal(runs[0].x[1:, 4], runs[0].actuator_force[:-1, 1])


# ------------------------------------------------------------- verdicts and failures


def test_the_verdict_is_per_joint_and_names_the_joint_that_failed():
    model = mujoco.MjModel.from_xml_string(_TWO_PENDULUMS)
    plant = JointsPlant(model, joints=["qa", "qb"], actuators=["ma", "mb"])
    law = DecentralisedAFBC([_law(1.2), _law(1.5)], names=plant.joints)
    refs = [SineSum(offset=1.5), _REFS[1]]  # joint qa is sent past its 1.2 rad stop
    traj = simulate_mujoco(plant, law, refs, np.array([0.1, 0.0, -0.2, 0.3]),
                           MujocoSettings(duration=2.0))
    metrics = compute_metrics(traj, transient=0.5)
    qa, qb = metrics["joints"]["qa"], metrics["joints"]["qb"]
    assert not qa["success"] and "on_limit" in {f["criterion"] for f in qa["failed"]}
    # qb is judged on its own: qa's stop is not its failure (its hand-set gains lag its
    # sine over [0.5, 2] s, which the verdict now judges: a window of 1 s at least)
    assert "on_limit" not in {f["criterion"] for f in qb["failed"]}, qb["summary"]
    assert not metrics["success"] and metrics["summary"].startswith("failed: joint 'qa'")
    assert len(metrics["iae"]) == 2 and metrics["iae"][1] == qb["iae"]


def test_a_diverging_joint_stops_the_run_in_both_engines_and_is_named(tmp_path):
    plant, law, x0 = _arm()
    settings = [MujocoSettings(duration=1.0), MujocoSettings(duration=1.0, control_bound=0.5)]
    errors = []
    for engine in ("compiled", "callback"):
        with pytest.raises(DivergenceError, match="joint 'elbow': control became") as info:
            simulate_mujoco(plant, law, _REFS, x0, settings, engine=engine)
        errors.append(info.value)
    assert str(errors[0]) == str(errors[1])
    _same(errors[0].trajectory, errors[1].trajectory)
    traj = errors[0].trajectory
    assert traj.meta["stop"]["joint"] == "elbow"
    assert np.all(np.isfinite(traj.u[-1]))  # both joints logged the last sample
    traj.save(tmp_path / "t.npz")
    loaded = Trajectory.load(tmp_path / "t.npz")
    metrics = compute_metrics(loaded)
    shoulder, elbow = metrics["joints"]["shoulder"], metrics["joints"]["elbow"]
    assert elbow["failed"][0]["criterion"] == "control_unbounded"
    assert shoulder["failed"][0]["criterion"] == "stopped_early"  # stopped by the elbow


def test_the_plant_refuses_what_is_not_one_chain_per_joint():
    model = load_model("two_link_arm")
    with pytest.raises(ConfigError, match="joint 'elbow' is named twice"):
        JointsPlant(model, joints=["elbow", "elbow"], actuators=["shoulder_motor",
                                                                  "elbow_motor"])
    with pytest.raises(ConfigError, match="actuator 'elbow_motor' is named twice"):
        JointsPlant(model, joints=["shoulder", "elbow"], actuators=["elbow_motor",
                                                                    "elbow_motor"])
    with pytest.raises(ModelError, match="drives joint 'elbow', which is not in the joint "
                                         "list"):
        JointsPlant(model, joints=["shoulder"], actuators=["elbow_motor"])
    with pytest.raises(ModelError, match="'elbow_motor' \\(listed for joint 'shoulder'\\) "
                                         "drives joint 'elbow', listed with another"):
        JointsPlant(model, joints=["shoulder", "elbow"], actuators=["elbow_motor",
                                                                    "shoulder_motor"])
    ball = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint name="b" type="ball"/><geom size=".1"/></body>'
        '<body pos="1 0 0"><joint name="h"/><geom size=".1"/></body></worldbody>'
        '<actuator><motor name="m" joint="h"/></actuator></mujoco>')
    with pytest.raises(ModelError, match="'b' is a ball joint.*hinge or slide.*\\['h'\\]"):
        JointsPlant(ball, joints=["b"], actuators=["m"])
    plant, law, x0 = _arm()
    with pytest.raises(ConfigError, match="needs a law of 2 joints \\(a DecentralisedAFBC"):
        simulate_mujoco(plant, law.laws[0], _REFS, x0, MujocoSettings(duration=0.1))
    with pytest.raises(ConfigError, match="x0 must be 4 finite numbers"):
        simulate_mujoco(plant, law, _REFS, x0[:3], MujocoSettings(duration=0.1))
    with pytest.raises(ConfigError, match="different durations"):
        simulate_mujoco(plant, law, _REFS, x0, [MujocoSettings(duration=0.1),
                                                MujocoSettings(duration=0.2)])
    disturbed = MujocoSettings(duration=0.1, input_disturbance=SineSum((0.1,), (5.0,)))
    with pytest.raises(ConfigError, match="more than one joint, no joint's command may"):
        simulate_mujoco(plant, law, _REFS, x0, disturbed)

