"""The physics table (fuzzyctl.studies.physics): the variants as sweep runs, what MuJoCo did
during each run, and the table's files.

What fails here: a measure of the physics that disagrees with MuJoCo's own data observed
after every physics step (the callback engine's on_step, the table's former method), a
variant that does not reach its run (model changes, settings, the voltage limit), and a
table driver that stops at the first bad run or loses rows.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.plants.mujoco.plant import build_variant_model
from fuzzyctl.plants.mujoco.variants import parse_overrides
from fuzzyctl.runner import rollout_mujoco
from fuzzyctl.studies.physics import run_variant, write_physics_table
from fuzzyctl.studies.physics_variants import QUICK_HORIZON, VARIANTS, Variant, quick_variants

ROOT = Path(__file__).resolve().parent.parent


def _variant_of(name: str, robot: str = "cartpole") -> Variant:
    return next(v for v in VARIANTS if v.robot == robot and v.name == name)


def _observed(variant: Variant, controller: str, horizon: float) -> dict:
    """What MuJoCo's data says after every physics step, on the callback engine: the
    largest |actuator force|, the actuated joint's largest |q|, the steps with contacts
    (data.ncon > 0) and the time after the first of them."""
    cfg = variant.config(horizon=horizon)
    model = build_variant_model(cfg.mujoco, variant.overrides)
    act = model.actuator(cfg.mujoco.actuator).id
    adr = model.jnt_qposadr[model.actuator_trnid[act, 0]]
    seen = {"force": 0.0, "travel": 0.0, "steps": 0, "first": None}

    def observe(_model, data, _k):
        seen["force"] = max(seen["force"], abs(float(data.actuator_force[act])))
        seen["travel"] = max(seen["travel"], abs(float(data.qpos[adr])))
        if data.ncon > 0:
            seen["steps"] += 1
            seen["first"] = float(data.time) if seen["first"] is None else seen["first"]

    try:
        traj = rollout_mujoco(cfg, cfg.build_controller(controller), model=model,
                              on_step=observe, engine="callback")
    except DivergenceError as exc:
        traj = exc.trajectory
    return seen | {"t_end": float(traj.t[-1]), "max_control": float(np.max(np.abs(traj.u)))}


WEAK_CART = Variant("cartpole", "weak_cart", "cart force limited to -/+0.2 N",
                    parse_overrides({"actuators": [{"name": "cart_force",
                                                    "forcerange": [-0.2, 0.2]}]}))


@pytest.mark.parametrize(("variant", "controller"), [
    (_variant_of("end_stops_near"), "afbc"),  # contacts with the near stops
    (WEAK_CART, "ideal"),  # the force clamped; the pole falls: a partial run
])
def test_the_physics_measures_are_what_mujoco_reports_after_each_step(variant, controller):
    row = run_variant(variant, controller, horizon=QUICK_HORIZON)
    seen = _observed(variant, controller, QUICK_HORIZON)
    assert row["t_reached"] == seen["t_end"]
    assert row["max_control"] == seen["max_control"]
    assert row["max_actuator_force"] == seen["force"]
    assert row["max_actuated_travel"] == seen["travel"]
    assert row["contact_steps"] == seen["steps"] and row["contacts"] == (seen["steps"] > 0)
    if seen["first"] is None:
        assert row["first_contact"] is None
    else:
        assert row["first_contact"] == pytest.approx(seen["first"], rel=0, abs=1e-12)


def test_end_stops_produce_contacts_and_the_nominal_rail_none():
    stops = run_variant(_variant_of("end_stops_near"), "afbc", horizon=QUICK_HORIZON)
    assert stops["contacts"] is True and stops["contact_steps"] > 0
    assert 1.0 < stops["first_contact"] < QUICK_HORIZON  # the drifting cart meets x = -0.5
    nominal = run_variant(_variant_of("nominal"), "afbc", horizon=QUICK_HORIZON)
    assert nominal["contacts"] is False and nominal["contact_steps"] == 0
    # the cart (never controlled in Ex. 1) drifts past the near stops' faces without them
    assert nominal["actuated_joint"] == "cart_slide"
    assert nominal["max_actuated_travel"] > 0.5 - 0.03 - 0.2
    assert stops["max_actuated_travel"] < 0.5 - 0.03 - 0.2 + 0.01  # held by the stop
    assert nominal["limits"] is False  # the cart-pole has no joint ranges


def test_the_voltage_limit_reaches_the_motor():
    """The drive's 12 V limit is inside the motor model: the law still asks for more (u is
    not clipped) and the motor torque follows a clipped voltage instead, so the runs
    differ."""
    variant = _variant_of("voltage_limit", "arm")
    assert "mujoco.motor.voltage_limit=12.0" in variant.config_overrides()
    assert variant.config().mujoco.motor.voltage_limit == 12.0
    limited = run_variant(variant, "afbc", horizon=0.5)
    free = run_variant(_variant_of("nominal", "arm"), "afbc", horizon=0.5)
    assert free["max_control"] > 12.0 and limited["max_control"] > 12.0
    assert limited["iae"] != free["iae"]


def test_a_variant_as_config_overrides_is_the_variant():
    variant = _variant_of("end_stops_near")
    cfg = variant.config(horizon=1.5)
    assert cfg.mujoco.overrides == variant.overrides
    assert cfg.simulation.duration == 1.5
    noisy = _variant_of("sensor_noise").config()
    assert noisy.simulation.noise_variance == 1e-4 and noisy.mujoco.overrides == parse_overrides({})


def test_every_shipped_variant_compiles_and_names_are_unique():
    keys = [(v.robot, v.name) for v in VARIANTS]
    assert len(keys) == len(set(keys))
    for variant in VARIANTS:
        cfg = variant.config()
        build_variant_model(cfg.mujoco, variant.overrides)
    assert {v.robot for v in quick_variants()} == {"cartpole", "arm"}


# --------------------------------------------------------------------------- the table


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> tuple[Path, dict, list[Variant]]:
    out = tmp_path_factory.mktemp("physics")
    broken = Variant("cartpole", "broken", "a joint that does not exist",
                     parse_overrides({"joints": [{"name": "no_such_joint", "damping": 1.0}]}))
    variants = [*quick_variants(), WEAK_CART, broken]
    return out, write_physics_table(out, quick=True, progress=False, variants=variants), variants


def test_the_table_has_one_row_per_variant_and_available_controller(table):
    _, result, variants = table
    expected = [(v.name, c) for v in variants for c in ("afbc", "iafc", "ideal")
                if not (v.robot == "arm" and c == "iafc")]
    assert [(r["variant"], r["controller"]) for r in result["rows"]] == expected
    assert result["executor"]["kind"] == "thread-pool"  # the sweep's default executor


def test_failing_and_diverging_runs_are_recorded_and_the_others_complete(table):
    _, result, _ = table
    rows = result["rows"]
    broken = [r for r in rows if r["variant"] == "broken"]
    assert [r["status"] for r in broken] == ["failed"] * 3
    assert all("ModelError" in r["error"] and "no_such_joint" in r["error"] for r in broken)
    weak = [r for r in rows if r["variant"] == "weak_cart"]
    assert all(r["status"] == "diverged" and r["bounded"] is False for r in weak)
    assert all(0 < r["t_diverged"] < QUICK_HORIZON and r["iae"] > 0 for r in weak)
    others = [r for r in rows if r["variant"] not in ("broken", "weak_cart")]
    assert all(r["status"] == "bounded" and r["iae"] > 0 for r in others)
    assert all(r["horizon"] == QUICK_HORIZON for r in others)


def test_a_table_row_is_the_run_alone(table):
    _, result, _ = table
    (pooled,) = [r for r in result["rows"] if r["variant"] == "end_stops_near"
                 and r["controller"] == "iafc"]
    alone = run_variant(_variant_of("end_stops_near"), "iafc", horizon=QUICK_HORIZON)
    assert {k: v for k, v in pooled.items() if k != "wall_time"} == {
        k: v for k, v in alone.items() if k != "wall_time"}


def test_the_files_are_written_and_agree(table):
    out, result, _ = table
    names = {"physics_table.md", "physics_table.csv", "physics_table.json",
             "physics_table.png", "manifest.json"}
    assert names <= {p.name for p in out.iterdir()}
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "temporary left"
    rows = result["rows"]
    with open(out / "physics_table.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == len(rows)
    assert json.loads((out / "physics_table.json").read_text())["rows"] == rows
    markdown = (out / "physics_table.md").read_text()
    assert markdown.count("\n| cartpole |") + markdown.count("\n| arm |") == len(rows)
    assert "ideal backstepping controller keeps the NOMINAL analytic model" in markdown
    assert "failed: ModelError" in markdown and "no: diverged at t =" in markdown
    assert "yes (from t =" in markdown  # the end stops' contacts
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["quick"] is True and "packages" in manifest["metadata"]
    assert {v["name"] for v in manifest["variants"]} >= {"nominal", "weak_cart", "broken"}
    assert all(r["seed"] == 0 for r in manifest["runs"] if r["status"] != "failed")
    assert (out / "physics_table.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_unknown_controllers_are_refused_before_anything_runs(tmp_path):
    with pytest.raises(ConfigError, match="unknown controller 'pid'"):
        write_physics_table(tmp_path, controllers=("afbc", "pid"))
    assert not list(tmp_path.iterdir())


def test_the_script_has_a_help():
    done = subprocess.run([sys.executable, str(ROOT / "experiments" / "physics_variants.py"),
                           "--help"], capture_output=True, text=True, check=True)
    assert "--quick" in done.stdout and "--out" in done.stdout and "--pool" in done.stdout
