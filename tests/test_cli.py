"""The fuzzyctl command line, end to end in a temporary folder."""

import json
import subprocess
import sys

import numpy as np
import pytest

from fuzzyctl.cli import main
from fuzzyctl.sim.trajectory import Trajectory


def test_help_explains_every_subcommand(capsys):
    for argv in (["--help"], ["run", "--help"], ["reproduce", "--help"], ["render", "--help"],
                 ["list", "--help"], ["sweep", "--help"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 0
    out = capsys.readouterr().out
    assert "--backend" in out and "--set KEY=VALUE" in out and "Figs. 3-8" in out


def test_list_names_experiments_models_and_controllers(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("ex1_pendulum", "ex3_arm_tracking", "cartpole", "one_link_arm", "iafc",
                 "robots/geared_arm", "ex1_pole_mujoco"):
        assert name in out


def test_version_is_the_packages(capsys):
    import fuzzyctl

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"fuzzyctl {fuzzyctl.__version__}"


def test_run_writes_a_complete_results_folder(tmp_path, capsys):
    # 4 s: long enough to judge (from 0.5 s over half the reference's period, pi s)
    code = main(["run", "ex1_pendulum", "--duration", "4.0", "--seed", "4", "--set",
                 "afbc.steps.1.k=5.0", "--out", str(tmp_path)])
    assert code == 0
    (run_dir,) = (tmp_path / "ex1_pendulum").iterdir()
    names = {p.name for p in run_dir.iterdir()}
    assert {"config.json", "manifest.json", "trajectory.npz", "metrics.json",
            "response.png"} <= names
    assert "INCOMPLETE" not in names  # marked while it was written, unmarked last
    config = json.loads((run_dir / "config.json").read_text())
    assert config["afbc"]["steps"][1]["k"] == 5.0 and config["simulation"]["seed"] == 4
    assert config["simulation"]["duration"] == 4.0
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["seed"] == 4 and manifest["metadata"]["packages"]["mujoco"] == "4.0.1"
    traj = Trajectory.load(run_dir / "trajectory.npz")
    assert traj.success and traj.t[-1] == pytest.approx(4.0)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    e = np.abs(traj.error)
    assert metrics["iae"] == pytest.approx(float(np.sum((e[1:] + e[:-1]) / 2 * 0.01)))
    assert str(run_dir) in capsys.readouterr().out


def test_a_second_run_never_overwrites_the_first(tmp_path):
    for _ in range(2):
        assert main(["run", "ex1_pendulum", "--duration", "4", "--out", str(tmp_path)]) == 0
    runs = sorted((tmp_path / "ex1_pendulum").iterdir())
    assert len(runs) == 2 and runs[0].name != runs[1].name
    assert not list(tmp_path.rglob("*.tmp"))


def test_a_diverging_run_exits_nonzero_and_keeps_the_partial_trajectory(tmp_path, capsys):
    code = main(["run", "ex1_pendulum", "--controller", "iafc", "--set", "iafc.seed=5",
                 "--duration", "5", "--out", str(tmp_path)])
    assert code == 1
    (run_dir,) = (tmp_path / "ex1_pendulum").iterdir()
    traj = Trajectory.load(run_dir / "trajectory.npz")
    assert not traj.success and 0 < traj.t[-1] < 5
    assert json.loads((run_dir / "metrics.json").read_text())["success"] is False
    assert "ex1_pendulum: failed: stopped_early at t = " in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "ex1_pendulum", "--set", "afbc.steps.1.kk=2"],
         r"unknown key afbc\.steps\[1\]\.kk; allowed keys here: .*coupling"),
        (["run", "nope"], r"unknown experiment 'nope'.*available: ex1_pendulum"),
        (["run", "ex2_tracking", "--backend", "mujoco"], r"has no \[mujoco\] table"),
    ],
)
def test_bad_input_exits_nonzero_with_a_message_naming_it(tmp_path, capsys, argv, message):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert not list(tmp_path.rglob("*.json"))  # refused before any results folder
    err = capsys.readouterr().err
    assert "fuzzyctl: error:" in err
    import re

    assert re.search(message, err), err


def test_console_script_is_installed():
    done = subprocess.run([sys.executable, "-m", "fuzzyctl.cli", "--help"],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0 and "reproduce" in done.stdout


def test_reproduce_quick_makes_every_promised_artefact(tmp_path, capsys):
    """The README's main job, shortened (3 s horizons): figures, tables, videos, summary."""
    assert main(["reproduce", "--quick", "--out", str(tmp_path)]) == 0
    paper = tmp_path / "paper"
    for k in range(3, 9):
        assert (paper / f"fig{k}.png").stat().st_size > 10_000
    for name in ("iae_table.md", "iae_table.csv", "iafc_survival.md", "manifest.json"):
        assert (paper / name).exists()
    assert (tmp_path / "physics" / "physics_table.md").exists()
    for name in ("pushes.md", "pushes.csv", "pushes.json", "pushes.png",
                 "pole_afbc_largest_push.mp4"):
        assert (tmp_path / "pushes" / name).stat().st_size > 100, name
    for name in ("baselines.md", "baselines.json", "baselines.png"):  # multi-joint study
        assert (tmp_path / "multijoint" / name).exists()
    for experiment in ("ex1_pendulum", "ex3_arm_tracking", "dmc_cartpole", "dmc_pendulum",
                       "geared_arm", "two_link_arm", "dmc_reacher", "jaco_arm"):
        videos = list((tmp_path / experiment).glob("*/video.mp4"))
        assert videos and all(v.stat().st_size > 10_000 for v in videos), experiment
    summary = (tmp_path / "summary.md").read_text()
    assert "Total wall time" in summary and "mujoco ex1_pendulum afbc" in summary
    assert "results under" in capsys.readouterr().out


def test_reproduce_keeps_the_previous_summaries(tmp_path):
    from fuzzyctl.studies.reproduce import keep_previous

    (tmp_path / "paper").mkdir()
    (tmp_path / "paper" / "fig3.png").write_bytes(b"old")
    (tmp_path / "summary.md").write_text("old")
    kept = keep_previous(tmp_path, ("paper", "physics", "summary.md"))
    assert (kept / "paper" / "fig3.png").read_bytes() == b"old"
    assert (kept / "summary.md").read_text() == "old"
    assert not (tmp_path / "paper").exists() and kept.parent == tmp_path / "previous"
    assert keep_previous(tmp_path, ("paper",)) is None  # nothing left to keep


def test_a_run_that_breaks_midway_is_one_line_and_its_folder_stays_marked(
        tmp_path, capsys, monkeypatch):
    """A bug after the folder exists: exit 70, one line, the folder marked INCOMPLETE with
    the reason, and render refuses it."""
    import fuzzyctl.runner as runner
    from fuzzyctl.errors import ResultsError
    from fuzzyctl.outputs.results import require_complete

    def broken_rollout(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(runner, "rollout", broken_rollout)
    assert main(["run", "ex1_pendulum", "--duration", "0.1", "--out", str(tmp_path)]) == 70
    err = capsys.readouterr().err
    assert err == ("fuzzyctl: internal error: RuntimeError: boom (a bug in fuzzyctl; rerun "
                   "with --debug and report the traceback)\n")
    (run_dir,) = (tmp_path / "ex1_pendulum").iterdir()
    marker = (run_dir / "INCOMPLETE").read_text()
    assert marker.startswith("this run did not finish: stopped at ")
    assert "RuntimeError: boom" in marker
    with pytest.raises(ResultsError, match="is incomplete"):
        require_complete(run_dir)


def test_a_completed_run_that_did_not_track_is_no_success(tmp_path, capsys, monkeypatch):
    """The verdict, not "completed", decides metrics.json's and the manifest's success, the
    printed line and the exit status."""
    import fuzzyctl.analysis.metrics

    real = fuzzyctl.analysis.metrics.verdict

    def did_not_track(traj, *args, **kwargs):
        return real(traj, *args, **kwargs) | {
            "success": False, "status": "failed",
            "summary": "failed: on_limit at t = 0.500 s", "warnings": ["a warning"]}

    monkeypatch.setattr(fuzzyctl.analysis.metrics, "verdict", did_not_track)
    assert main(["run", "ex2_regulation", "--duration", "1", "--out", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "ex2_regulation: failed: on_limit at t = 0.500 s (completed)" in out
    assert "  warning: a warning" in out
    (run_dir,) = (tmp_path / "ex2_regulation").iterdir()
    assert Trajectory.load(run_dir / "trajectory.npz").success  # it did complete
    for name in ("metrics.json", "manifest.json"):
        data = json.loads((run_dir / name).read_text())
        assert data["success"] is False and data["summary"].startswith("failed: on_limit")


def test_seed_sets_the_noise_and_the_iafc_initial_parameters():
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import with_cli_settings

    cfg = with_cli_settings(load_experiment("ex1_pendulum"), seed=3)
    assert cfg.simulation.seed == 3 and cfg.iafc.seed == 3
    law0 = load_experiment("ex1_pendulum").build_controller("iafc")
    assert not np.array_equal(cfg.build_controller("iafc").initial_adaptive_state(),
                              law0.initial_adaptive_state())


def test_list_shows_robots_sweeps_and_how_to_name_your_own_law(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "robots (plant specs in experiments/robots/" in out
    assert "sweeps (`fuzzyctl sweep NAME --out DIR`):" in out and "ex1_gains" in out
    assert "or a law of your own: --controller package.module:factory" in out


def test_python_dash_m_is_the_command():
    import subprocess
    import sys

    import fuzzyctl

    done = subprocess.run([sys.executable, "-m", "fuzzyctl", "--version"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == f"fuzzyctl {fuzzyctl.__version__}"


def test_verbose_and_quiet(tmp_path, capsys):
    args = ["run", "ex1_pendulum", "--duration", "4", "--out", str(tmp_path)]
    assert main([*args, "-v"]) == 0  # after the subcommand, as --debug
    out = capsys.readouterr()
    assert "  engine: compiled (the compiled loop; the law its compiled kernel)" in out.out
    assert "  controller: afbc (AdaptiveFuzzyBackstepping), backend: analytic" in out.out
    assert "wrote " in out.out and "metrics.json" in out.out
    assert main(["-q", *args]) == 0
    out = capsys.readouterr()
    assert out.out.splitlines() == ["ex1_pendulum: tracked (completed)"] and out.err == ""
    with pytest.raises(SystemExit) as info:
        main(["-q", "-v", *args])
    assert info.value.code == 2  # one or the other


def test_a_run_too_short_to_judge_says_so_and_exits_1_and_transient_moves_the_window(
        tmp_path, capsys):
    assert main(["run", "ex1_pendulum", "--duration", "2", "--out", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "ex1_pendulum: not judged: the run ends at t = 2 s" in out
    assert "until t = 3.642 s" in out  # 0.5 s transient (4 / k_1) + pi s (half a period)
    code = main(["run", "ex1_pendulum", "--duration", "4", "--transient", "0.8", "--out",
                 str(tmp_path / "t")])
    assert code == 0
    (run_dir,) = (tmp_path / "t" / "ex1_pendulum").iterdir()
    assert json.loads((run_dir / "config.json").read_text())["verdict"]["transient"] == 0.8
    assert json.loads((run_dir / "metrics.json").read_text())["judged_from"] == 0.8
