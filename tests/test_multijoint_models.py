"""The multi-joint models against their closed forms (issue 12).

two_link_arm.xml: MuJoCo's qacc against M(q)^-1 (tau - C q' - G - B q') of
:class:`fuzzyctl.plants.two_link.TwoLinkArm` (textbook formulas, not MuJoCo's), at random
states inside the joint ranges, to round-off (1e-12 relative and absolute, as the
cart-pole's in test_models.py). The joint-space reference trajectories: derivatives against
finite differences and hand values.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fuzzyctl.core.reference import Waypoints
from fuzzyctl.plants.mujoco.models import load_model
from fuzzyctl.plants.mujoco.plant import JointsPlant
from fuzzyctl.plants.two_link import TwoLinkArm


def test_two_link_arm_qacc_equals_the_closed_form_dynamics():
    model = load_model("two_link_arm")
    assert (model.nq, model.nv, model.nu) == (2, 2, 2)
    plant = JointsPlant(model, joints=["shoulder", "elbow"],
                        actuators=["shoulder_motor", "elbow_motor"])
    data = mujoco.MjData(model)
    arm = TwoLinkArm()
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(-2.5, 2.5, 2)
        qd = rng.uniform(-4.0, 4.0, 2)
        tau = rng.uniform([-25, -10], [25, 10])
        plant.set_state(data, np.array([q[0], qd[0], q[1], qd[1]]))
        data.ctrl[:] = tau
        mujoco.mj_forward(model, data)
        assert data.nefc == 0  # inside the ranges, no contacts: pure dynamics
        want = arm.acceleration(q, qd, tau)
        np.testing.assert_allclose(data.qacc, want, rtol=1e-12, atol=1e-12)
        worst = max(worst, float(np.max(np.abs(data.qacc - want))))
    # and each term on its own: M from mj_fullM, the bias C q' + G from qfrc_bias
    mujoco.mj_forward(model, data)
    full = np.zeros((2, 2))
    mujoco.mj_fullM(model, data, full)
    np.testing.assert_allclose(full, arm.mass_matrix(data.qpos), rtol=1e-13, atol=1e-14)
    bias = arm.coriolis(data.qpos, data.qvel) @ data.qvel + arm.gravity_torque(data.qpos)
    np.testing.assert_allclose(data.qfrc_bias, bias, rtol=1e-12, atol=1e-12)


# ------------------------------------------------- joint-space reference trajectories


@pytest.mark.parametrize("kind", ["minimum_jerk", "cubic"])
def test_trajectory_derivatives_against_finite_differences(kind):
    path = Waypoints(times=(0.5, 1.5, 2.3, 4.0), positions=(0.2, 1.0, -0.3, 0.4), kind=kind)
    assert path.derivatives(0.5, 3)[0] == 0.2 and path.derivatives(9.0, 3).tolist() == [
        0.4, 0.0, 0.0, 0.0]
    np.testing.assert_array_equal(path.derivatives(0.0, 3), [0.2, 0.0, 0.0, 0.0])
    h = 1e-5
    for t in np.linspace(0.51, 3.99, 37):
        if np.min(np.abs(t - np.array(path.times))) < 1e-3:
            continue  # the jerk jumps at a waypoint: central differences straddle it
        d = path.derivatives(t, 3)
        up, down = path.derivatives(t + h, 3), path.derivatives(t - h, 3)
        fd = (up[:3] - down[:3]) / (2 * h)  # d/dt of y, y', y''
        np.testing.assert_allclose(d[1:], fd, rtol=1e-6, atol=1e-5, err_msg=f"t = {t}")
    for i, t in enumerate(path.times):  # y, y', y'' continuous at the waypoints, but the
        # cubic's y'' jumps where it meets the holds before the first and after the last
        left, right = path.derivatives(t - 1e-9, 2), path.derivatives(t + 1e-9, 2)
        end = kind == "cubic" and i in (0, len(path.times) - 1)
        np.testing.assert_allclose(left[:2 if end else 3], right[:2 if end else 3], atol=1e-6)
    if kind == "minimum_jerk":  # hand values: rest at waypoints, 15/8 of the mean speed
        mid = path.derivatives(1.0, 2)
        assert mid[0] == pytest.approx(0.6, abs=1e-15)
        assert mid[1] == pytest.approx(1.875 * 0.8 / 1.0, rel=1e-14)
        assert mid[2] == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(path.derivatives(1.5, 2)[1:], 0.0, atol=1e-12)
    else:  # scipy's clamped spline: zero velocity at both ends, through every waypoint
        assert path.derivatives(0.5, 1)[1] == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(path(np.array(path.times)), path.positions, atol=1e-12)


def test_trajectory_refuses_bad_waypoints():
    from fuzzyctl.errors import ConfigError

    with pytest.raises(ConfigError, match="finite and increasing"):
        Waypoints(times=(0.0, 1.0, 1.0), positions=(0.0, 1.0, 2.0))
    with pytest.raises(ConfigError, match=">= 2 waypoints"):
        Waypoints(times=(0.0,), positions=(0.0,))
    with pytest.raises(ConfigError, match="unknown trajectory kind 'quintic'.*minimum_jerk"):
        Waypoints(times=(0.0, 1.0), positions=(0.0, 1.0), kind="quintic")
