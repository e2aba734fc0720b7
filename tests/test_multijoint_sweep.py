"""Sweeps, variants, disturbances and data out on multi-joint specs (issue 12, item 5): the
reference-speed key (a waypoint trajectory's time scaled, its derivatives by hand and by
finite differences), the summed measures a sweep's table shows, per-joint export
columns, and a small sweep over payload and speed on the two-link arm."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fuzzyctl.analysis.metrics import totals
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core.reference import SineSum, Waypoints
from fuzzyctl.errors import ConfigError
from fuzzyctl.sim.trajectory import Trajectory


def test_a_faster_trajectory_reaches_its_waypoints_sooner_with_its_derivatives_by_hand():
    # one minimum-jerk segment from 0.2 to 1.0 over T = 2 s, at speed 4: over T / 4 = 0.5 s
    path = Waypoints(times=(0.0, 2.0), positions=(0.2, 1.0), speed=4.0)
    np.testing.assert_array_equal(path.scaled_times, [0.0, 0.5])
    rise, span = 0.8, 0.5
    for t in (0.05, 0.2, 0.25, 0.4):
        s = t / span  # y = y_a + rise (10 s^3 - 15 s^4 + 6 s^5), typed from the formula
        want = [0.2 + rise * (10 * s**3 - 15 * s**4 + 6 * s**5),
                rise / span * (30 * s**2 - 60 * s**3 + 30 * s**4),
                rise / span**2 * (60 * s - 180 * s**2 + 120 * s**3),
                rise / span**3 * (60 - 360 * s + 360 * s**2)]
        np.testing.assert_allclose(path.derivatives(t, 3), want, rtol=1e-12, atol=1e-12)
    # the peak speed 15/8 of the mean, four times the unscaled one
    assert path.derivatives(0.25, 1)[1] == pytest.approx(1.875 * rise / span, rel=1e-14)
    np.testing.assert_array_equal(path.derivatives(0.6, 2), [1.0, 0.0, 0.0])  # held
    assert path.offset == 0.2


@pytest.mark.parametrize("kind", ["minimum_jerk", "cubic"])
def test_speed_scales_time_and_the_derivatives_agree_with_finite_differences(kind):
    slow = Waypoints(times=(0.5, 1.5, 2.3, 4.0), positions=(0.2, 1.0, -0.3, 0.4), kind=kind)
    fast = slow.faster(2.5)
    assert fast.speed == 2.5 and fast.faster(2.0).speed == 5.0
    h = 1e-5
    for t in np.linspace(0.21, 1.59, 23):
        if np.min(np.abs(t - fast.scaled_times)) < 1e-3:
            continue  # the jerk jumps at a waypoint
        d = fast.derivatives(t, 3)
        fd = (fast.derivatives(t + h, 3)[:3] - fast.derivatives(t - h, 3)[:3]) / (2 * h)
        np.testing.assert_allclose(d[1:], fd, rtol=1e-6, atol=1e-4, err_msg=f"t = {t}")
        # the position is the slow trajectory's at 2.5 t (the same path, sooner)
        assert d[0] == pytest.approx(slow(2.5 * t), abs=1e-12)
    # the positions at the scaled times are the waypoints (a cubic passes through them)
    np.testing.assert_allclose(fast(fast.scaled_times), slow.positions, atol=1e-12)


def test_a_sine_sum_runs_faster_by_its_frequencies():
    sines = SineSum(amplitudes=(0.5,), frequencies=(2.0,), offset=0.1).faster(3.0)
    t = 0.37  # d/dt 0.5 sin(6 t) = 3 cos(6 t), by hand
    np.testing.assert_allclose(sines.derivatives(t, 1),
                               [0.1 + 0.5 * np.sin(6 * t), 3.0 * np.cos(6 * t)], rtol=1e-14)


def test_reference_speed_scales_every_joint_of_a_spec_and_bad_speeds_are_refused(tmp_path):
    base = load_experiment("robots/two_link_arm")
    cfg = load_experiment("robots/two_link_arm", ("mujoco.reference_speed=2.0",
                                                  "mujoco.joints.1.trajectory.speed=1.5"))
    assert [p.speed for p in cfg.references] == [2.0, 3.0]  # the joint's own speed times it
    for slow, fast, factor in zip(base.references, cfg.references, (2.0, 3.0), strict=True):
        for t in (0.3, 0.7, 1.1):
            got = fast.derivatives(t, 2)
            want = slow.derivatives(factor * t, 2) * factor ** np.arange(3)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    with pytest.raises(ConfigError, match="reference_speed must be finite and > 0"):
        load_experiment("robots/two_link_arm", ("mujoco.reference_speed=0.0",))
    with pytest.raises(ConfigError, match="trajectory speed must be a finite number > 0"):
        load_experiment("robots/two_link_arm", ("mujoco.joints.0.trajectory.speed=-1.0",))
    with pytest.raises(ConfigError, match="reference_speed scales the joint references of a "
                                          "multi-joint spec"):
        load_experiment("robots/dmc_cartpole", ("mujoco.reference_speed=2.0",))
    from fuzzyctl.config.spec import check_spec

    text = check_spec("robots/two_link_arm", ("mujoco.reference_speed=2.0",
                                              "mujoco.joints.1.trajectory.speed=1.5")).text()
    assert "t = [0, 2, 4, 6] s, q = [0.3, 1.2, 0.6, 0.3] at speed 3: reached at t = [0, 0.6667, " \
        "1.333, 2] s" in text


def _metrics(iae, iae_sum, rms, late, umax) -> dict:
    return {"iae": iae, "iae_sum": iae_sum, "rms_error": rms,
            "max_error_after_transient": late, "max_control": umax}


def test_totals_sum_the_iae_and_take_the_worst_joint():
    joints = {"a": _metrics(0.5, 50.0, 0.3, 0.1, 4.0), "b": _metrics(0.25, 25.0, 0.4, 0.2, 9.0)}
    got = totals({"iae": [0.5, 0.25], "joints": joints})
    assert got == {"iae": 0.75, "iae_sum": 75.0, "rms_error": pytest.approx(np.sqrt(0.125)),
                   "max_error_after_transient": 0.2, "max_control": 9.0}
    joints["b"]["max_error_after_transient"] = None  # stopped before the transient
    assert totals({"joints": joints})["max_error_after_transient"] is None
    one = _metrics(0.5, 50.0, 0.3, 0.1, 4.0)
    assert totals(one) == one  # one joint: its own
    # what `fuzzyctl run` prints and the report shows
    from fuzzyctl.analysis.metrics import numbers_text

    assert numbers_text({"joints": joints}) == (
        "over 2 joints: IAE = 0.75, sum|e_k| = 75, max|u| = 9; IAE per joint: a 0.5, b 0.25")
    assert numbers_text(one) == "IAE = 0.5, sum|e_k| = 50, max|u| = 4"


def _two_joint_trajectory() -> Trajectory:
    t = np.linspace(0.0, 0.3, 4)
    cols = np.arange(4 * 2, dtype=float).reshape(4, 2) / 7.0  # inexact binary floats
    return Trajectory(
        t=t, x=np.hstack([cols, cols + 1]), y=cols, y_m=cols + 0.5, u=-cols,
        z=np.hstack([cols, cols]), adaptive=np.hstack([cols, cols]),
        meta={"joints": [{"joint": "shoulder", "states": [0, 2], "adaptive": [0, 2]},
                         {"joint": "elbow", "states": [2, 4], "adaptive": [2, 4]}]},
        qpos=cols, contacts=np.zeros(4), limits=np.zeros(4), actuator_force=cols * 3)


def test_a_multi_joint_trajectory_exports_one_column_per_joint_bit_for_bit(tmp_path):
    from fuzzyctl.outputs.export import parquet_available, read_table, write_trajectory

    traj = _two_joint_trajectory()
    files = write_trajectory(traj, tmp_path / "t.csv")
    table = read_table(files[0])
    for name in ("y", "y_m", "u", "actuator_force"):
        for i, joint in enumerate(("shoulder", "elbow")):
            column = [float(v) for v in table[f"{name}.{joint}"]]
            np.testing.assert_array_equal(column, getattr(traj, name)[:, i])
    assert list(table)[:5] == ["t", "x1", "x2", "x3", "x4"]
    np.testing.assert_array_equal([float(v) for v in table["x3"]], traj.x[:, 2])
    if parquet_available():
        parquet = read_table(tmp_path / "t.parquet")
        assert parquet["u.elbow"] == traj.u[:, 1].tolist()


def test_compare_draws_multi_joint_runs_per_joint_and_refuses_other_joints(tmp_path):
    from fuzzyctl.outputs.compare import compare_runs
    from fuzzyctl.runner import run_experiment

    cfg = load_experiment("robots/two_link_arm", ("simulation.duration=0.2",))
    runs = [run_experiment(c, backend="mujoco", out=tmp_path, video=False).path
            for c in (cfg, dataclasses.replace(cfg, mujoco=dataclasses.replace(
                cfg.mujoco, reference_speed=2.0)))]
    result = compare_runs(runs, out=tmp_path)
    for row in result.rows:  # the summed IAE of each run's joints
        from fuzzyctl.core.io import read_json

        metrics = read_json(runs[result.rows.index(row)] / "metrics.json")
        assert row["iae"] == pytest.approx(sum(metrics["iae"]), rel=1e-12)
    assert "compare.png" in result.files
    single = run_experiment(load_experiment("robots/dmc_cartpole", (
        "simulation.duration=0.1",)), backend="mujoco", out=tmp_path, video=False).path
    with pytest.raises(ConfigError, match="same joints"):
        compare_runs([runs[0], single], out=tmp_path)


def test_a_sweep_over_payload_and_speed_on_the_two_link_arm(tmp_path):
    """The JACO sweep's axes on the two-link arm (0.3 s runs): a bad payload is recorded as
    failed and the others go on; the table shows the summed IAE and each joint's; a push
    (a dynamics disturbance on a link) is an axis too; the heat map is written."""
    from fuzzyctl.core.io import read_json
    from fuzzyctl.outputs.export import read_table
    from fuzzyctl.sweep.run import run_sweep
    from fuzzyctl.sweep.spec import load_sweep

    sweep = load_sweep({
        "name": "arm", "experiment": "robots/two_link_arm", "backend": "mujoco",
        "controllers": ["afbc", "fuzzyctl.studies.baselines:pd"], "transient": 0.1,
        "overrides": ["simulation.duration=0.3",
                      'mujoco.overrides.bodies=[{name = "link2", mass_scale = 1.0}]',
                      'simulation.disturbances=[{kind = "impulse", entry = "dynamics", '
                      'body = "link2", direction = [1.0, 0.0, 0.0], impulse = 0.0, '
                      'start = 0.1}]'],
        "heatmap": ["mujoco.overrides.bodies.0.mass_scale", "mujoco.reference_speed"],
        "grid": {"mujoco.overrides.bodies.0.mass_scale": [1.0, 2.0, -1.0],
                 "mujoco.reference_speed": [1.0, 4.0],
                 "simulation.disturbances.0.impulse": [0.0, 0.5]}})
    result = run_sweep(sweep, tmp_path, workers=2, progress=False)
    rows = result.rows
    assert len(rows) == 2 * 3 * 2 * 2
    bad = [r for r in rows if r["mujoco.overrides.bodies.0.mass_scale"] == -1.0]
    assert bad and all(r["status"] == "failed" and "mass_scale" in r["error"] for r in bad)
    good = [r for r in rows if r not in bad]
    assert all(r["status"] in ("ok", "untracked") for r in good)
    for r in good:
        record = read_json(tmp_path / "runs" / f"{r['id']}.json")
        joints = record["metrics"]["joints"]
        assert r["iae"] == pytest.approx(joints["shoulder"]["iae"] + joints["elbow"]["iae"],
                                         rel=1e-12)
        assert r["iae.elbow"] == joints["elbow"]["iae"]
        assert r["tracked.shoulder"] is joints["shoulder"]["success"]
        assert r["max_control"] == max(joints[j]["max_control"] for j in joints)
    # faster references: more error, for both controllers, at every payload and push
    for r in good:
        if r["mujoco.reference_speed"] == 4.0:
            slow = next(s for s in good if s["controller"] == r["controller"] and all(
                s[k] == r[k] for k in ("mujoco.overrides.bodies.0.mass_scale",
                                       "simulation.disturbances.0.impulse"))
                and s["mujoco.reference_speed"] == 1.0)
            assert r["iae"] > slow["iae"], (r["id"], r["controller"])
    table = read_table(tmp_path / "sweep.csv")
    assert {"iae.shoulder", "max_control.elbow", "tracked.elbow"} <= set(table)
    assert "heatmap.png" in result.files
