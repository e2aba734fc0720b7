"""`fuzzyctl tune` (fuzzyctl.studies.tuning): resumable, its tuned spec runs and carries the best
trial's design, infeasible trials are recorded, bad inputs are refused with the fix."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("optuna")

import fuzzyctl  # noqa: E402
from fuzzyctl.analysis.metrics import compute_metrics  # noqa: E402
from fuzzyctl.cli import main  # noqa: E402
from fuzzyctl.errors import ConfigError  # noqa: E402
from fuzzyctl.studies.tuning import RobustnessSet, tune, with_design  # noqa: E402

# A one-joint arm (gear 20, a DC motor) at 1 ms: 8 s is 8000 steps, a few ms a run compiled.
SPEC = "robots/geared_arm"
SHORT = ("simulation.duration=8", "simulation.noise_variance=0.0")


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> tuple[Path, object, object]:
    """Two trials, then one more in the same folder."""
    out = tmp_path_factory.mktemp("tune")
    first = tune(SPEC, out=out, trials=2, seed=1, overrides=SHORT)
    second = tune(SPEC, out=out, trials=1, seed=1, overrides=SHORT)
    return out, first, second


def test_a_second_call_continues_the_study(study) -> None:
    out, first, second = study
    assert (first.previous, len(first.trials)) == (0, 2)
    assert (second.previous, len(second.trials)) == (2, 3)
    assert [t["number"] for t in second.trials] == [0, 1, 2]
    manifest = json.loads((out / "manifest.json").read_text())
    assert (manifest["trials_before"], manifest["trials"]) == (2, 3)
    assert manifest["metadata"]["packages"]["optuna"]


def test_the_first_trial_is_the_derived_design(study) -> None:
    _, _, second = study
    derived = second.trials[0]
    assert derived["derived"]
    search = json.loads((study[0] / "trials.json").read_text())["search"]
    assert derived["params"] == {p["key"]: p["derived"] for p in search}
    assert {p["name"] for p in search} == {"k", "lam", "rate_psi", "rate_theta"}


def test_the_tuned_spec_loads_runs_and_carries_the_best_trial(study) -> None:
    out, _, second = study
    best = second.best
    assert best is not None and best["feasible"]
    assert best["iae"] == min(t["iae"] for t in second.trials if t["feasible"])
    path = second.spec_path
    assert path == out / "geared_arm_tuned.toml"
    text = path.read_text()
    assert text.startswith("# Tuned design of robots/geared_arm")
    config = fuzzyctl.load_experiment(path)
    assert config.name == "geared_arm_tuned"
    assert config.simulation.duration == 8.0  # the spec's horizon, not a run's
    steps = config.afbc.steps
    for key, value in best["params"].items():
        _, step, name = key.rsplit(".", 2)
        assert getattr(steps[int(step)], name) == pytest.approx(value, rel=1e-12), key
    metrics = compute_metrics(fuzzyctl.rollout(config, backend="mujoco"))
    assert metrics["success"], metrics["summary"]
    assert metrics["iae"] == pytest.approx(best["runs"]["nominal"]["iae"], rel=1e-9)
    for name in ("best.md", "trials.png", "trials.svg", "config.json", "trials.json"):
        assert (out / name).stat().st_size > 0, name
    assert f"tuned (trial {best['number']})" in (out / "best.md").read_text()


def test_any_trial_s_values_written_as_a_spec_are_its_design(study, tmp_path) -> None:
    from fuzzyctl.config.experiment import read_experiment_data
    from fuzzyctl.config.spec import design
    from fuzzyctl.studies.tuning_report import toml_text

    trial = study[2].trials[1]  # a sampled trial: its values are not the derived ones
    raw = read_experiment_data(SPEC)
    path = tmp_path / "spec.toml"
    path.write_text(toml_text(with_design(raw, design(raw), trial["params"])))
    steps = fuzzyctl.load_experiment(path).afbc.steps
    derived = fuzzyctl.load_experiment(SPEC).afbc.steps
    for key, value in trial["params"].items():
        _, step, name = key.rsplit(".", 2)
        assert getattr(steps[int(step)], name) == value != getattr(derived[int(step)], name)


def test_an_infeasible_trial_is_recorded_as_such(tmp_path) -> None:
    # a push of 50 rad/s throws the arm past its +-2 rad limits: the push run fails
    result = tune(SPEC, out=tmp_path, trials=1, overrides=SHORT,
                  robustness=RobustnessSet(push_speed=50.0))
    (trial,) = result.trials
    assert not trial["feasible"] and trial["failed_runs"] >= 1
    assert trial["runs"]["push"]["success"] is False
    assert trial["runs"]["push"]["summary"].startswith("failed")
    assert trial["runs"]["nominal"]["success"] is True
    assert result.best is None and result.spec_path is None
    assert not list(tmp_path.glob("*_tuned.toml"))
    recorded = json.loads((tmp_path / "trials.json").read_text())
    assert recorded["best"] is None and recorded["trials"][0]["feasible"] is False
    assert "No feasible trial" in (tmp_path / "best.md").read_text()


def test_another_setup_in_the_same_folder_is_refused(study) -> None:
    out = study[0]
    with pytest.raises(ConfigError, match="holds a study of another setup"):
        tune(SPEC, out=out, trials=1, overrides=("simulation.duration=9",))


def test_a_bad_spec_name_says_which_exist(tmp_path, capsys) -> None:
    with pytest.raises(ConfigError, match="unknown experiment 'robots/no_such_arm'"):
        tune("robots/no_such_arm", out=tmp_path, trials=1)
    with pytest.raises(ConfigError, match="needs a MuJoCo plant spec"):
        tune("ex2_tracking", out=tmp_path, trials=1)
    assert main(["tune", "robots/no_such_arm", "--out", str(tmp_path)]) == 2
    assert "unknown experiment" in capsys.readouterr().err
    assert not (tmp_path / "study.journal").exists()


def test_help_explains_the_command(capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["tune", "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for words in ("--trials N", "--quick", "payload -30 % and +30 %", "study.journal",
                  "_tuned.toml", 'pip install "fuzzyctl[tune]"'):
        assert words in text, words


def test_without_optuna_the_error_names_the_extra(tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna raises ImportError
    with pytest.raises(ConfigError, match=r'pip install "fuzzyctl\[tune\]"'):
        tune(SPEC, out=tmp_path, trials=1)


def test_actuated_joints_are_written_out_with_their_own_keys() -> None:
    from fuzzyctl.config.experiment import read_experiment_data
    from fuzzyctl.config.spec import design

    raw = read_experiment_data("robots/dmc_reacher")
    designed = design(raw)
    key = "mujoco.joints.1.afbc.steps.1.lam"
    tuned = with_design(raw, designed, {key: 0.123})
    assert "every_joint" not in tuned["mujoco"]
    joints = design(tuned)["mujoco"]["joints"]
    assert [j["name"] for j in joints] == [j["name"] for j in designed["mujoco"]["joints"]]
    assert joints[1]["afbc"]["steps"][1]["lam"] == 0.123
    assert joints[0]["afbc"] == designed["mujoco"]["joints"][0]["afbc"]


@pytest.mark.parametrize("robot", ["two_link_arm", "dmc_reacher", "jaco_arm"])
def test_a_shipped_tuned_spec_says_how_it_was_tuned_and_tracks(robot) -> None:
    """Each tuned key is what the file says and inside the search range around the source
    spec's design as derived today (a derivation that moved further asks for a retune), and
    the nominal run tracks."""
    from fuzzyctl.config.experiment import read_experiment_data
    from fuzzyctl.config.spec import design
    from fuzzyctl.studies.tuning import search_space

    name = f"robots/{robot}_tuned"
    text = fuzzyctl.experiments_dir().joinpath(f"{name}.toml").read_text()
    assert text.startswith(f"# Tuned design of robots/{robot}, written by `fuzzyctl")
    config = fuzzyctl.load_experiment(name)
    assert config.name == f"{robot}_tuned"
    written = read_experiment_data(name)["mujoco"]["joints"]
    space = search_space(design(read_experiment_data(f"robots/{robot}")))
    assert len(space) == 5 * len(config.mujoco.joints)
    for p in space:
        _, _, j, _, _, step, key = p.key.split(".")
        value = written[int(j)]["afbc"]["steps"][step][key]
        assert getattr(config.mujoco.joints[int(j)].afbc.steps[int(step)], key) == value
        assert p.low <= value <= p.high, (p.key, value, p.low, p.high)
    metrics = compute_metrics(fuzzyctl.rollout(config, backend="mujoco"))
    assert metrics["success"], metrics["summary"]


def test_reproduce_runs_the_tuned_specs_and_tables_them_beside_the_derived() -> None:
    from fuzzyctl.studies.reproduce import MUJOCO_RUNS
    from fuzzyctl.studies.tuning_report import SHIPPED, tuned_table

    names = [name for name, _ in MUJOCO_RUNS]
    for spec in SHIPPED:
        assert names.index(f"{spec}_tuned") > names.index(spec)
    runs = {"robots/two_link_arm": {"summary": "failed: x", "iae": 0.5,
                                    "saturation_fraction": 0.25, "chattering_hz": 3.0},
            "robots/two_link_arm_tuned": {"summary": "tracked", "iae": 0.125,
                                          "saturation_fraction": 0.0, "chattering_hz": 0.5}}
    text = tuned_table(runs)
    assert "| two_link_arm | derived | failed: x | 0.5 | 25.0 % | 3 |" in text
    assert "| two_link_arm | tuned | tracked | 0.125 | 0.0 % | 0.5 |" in text
    assert "jaco_arm" not in text  # a robot that did not run has no row
