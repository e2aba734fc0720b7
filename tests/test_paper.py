"""The paper reproduction (fuzzyctl.studies, fuzzyctl.outputs.plots): files, tables, figures, step
choice and the IAFC survival study, end to end on short horizons (quick=True)."""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from matplotlib._pylab_helpers import Gcf

from fuzzyctl.config.spec import load_experiment
from fuzzyctl.outputs.plots import plot_paper_figure
from fuzzyctl.outputs.provenance import run_metadata
from fuzzyctl.sim.analytic import simulate
from fuzzyctl.sim.trajectory import Trajectory
from fuzzyctl.studies.figures import EXPERIMENTS
from fuzzyctl.studies.paper import (
    QUICK_HORIZON,
    QUICK_SEEDS,
    paper_runs,
    reproduce_paper,
    table_row,
)
from fuzzyctl.studies.steps import (
    ADAPTIVE_TOLERANCE,
    IAE_TOLERANCE,
    STEP_CANDIDATES,
    ResolutionCheck,
    RunResult,
    choose_step,
    run_once,
    step_ladder,
)

ROOT = Path(__file__).resolve().parent.parent
FIGURES = [f"fig{n}.png" for n in range(3, 9)]
QUICK = (f"simulation.duration={QUICK_HORIZON}",)


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("paper")
    return out, reproduce_paper(out, progress=False, quick=True)


def test_every_expected_file_is_written_and_no_temporary_is_left(quick):
    out, result = quick
    expected = FIGURES + [f"compare_{name}.png" for name in EXPERIMENTS]
    expected += [f"{name}_{ctrl}.npz" for name, ctrl in paper_runs()]
    expected += [f"iae_table.{ext}" for ext in ("md", "csv", "json")]
    expected += [f"iafc_survival.{ext}" for ext in ("md", "json", "png")]
    expected += ["manifest.json"]
    written = {p.name for p in out.iterdir()}
    assert set(expected) <= written
    assert not [name for name in written if name.startswith(".")], "temporary file left"
    assert set(expected) <= set(result["files"])


def test_table_has_a_row_per_experiment_with_the_paper_value_beside_ours(quick):
    out, result = quick
    rows = json.loads((out / "iae_table.json").read_text())["rows"]
    assert rows == result["rows"]
    assert {(r["experiment"], r["controller"]) for r in rows} == set(paper_runs())
    md = (out / "iae_table.md").read_text().splitlines()
    for name in EXPERIMENTS:
        paper = load_experiment(name).paper.iae
        (afbc,) = [r for r in rows if r["experiment"] == name and r["controller"] == "afbc"]
        assert afbc["paper_iae"] == paper
        assert afbc["iae"] > 0 and afbc["iae_sum"] > afbc["iae"]  # sum on 0.01 s, no dt
        assert afbc["n_adapted"] == 4 if name.startswith(("ex2", "ex3")) else 2
        assert afbc["horizon"] == QUICK_HORIZON
        (line,) = [s for s in md if s.startswith(f"| {name} | Fig.") and "| afbc |" in s]
        assert (f"{paper:.4g}" if paper is not None else "not printed") in line
        assert any(r["experiment"] == name and r["controller"] == "ideal" for r in rows)
    with open(out / "iae_table.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == len(rows)


def test_rows_say_which_step_was_used_and_why(quick):
    _, result = quick
    rows = {(r["experiment"], r["controller"]): r for r in result["rows"]}
    ex1 = rows[("ex1_pendulum", "afbc")]
    assert ex1["step"] == 0.01 and ex1["steps_diverged"] == []
    assert ex1["step_reason"].startswith("printed step bounded")
    for r in rows.values():
        assert r["step"] in STEP_CANDIDATES
        assert r["bounded"] == (r["status"] == "bounded")
        assert all(s > r["step"] for s in r["steps_diverged"])  # only larger ones failed
        if r["steps_diverged"]:
            assert r["step_reason"].startswith("printed step diverged")


def test_every_bounded_run_is_checked_at_the_next_smaller_step(quick):
    _, result = quick
    for r in result["rows"]:
        check = r["resolution_check"]
        assert check is not None, r["experiment"]
        assert check["step"] == max(s for s in STEP_CANDIDATES if s < r["step"])
        assert r["step_check"].startswith(f"vs {check['step']:g} s") or not check["success"]
        assert ("NOT resolved" in r["step_check"]) == (not r["resolved"])
        if r["controller"] == "ideal":  # no adaptive state: only IAE counts
            assert check["adaptive_change"] is None and r["resolved"]


def test_resolved_means_iae_and_estimates_within_tolerance():
    def check(iae, adaptive, success=True):
        return ResolutionCheck(0.005, success, "completed", iae, 0.0, adaptive, 0.0)

    assert check(IAE_TOLERANCE / 2, ADAPTIVE_TOLERANCE / 2).resolved
    assert check(IAE_TOLERANCE / 2, None).resolved
    assert not check(2 * IAE_TOLERANCE, 0.0).resolved
    assert not check(0.0, 2 * ADAPTIVE_TOLERANCE).resolved
    failed = ResolutionCheck(0.005, False, "state left", None, None, None, 0.0)
    assert not failed.resolved and "NOT resolved" in failed.describe()


def test_figures_are_real_pngs_that_are_not_blank(quick):
    out, _ = quick
    for name in [*FIGURES, "iafc_survival.png", "compare_ex1_pendulum.png"]:
        path = out / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert path.stat().st_size > 20_000, name
        image = matplotlib.image.imread(path)
        assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 300
        colours = np.unique(image.reshape(-1, image.shape[-1])[::7], axis=0)
        assert len(colours) > 20, f"{name} is (almost) one colour"


def test_saved_trajectories_match_the_table(quick):
    out, result = quick
    for row in result["rows"]:
        traj = Trajectory.load(out / row["file"])
        assert traj.meta["experiment"] == row["experiment"]
        assert traj.meta["controller"] == row["controller"]
        assert traj.meta["step"] == row["step"]
        assert traj.success == row["bounded"]
        assert traj.t[-1] == pytest.approx(row["t_reached"])


def test_choose_step_falls_back_to_a_smaller_step_when_the_printed_one_diverges():
    # Ex. 3 at the printed 0.01 s diverges near t = 1.5 s (the tanh term gets stiff).
    cfg = load_experiment("ex3_arm_tracking", QUICK)
    step, traj, tried = choose = choose_step(cfg, (0.01, 0.005, 0.002))
    assert tried[0].step == 0.01 and not tried[0].success
    assert 0.5 < tried[0].t_reached < QUICK_HORIZON
    assert "left" in tried[0].message
    assert step < 0.01 and tried[-1].step == step and tried[-1].success
    assert all(not a.success for a in tried[:-1])
    assert traj.success and traj.t[-1] == pytest.approx(QUICK_HORIZON)
    assert traj.meta["noise_period"] == 0.01 and traj.meta["step"] == step
    assert choose.bounded and choose.diverged_steps == [a.step for a in tried[:-1]]
    assert "0.01 s:" in choose.reason and "bounded" in choose.reason


def test_a_refined_step_keeps_the_papers_noise_sequence():
    cfg = load_experiment("ex2_tracking", ("simulation.duration=0.5",))
    coarse = dataclasses.replace(cfg.simulation, step=0.01, noise_period=0.01)
    fine = dataclasses.replace(coarse, step=0.005)
    a, _ = run_once(cfg, "afbc", coarse)
    b, _ = run_once(cfg, "afbc", fine)
    noise_a = a.y - a.x[:, 0]
    noise_b = (b.y - b.x[:, 0])[::2]
    np.testing.assert_allclose(noise_a, noise_b, rtol=0, atol=1e-12)  # (x + n) - x rounds
    assert np.std(noise_a) > 0.01  # variance 0.001


def test_run_once_is_the_simulator_run_directly_through_the_runner():
    # the runner adds nothing to the numbers: the same trajectory as calling simulate on
    # the config's plant, law and reference (bit for bit), with run_once's metadata
    cfg = load_experiment("ex2_tracking", ("simulation.duration=0.3",))
    settings = dataclasses.replace(cfg.simulation, step=0.005, noise_period=0.01)
    traj, attempt = run_once(cfg, "afbc", settings, meta={"purpose": "test"})
    direct = simulate(cfg.build_plant(), cfg.build_controller("afbc"), cfg.reference,
                      np.asarray(cfg.x0, dtype=float), settings)
    for name in ("t", "x", "y", "u", "adaptive"):
        np.testing.assert_array_equal(getattr(traj, name), getattr(direct, name), name)
    assert attempt.success and attempt.step == 0.005 and attempt.t_reached == 0.3
    assert traj.meta["backend"] == "analytic" and traj.meta["purpose"] == "test"
    assert traj.meta["noise_period"] == 0.01 and traj.meta["controller"] == "afbc"


def test_step_ladder_starts_at_the_printed_step():
    assert step_ladder(0.01, STEP_CANDIDATES) == [0.01, 0.005, 0.002, 0.001]
    assert step_ladder(0.005, STEP_CANDIDATES) == [0.005, 0.002, 0.001]
    assert step_ladder(0.02, (0.01,)) == [0.02, 0.01]


def test_iafc_survival_counts_agree_with_the_runs(quick):
    out, result = quick
    summary = json.loads((out / "iafc_survival.json").read_text())
    assert summary["adapted_parameters"] == {"afbc": 2, "iafc": 50}
    assert summary["seeds"] == list(range(QUICK_SEEDS))
    md = (out / "iafc_survival.md").read_text()
    for key, projection in (("without", False), ("with", True)):
        group = summary["groups"][key]
        runs = [r for r in summary["runs"] if r["projection"] is projection]
        assert group["runs"] == len(runs) == QUICK_SEEDS
        assert group["survived"] == sum(r["survived"] for r in runs)
        assert group["survived"] + group["diverged"] == group["runs"]
        assert group["iae"]["n"] == group["survived"]
        for r in runs:
            assert r["survived"] == (r["t_reached"] == pytest.approx(QUICK_HORIZON))
            assert r["survived"] == ("confirm" not in r)
        row = f"| {'yes' if projection else 'no'} | {group['runs']} | {group['survived']} |"
        assert row in md
    assert result["survival"]["groups"] == summary["groups"]


def test_manifest_records_configs_seeds_and_versions(quick):
    out, _ = quick
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["quick"] is True and manifest["overrides"] == list(QUICK)
    assert set(manifest["configs"]) == set(EXPERIMENTS)
    assert manifest["configs"]["ex2_tracking"]["simulation"]["duration"] == QUICK_HORIZON
    assert manifest["metadata"]["packages"]["numpy"] == np.__version__
    assert {"fuzzyctl", "mujoco", "matplotlib"} <= set(manifest["metadata"]["packages"])
    assert len(manifest["runs"]) == len(paper_runs())
    assert all(run["attempts"] for run in manifest["runs"])
    assert manifest["survival"]["seeds"] == list(range(QUICK_SEEDS))


def test_run_metadata_is_json_ready():
    meta = run_metadata()
    json.dumps(meta, allow_nan=False)
    assert meta["timestamp"].endswith("+00:00")
    assert meta["packages"]["numpy"] == np.__version__
    assert meta["git"]["revision"] is None or len(meta["git"]["revision"]) == 40


def test_plots_leave_no_pyplot_figures_and_check_columns(quick):
    out, _ = quick
    traj = Trajectory.load(out / "ex1_pendulum_afbc.npz")
    plot_paper_figure({"AFBC": traj}, title="t", adaptive_labels=[{3: "theta", 2: "psi"}])
    assert Gcf.get_num_fig_managers() == 0
    with pytest.raises(ValueError, match="adaptive column 9 outside 0..3"):
        plot_paper_figure({"AFBC": traj}, title="t", adaptive_labels=[{9: "nope"}])


def test_script_help():
    done = subprocess.run([sys.executable, str(ROOT / "experiments" / "paper_figures.py"),
                           "--help"], capture_output=True, text=True, check=True)
    assert "--quick" in done.stdout and "--out" in done.stdout


def test_the_paper_style_sum_is_on_the_printed_grid_whatever_step_is_used():
    # Ex. 3 diverges at the printed 0.01 s (t = 1.47 s), so 2 s end at 0.005 s; the sum of
    # |e_k| must still be over the printed 0.01 s grid (every second sample).
    cfg = load_experiment("ex3_arm_tracking", ("simulation.duration=2.0",))
    assert cfg.printed_step == 0.01 and cfg.simulation.step == 0.002
    choice = choose_step(cfg, controller="afbc")
    assert choice.step == 0.005
    row = table_row(RunResult(cfg, "afbc", choice, "x.npz"), transient=0.5)
    e = np.abs(choice.trajectory.error)
    assert row["iae_sum_grid"] == 0.01
    assert row["iae_sum"] == pytest.approx(float(np.sum(e[::2])), rel=1e-12)
