"""Outputs read at a glance, and data out (issue 13, items 6-7).

What these protect:
* units: u in N on the cart-pole, V on the arm with its motor, N m on a torque joint, the
  ctrl's scale when it is not 1 (dm_control's gear 10), none for the abstract Ex. 2; the
  cart-pole's other joint (the cart, m) found for its position panel; config keys as
  readable axis names;
* figures: the units on the axes, legends outside the data, the cart's position panel
  from ``traj.qpos``, an SVG beside every PNG, no "step check" jargon; u panels (one
  joint or one row per joint) draw the actuator's limits dashed and the applied command,
  which is what MuJoCo applied;
* heat maps: one colour scale for every panel, diverged cells never coloured by their
  partial-run IAE, untracked cells marked (the sweep's and the physics table's);
* videos: the ghost never covers the robot (it is pushed behind), the readout shows u and
  the cart, the strip's labels are not clipped, the size is refused before a run;
* data out: the trajectory as CSV that reads back bit for bit, and Parquet equal to it;
  ``compare`` overlays saved runs in one figure and one table; ``view`` says there is no
  display (exit 2) and its replay shows the recorded poses in time order.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from fuzzyctl.analysis.units import Units, analytic_units, label, mujoco_units, readable_key
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core.data import to_data
from fuzzyctl.core.io import write_json
from fuzzyctl.outputs.plots import plot_comparison, plot_paper_figure, save_figure
from fuzzyctl.plants.mujoco.models import load_model
from fuzzyctl.sim.trajectory import Trajectory


def _traj(units: Units, *, qpos: bool = False, k: int = 201, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    t = np.arange(k) * 0.01
    x1 = 0.1 * np.sin(t) + 0.001 * rng.standard_normal(k)
    x = np.stack([x1, np.gradient(x1, t)], axis=1)
    q = np.stack([-0.5 * t**2, x1], axis=1) if qpos else None  # (cart_slide, pole_hinge)
    return Trajectory(t=t, x=x, y=x1 + 0.01, y_m=0.1 * np.sin(t), u=rng.standard_normal(k),
                      z=x.copy(), adaptive=rng.random((k, 2)), qpos=q,
                      meta={"units": units.to_data()})


CARTPOLE = Units("rad", "N", (("cart_slide", 0, "m"),))


# ------------------------------------------------------------------------------ units


def test_units_of_the_analytic_plants():
    assert analytic_units("cartpole") == Units("rad", "N")
    assert analytic_units("second_order") == Units("", "")  # Ex. 2 is abstract
    assert analytic_units("one_link_arm") == Units("rad", "V")
    assert label("u", "N") == "u (N)" and label("u", "") == "u"


def test_units_of_mujoco_plants():
    from fuzzyctl.runner import compiled_model, run_units

    ex1 = load_experiment("ex1_pendulum")
    units = run_units(ex1, "mujoco")
    assert (units.output, units.control) == ("rad", "N")
    model = compiled_model(ex1)
    cart = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "cart_slide")
    assert units.joints == (("cart_slide", int(model.jnt_qposadr[cart]), "m"),)
    assert run_units(load_experiment("ex3_arm_tracking"), "mujoco").control == "V"
    pendulum = load_experiment("robots/dmc_pendulum")
    assert run_units(pendulum, "mujoco").control == "N m"  # a hinge torque, gear 1
    dmc = load_experiment("robots/dmc_cartpole")
    assert run_units(dmc, "mujoco").control == "1 = -10 N"  # gear 10, flipped by the spec
    arm = load_model("one_link_arm")
    assert mujoco_units(arm, "shoulder", "joint_torque", motor=False).control == "N m"


@pytest.mark.parametrize(("key", "expected"), [
    ("mujoco.overrides.bodies.0.length_scale", "pole length ×"),
    ("mujoco.overrides.bodies.0.mass_scale", "pole mass ×"),
    ("afbc.steps.1.k", "AFBC gain k_2"),
    ("afbc.steps.1.rate_theta", "AFBC rate Γ_22 (θ̂)"),
    ("plant_params.pole_mass", "pole mass (kg)"),
    ("seed", "seed"),
])
def test_config_keys_read_as_names(key, expected):
    data = {"mujoco": {"overrides": {"bodies": [{"name": "pole", "mass_scale": 1.0}]}}}
    assert readable_key(key, data) == expected


# ---------------------------------------------------------------------------- figures


def _ylabels(fig) -> list[str]:
    return [ax.get_ylabel() for ax in fig.axes]


def test_response_figure_has_units_a_cart_panel_and_legends_outside(tmp_path):
    fig = plot_paper_figure({"afbc": _traj(CARTPOLE, qpos=True)}, title="t",
                            adaptive_labels=[{1: "theta", 0: "psi"}])
    labels = _ylabels(fig)
    assert labels == ["output (rad)", "$u$ (N)", "cart_slide (m)", "estimate (no unit)"]
    cart = fig.axes[2].lines[0].get_ydata()
    assert cart[-1] == pytest.approx(-0.5 * 2.0**2)  # the recorded cart position
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is not None:  # to the right of the plotting area, never over the data
            assert legend.get_window_extent(renderer).x0 >= ax.get_window_extent().x1
    path = save_figure(fig, tmp_path / "response.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert ET.parse(tmp_path / "response.svg").getroot().tag.endswith("svg")


def test_abstract_example_has_no_units_and_comparison_overlays_references():
    none = Units("", "")
    first, second = _traj(none), _traj(none, seed=1)
    second.y_m = second.y_m * 2  # another reference: drawn too
    fig = plot_comparison({"a": first, "b": second}, title="t")
    assert _ylabels(fig) == ["output", "$x_1 - y_m$", "$u$"]
    assert len(fig.axes) == 3  # no qpos: no joint panel
    dotted = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == ":"]
    assert len(dotted) == 1 and np.array_equal(dotted[0].get_ydata(), second.y_m)


def test_figure_titles_say_what_the_step_check_means():
    from fuzzyctl.studies.steps import ResolutionCheck

    check = ResolutionCheck(step=0.005, success=True, message="", iae_change=0.001,
                            max_control_change=0.0, adaptive_change=0.02, wall_time=0.0)
    text = check.plain()
    assert "step check" not in text
    assert text == ("rerun at 0.005 s changes IAE 0.1 %, final estimates 2 %, max |u| 0 %: "
                    "the step is small enough")


# --------------------------------------------------------------------------- heat maps


def _sweep(tmp_path):
    from fuzzyctl.sweep.spec import load_sweep

    spec = tmp_path / "s.toml"
    spec.write_text(
        'experiment = "ex1_pendulum"\nbackend = "mujoco"\ncontrollers = ["afbc", "iafc"]\n'
        "overrides = ['mujoco.overrides.bodies=[{name = \"pole\", mass_scale = 1.0, "
        "length_scale = 1.0}]']\n[grid]\n\"mujoco.overrides.bodies.0.mass_scale\" = [1.0, 2.0]\n"
        "\"mujoco.overrides.bodies.0.length_scale\" = [1.0, 2.0]\n")
    return load_sweep(spec)


def test_sweep_heatmap_shares_one_scale_and_never_colours_a_diverged_cell(tmp_path):
    from fuzzyctl.sweep.plots import plot_heatmap

    sweep = _sweep(tmp_path)
    mass, length = "mujoco.overrides.bodies.0.mass_scale", "mujoco.overrides.bodies.0.length_scale"
    rows = []
    for c, base in (("afbc", 1.0), ("iafc", 10.0)):
        for m in (1.0, 2.0):
            for ln in (1.0, 2.0):
                status = "ok"
                if (c, m, ln) == ("afbc", 2.0, 2.0):
                    status = "diverged"  # a small partial-run IAE: must not look good
                if (c, m, ln) == ("iafc", 1.0, 2.0):
                    status = "untracked"
                iae = 0.001 if status == "diverged" else base * m * ln
                rows.append({"controller": c, mass: m, length: ln, "status": status,
                             "iae": iae})
    fig = plot_heatmap(sweep, rows, (mass, length))
    panels = [ax for ax in fig.axes if ax.images]
    assert len(panels) == 2 and len(fig.axes) == 3  # two panels, ONE colour bar
    norms = {(ax.images[0].norm.vmin, ax.images[0].norm.vmax) for ax in panels}
    assert norms == {(1.0, 40.0)}  # min over both panels, max over both
    afbc = panels[0].images[0].get_array()
    assert afbc.mask[1, 1] and not afbc.mask[0, 0]  # the diverged cell is not coloured
    iafc = panels[1].images[0].get_array()
    assert iafc.mask[1, 0]  # the untracked run is no tracked IAE either
    texts = [t.get_text() for t in panels[0].texts]
    assert "1/1 diverged" in texts
    assert "1/1 untracked" in [t.get_text() for t in panels[1].texts]
    assert panels[0].get_xlabel() == "pole mass ×"
    assert panels[0].get_ylabel() == "pole length ×"


def test_physics_table_never_colours_a_diverged_run():
    from fuzzyctl.studies.physics import plot_physics_table

    def row(variant, controller, status, iae, tracked=True):
        return {"robot": "cartpole", "variant": variant, "controller": controller,
                "status": status, "iae": iae, "t_diverged": 3.2 if status == "diverged"
                else None, "tracked": tracked}

    rows = [row("nominal", "afbc", "bounded", 0.2), row("nominal", "iafc", "bounded", 2.0),
            row("stops", "afbc", "diverged", 0.01), row("stops", "iafc", "bounded", 5.0,
                                                        tracked=False)]
    fig = plot_physics_table(rows, title="t")
    ax = next(a for a in fig.axes if a.images)
    grid = ax.images[0].get_array()
    assert grid.mask[1, 0]  # diverged: no colour from its partial IAE of 0.01
    assert ax.images[0].norm.vmin == pytest.approx(math.log10(0.2))
    texts = [t.get_text() for t in ax.texts]
    assert "diverged\nat t = 3.2 s" in texts and "5\nnot tracked" in texts


def _limited(traj: Trajectory, *, ctrlrange=None, over_gain=None, control_limit=None,
             command: str = "u", motor=None) -> Trajectory:
    """``traj`` with the actuator bounds a MuJoCo run records (bounds.model_bounds)."""
    bounds = {"actuator": {"name": "a", "command": command, "ctrlrange": ctrlrange,
                           "forcerange_over_gain": over_gain}}
    if motor is not None:
        bounds["motor"] = motor
    traj.meta |= {"bounds": bounds, "control_limit": control_limit}
    return traj


def _dashed_levels(ax) -> list[float]:
    return sorted(float(line.get_ydata()[0]) for line in ax.lines
                  if line.get_linestyle() == "--" and np.ptp(line.get_ydata()) == 0)


def _line(ax, label: str):
    (line,) = [line for line in ax.lines if line.get_label() == label]
    return np.asarray(line.get_ydata(), dtype=float)


def test_u_panel_draws_the_actuator_limits_and_the_applied_command():
    traj = _limited(_traj(CARTPOLE), ctrlrange=[-0.8, 1.0], over_gain=[-2.0, 0.6])
    fig = plot_paper_figure({"afbc": traj}, title="t")
    ax = fig.axes[1]  # panel (b), u
    assert _dashed_levels(ax) == [-0.8, 0.6]  # the tighter of ctrlrange and forcerange / gain
    np.testing.assert_array_equal(_line(ax, "commanded"), traj.u)
    applied = _line(ax, "applied (clamped)")
    np.testing.assert_array_equal(applied, np.minimum(np.maximum(traj.u, -0.8), 0.6))
    assert (applied != traj.u).any()  # this u does leave the limits
    # no limit, no lines: the paper's analytic figures are drawn as before
    plain = plot_paper_figure({"afbc": _traj(CARTPOLE)}, title="t").axes[1]
    assert _dashed_levels(plain) == [] and [line.get_label() for line in plain.lines] == ["afbc"]


def test_a_motor_run_gets_its_voltage_limit_on_u_and_its_torque_panel():
    traj = _traj(Units("rad", "V"))
    traj.x = np.column_stack([traj.x, 3 * np.sin(traj.t * 7)])  # x_3, the motor torque
    _limited(traj, command="x_3", ctrlrange=[-2.0, 2.5],
             motor={"voltage_limit": 1.5, "torque_range": [-2.0, 2.5]})
    fig = plot_paper_figure({"afbc": traj}, title="t")
    assert _ylabels(fig)[:3] == ["output (rad)", "$u$ (V)", "$x_3$ (N m)"]
    assert _dashed_levels(fig.axes[1]) == [-1.5, 1.5]
    assert _dashed_levels(fig.axes[2]) == [-2.0, 2.5]
    np.testing.assert_array_equal(_line(fig.axes[2], "applied (clamped)"),
                                  np.clip(traj.x[:, 2], -2.0, 2.5))


def test_each_joint_row_draws_its_own_actuators_limits():
    from fuzzyctl.outputs.plots import plot_joints

    t = np.arange(101) * 0.01
    u = np.stack([3 * np.sin(5 * t), 0.5 * np.cos(5 * t)], axis=1)
    q = 0.1 * np.stack([np.sin(t), np.cos(t)], axis=1)
    x = np.column_stack([q[:, 0], 0 * t, q[:, 1], 0 * t])
    limits = {"shoulder": [-2.0, 2.0], "elbow": [-0.4, 0.4]}
    joints = [{"joint": name, "states": [2 * i, 2 * i + 2], "adaptive": [i, i + 1],
               "control_limit": None, "bounds": {"actuator": {
                   "name": name, "command": "u", "ctrlrange": lim,
                   "forcerange_over_gain": None}}}
              for i, (name, lim) in enumerate(limits.items())]
    traj = Trajectory(t=t, x=x, y=q, y_m=q, u=u, z=x.copy(), adaptive=np.zeros((101, 2)),
                      meta={"joints": joints, "units": Units("rad", "N m").to_data()})
    fig = plot_joints({"afbc": traj}, title="t")
    for row, (name, (lo, hi)) in enumerate(limits.items()):
        ax = fig.axes[2 * row + 1]
        assert ax.get_title(loc="left").startswith(name)
        assert _dashed_levels(ax) == [lo, hi]
        np.testing.assert_array_equal(_line(ax, "applied (clamped)"),
                                      np.clip(u[:, row], lo, hi))


def test_the_applied_command_is_what_mujoco_applied():
    """On a MuJoCo run whose elbow sits at its ctrlrange, u clipped to the recorded limits
    is the actuator force MuJoCo reports (a motor of gain 1)."""
    from fuzzyctl.outputs.plots import applied_command
    from fuzzyctl.runner import rollout

    config = load_experiment("robots/two_link_arm", (
        'mujoco.overrides.actuators=[{name="elbow_motor", ctrlrange=[-1.2, 1.2]}]',
        "simulation.duration=1.5"))
    elbow = rollout(config, backend="mujoco").joint("elbow")
    assert np.mean(np.abs(elbow.u) > 1.2) > 0.1  # the law asks for more than it can give
    np.testing.assert_allclose(applied_command(elbow), elbow.actuator_force, atol=1e-12)


# ----------------------------------------------------------------------------- videos


def test_ghost_is_behind_the_robot_and_leaves_its_pixels_alone():
    from fuzzyctl.outputs.render import render_frames

    model = load_model("cartpole")
    t = np.arange(0, 0.1001, 0.01)
    x1 = np.full_like(t, 0.25)
    for y_m in (0.25, 0.0):  # perfect tracking, then the ghost beside the pole
        traj = Trajectory(t=t, x=np.stack([x1, 0 * t], axis=1), y=x1, y_m=np.full_like(t, y_m),
                          u=0 * t, z=np.zeros((len(t), 2)), adaptive=np.zeros((len(t), 1)))
        kw = dict(joint="pole_hinge", fps=10, width=160, height=120, overlay=False, plot=False)
        plain = render_frames(traj, model, ghost=False, **kw)[0].astype(int)
        ghost = render_frames(traj, model, ghost=True, **kw)[0].astype(int)
        pole = (plain[..., 0] > 150) & (plain[..., 0] - plain[..., 2] > 80)  # orange pole
        assert pole.sum() > 20
        # the pole's own pixels keep their colour (a ghost in front tinted them green)
        assert np.abs(ghost[pole] - plain[pole]).max() <= 12
        changed = np.abs(ghost - plain).sum(axis=2) > 30
        greener = ghost[changed][:, 1] - ghost[changed][:, 0]
        assert changed.sum() > 10 and greener.mean() > 20  # the ghost shows, green


def test_video_readout_has_u_and_the_cart_and_the_strip_is_not_clipped():
    from fuzzyctl.outputs import overlay as strip_overlay
    from fuzzyctl.outputs import render

    overlay = strip_overlay._Overlay(unit="rad", control_unit="V", joints=(("cart_slide", "m"),),
                              width=640, height=480, ghost=True)
    lines = overlay._lines(1.0, 0.1, 0.05, -123.4, [-18.5])
    assert lines[4].split() == ["u", "=", "-123", "V"]
    assert lines[5].split() == ["cart_slide", "=", "-18.500", "m"]
    strip = strip_overlay._Plot(_traj(CARTPOLE), joint="pole_hinge", unit="rad", control_unit="N",
                         width=640, height=render.plot_height(480))
    background = strip.background
    for edge in (background[:, 0], background[:, -1], background[0], background[-1]):
        assert (edge == 255).all()  # nothing drawn on the border: no label cut off
    assert len(strip._boxes) == 2  # x_1 and y_m above, u below


def test_run_refuses_an_odd_video_size_before_anything_is_written(tmp_path):
    from fuzzyctl.cli import main

    assert main(["run", "ex1_pendulum", "--backend", "mujoco", "--width", "641",
                 "--out", str(tmp_path)]) == 2
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- data out


def test_trajectory_csv_reads_back_bit_for_bit_and_parquet_matches(tmp_path):
    from fuzzyctl.outputs.export import read_table, write_trajectory

    traj = _traj(CARTPOLE, qpos=True)
    traj.contacts = np.arange(len(traj.t)) % 3
    files = write_trajectory(traj, tmp_path / "trajectory.csv")
    csv = read_table(files[0])
    assert list(csv)[:5] == ["t", "x1", "x2", "y", "y_m"]
    assert np.array_equal(np.array(csv["u"], dtype=float), traj.u)  # repr: exact
    assert np.array_equal(np.array(csv["qpos0"], dtype=float), traj.qpos[:, 0])
    assert np.array_equal(np.array(csv["adaptive2"], dtype=float), traj.adaptive[:, 1])
    pytest.importorskip("pyarrow")
    assert files[1].suffix == ".parquet"
    parquet = read_table(files[1])
    assert list(parquet) == list(csv)
    for name in csv:
        assert np.array_equal(np.array(parquet[name], dtype=float),
                              np.array(csv[name], dtype=float)), name
    assert parquet["contacts"][:4] == [0, 1, 2, 0]  # integers stay integers


def test_trajectory_csv_is_python_repr_of_every_number_and_parquet_the_csv_read_back(
        tmp_path):
    """The fast writer (Arrow formats the text, the Parquet table is built from the
    numbers) writes the bytes of the plain one: repr of each number, the CSV read back."""
    pytest.importorskip("pyarrow")
    from fuzzyctl.outputs.export import (
        csv_text,
        csv_to_parquet,
        trajectory_columns,
        write_trajectory,
    )

    rng = np.random.default_rng(0)
    traj = _traj(CARTPOLE, qpos=True)
    n = len(traj.t)
    wild = rng.standard_normal(n) * 10.0 ** rng.uniform(-8, 18, n)
    wild[:12] = [0.0, -0.0, 1.0, -3.0, 1e-4, 9.999999999999999e-05, 1e-5, 1e-7, 1e15,
                 12345678901234.5, 2.0 ** 53, 5e-324]
    wild[12::9], wild[13::11] = np.nan, -np.inf
    traj.x = np.column_stack([wild, np.trunc(wild[::-1])])  # x2: integers, many huge
    traj.z = traj.z.astype(np.float32)
    traj.adaptive = np.column_stack([traj.adaptive, np.full(n, np.nan)])  # an empty column
    traj.contacts = rng.integers(0, 3, n)
    traj.limits = rng.integers(0, 2, n).astype(bool)
    files = write_trajectory(traj, tmp_path / "fast" / "trajectory.csv")
    plain = tmp_path / "plain" / "trajectory.csv"
    plain.parent.mkdir()
    plain.write_text(csv_text(trajectory_columns(traj)))
    assert files[0].read_bytes() == plain.read_bytes()
    meta = {"units": traj.meta.get("units"), "success": traj.success,
            "message": traj.message}
    twin = csv_to_parquet(plain, metadata={"fuzzyctl": json.dumps(meta, default=str)})
    assert files[1].read_bytes() == twin.read_bytes()


def test_tables_with_text_and_empty_cells_go_to_parquet(tmp_path):
    pytest.importorskip("pyarrow")
    from fuzzyctl.outputs.export import read_table, write_csv

    files = write_csv(tmp_path / "t.csv", "run,status,iae,error\n0,ok,0.5,\n1,failed,,boom\n")
    table = read_table(files[1])
    assert table == {"run": [0, 1], "status": ["ok", "failed"], "iae": [0.5, None],
                     "error": [None, "boom"]}


def _saved_run(root, name: str, traj: Trajectory, iae: float):
    folder = root / name
    folder.mkdir(parents=True)
    write_json(folder / "config.json", to_data(load_experiment("ex1_pendulum")))
    traj.save(folder / "trajectory.npz")
    write_json(folder / "metrics.json", {"summary": "tracked", "iae": iae, "iae_sum": 1.0,
                                         "max_error_after_transient": 0.01,
                                         "max_control": 2.0, "rms_error": 0.5})
    write_json(folder / "manifest.json", {"experiment": "ex1_pendulum", "controller": name,
                                          "backend": "mujoco", "seed": 0})
    return folder


def test_compare_overlays_saved_runs_in_one_figure_and_one_table(tmp_path, capsys):
    from fuzzyctl.cli import main

    a = _saved_run(tmp_path / "runs", "afbc", _traj(CARTPOLE, qpos=True), 0.123)
    b = _saved_run(tmp_path / "runs", "iafc", _traj(CARTPOLE, qpos=True, seed=1), 0.456)
    assert main(["compare", str(a), str(b), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "| afbc | ex1_pendulum | afbc | mujoco | 0 | tracked | 0.123 |" in printed
    assert "0.456" in printed and "| 2 |" in printed  # the time reached, from the trajectory
    (folder,) = (tmp_path / "out" / "compare").iterdir()
    names = sorted(p.name for p in folder.iterdir())
    assert {"compare.png", "compare.svg", "compare.md", "compare.csv"} <= set(names)
    assert main(["compare", str(a), "--out", str(tmp_path / "out")]) == 2  # one run


def test_view_without_a_display_says_so(tmp_path, monkeypatch, capsys):
    from fuzzyctl.cli import main
    from fuzzyctl.outputs.viewer import display_available

    assert not display_available({}, "linux")
    assert display_available({"DISPLAY": ":0"}, "linux")
    assert display_available({}, "darwin")
    run = _saved_run(tmp_path, "afbc", _traj(CARTPOLE, qpos=True), 0.1)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if display_available():
        pytest.skip("this platform always has a display")
    assert main(["view", str(run)]) == 2
    err = capsys.readouterr().err
    assert "no display" in err and f"fuzzyctl render {run}" in err


def test_view_replays_a_run_on_a_virtual_display(tmp_path):
    """The real viewer (GLFW in its own process) on Xvfb: .ci/run installs xvfb."""
    import os
    import shutil
    import subprocess
    import sys

    if shutil.which("xvfb-run") is None:
        if os.environ.get("CI"):
            pytest.fail("needs xvfb-run (apt-get install xvfb)")
        pytest.skip("needs xvfb-run (apt-get install xvfb)")
    run = _saved_run(tmp_path, "afbc", _traj(CARTPOLE, qpos=True), 0.1)
    done = subprocess.run(["xvfb-run", "-a", sys.executable, "-m", "fuzzyctl.cli", "view",
                           str(run), "--once", "--speed", "8"], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert "replayed" in done.stdout and f"poses of {run}" in done.stdout


def test_replay_shows_the_recorded_poses_in_time_order():
    from fuzzyctl.outputs.viewer import replay, replay_poses

    model = load_model("cartpole")
    data = mujoco.MjData(model)
    traj = _traj(CARTPOLE, qpos=True, k=11)
    poses = replay_poses(model, traj, "pole_hinge")
    clock = {"now": 0.0}
    seen = []

    def sync():
        seen.append(data.qpos.copy())

    def sleep(seconds):
        clock["now"] += seconds

    shown = replay(model, data, traj.t, poses, is_running=lambda: True, sync=sync, loop=False,
                   speed=2.0, clock=lambda: clock["now"], sleep=sleep)
    assert shown == 11
    assert np.array_equal(np.array(seen), traj.qpos)
    assert clock["now"] == pytest.approx(0.05)  # 0.1 s of run at twice real time
