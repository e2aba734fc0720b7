"""What the paper never tested: its controllers on real physics (issue 3, item 5).

Each (variant, controller) pair of :mod:`fuzzyctl.studies.physics_variants` is one sweep
run (:func:`fuzzyctl.sweep.execute.execute`: the sweep's executor, by default threads of this
process, on the default (compiled) MuJoCo engine through :func:`fuzzyctl.runner.rollout`)
and becomes one row: bounded or not (and when it diverged), IAE, max |e| after the
transient, max |u|, the largest force the actuator really applied, how far the actuated
joint travelled, and whether any contact or joint limit was active. The physics are read
from the trajectory's per-step records (``contacts``, ``limits``, ``actuator_force``,
``qpos``) in the worker (:func:`physics_measures`).

Controllers: the paper's AFBC, Wang's IAFC (Ex. 1 only: it is for second-order plants, the
arm with its motor is third order) and the ideal backstepping controller. The ideal one
keeps the NOMINAL analytic model: it is ideal for the nominal plant and cannot represent
friction or contacts, so every variant is a model error for it.

    from fuzzyctl.studies.physics import write_physics_table
    write_physics_table("results/physics", quick=False)

writes ``physics_table.md``, ``.csv``, ``.json``, ``physics_table.png`` (heat map of IAE)
and ``manifest.json`` (configs, overrides, seeds, run metadata), each atomically. A run
that raises (a bad variant, a MuJoCo error) is recorded as ``failed`` with its error and
the others go on; a run that leaves its bounds is ``diverged`` with its partial metrics.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.analysis.metrics import TRANSIENT
from fuzzyctl.config.experiment import ExperimentConfig, build_config
from fuzzyctl.config.spec import designed_data
from fuzzyctl.core.data import to_data
from fuzzyctl.core.io import write_json, write_text
from fuzzyctl.core.progress import progress_bar
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws import CONTROLLERS
from fuzzyctl.outputs.export import write_csv
from fuzzyctl.outputs.provenance import run_metadata
from fuzzyctl.outputs.tables import csv_text, fmt, md_head, md_row
from fuzzyctl.plants.mujoco.models import actuator_id
from fuzzyctl.runner import cached_model
from fuzzyctl.sim.trajectory import Trajectory
from fuzzyctl.studies.physics_variants import (
    QUICK_HORIZON,
    ROBOTS,
    VARIANTS,
    Variant,
    quick_variants,
)
from fuzzyctl.sweep.execute import execute, execute_run

__all__ = ["CONTROLLER_NAMES", "QUICK_HORIZON", "VARIANTS", "Variant", "format_physics_table",
           "physics_measures", "physics_payload", "physics_row", "plot_physics_table",
           "quick_variants", "run_physics", "run_variant", "write_physics_table"]

CONTROLLER_NAMES = {"afbc": "AFBC (paper)", "iafc": "IAFC (Wang)", "ideal": "ideal (nominal)"}


# --------------------------------------------------------------------------- one run


def physics_measures(config: ExperimentConfig, traj: Trajectory) -> dict[str, Any]:
    """What MuJoCo did during a run, from the trajectory's per-step records: the largest
    |force| the controlled actuator applied, how far the joint it drives travelled, and
    the steps with contacts (``data.ncon > 0``) and active joint limits.

    Step k runs from t_k to t_{k+1}; the steps taken are those of samples 0..N-2 (the
    last sample starts no step: the horizon, or the step that diverged). Travel is
    |q| of the actuated joint after each step, contact and limit times are the ends of
    the first steps that had one. Also the run's horizon, noise and seed (a sweep run
    builds its config in the worker).
    """
    model = cached_model(config)
    act = actuator_id(model, config.mujoco.actuator)
    joint_name = qpos = None  # the joint the actuator drives, when it drives one
    if mujoco.mjtTrn(int(model.actuator_trntype[act])) in (
            mujoco.mjtTrn.mjTRN_JOINT, mujoco.mjtTrn.mjTRN_JOINTINPARENT):
        joint = int(model.actuator_trnid[act, 0])
        qpos = int(model.jnt_qposadr[joint])
        joint_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    taken = max(len(traj.t) - 1, 0)
    force = np.abs(np.asarray(traj.actuator_force[:taken], dtype=float))
    travel = np.abs(np.asarray(traj.qpos[1:taken + 1, qpos])) if qpos is not None else None
    out: dict[str, Any] = {
        "message": traj.message, "horizon": config.simulation.duration,
        "noise_variance": config.simulation.noise_variance, "seed": config.simulation.seed,
        "max_actuator_force": float(force.max()) if force.size else 0.0,
        "actuated_joint": joint_name,
        "max_actuated_travel": (float(travel.max()) if travel.size else 0.0)
        if travel is not None else None,
    }
    for key, counts in (("contact", traj.contacts), ("limit", traj.limits)):
        active = np.flatnonzero(np.asarray(counts[:taken]) > 0)
        out[f"{key}s"] = bool(active.size)
        out[f"{key}_steps"] = int(active.size)
        out[f"first_{key}"] = float(traj.t[active[0] + 1]) if active.size else None
    return out


#: The run function of the physics table's sweep runs (plain, picklable for processes).
run_physics = functools.partial(execute_run, measure=physics_measures)


def _transient(duration: float) -> float:
    """max |e| is taken for t >= TRANSIENT; a run shorter than that uses half its horizon."""
    return TRANSIENT if duration > TRANSIENT else duration / 2


def physics_payload(variant: Variant, controller: str, *, horizon: float | None = None,
                    data: Mapping | None = None) -> dict:
    """The sweep run (:func:`fuzzyctl.sweep.execute.execute_run`'s plain data) of one (variant,
    controller) pair: the experiment file's data, the variant as overrides, the default
    engine; the sum of |e_k| on the printed step's grid. ``data``: the experiment file's
    content (read when None). A variant whose config does not build still gets its run:
    it fails there, building the same config, and is recorded."""
    data = designed_data(variant.experiment) if data is None else data
    overrides = variant.config_overrides(horizon=horizon)
    try:
        config = build_config(data, overrides)
        transient, grid = _transient(config.simulation.duration), config.printed_step
    except Exception:  # noqa: BLE001  (the run raises it again, and is recorded)
        transient, grid = TRANSIENT, 0.01
    return {
        "id": _job_id(variant, controller),
        "experiment_data": data, "backend": "mujoco", "engine": None,
        "controller": controller, "overrides": list(overrides), "transient": transient,
        "sample_period": grid,
    }


def _base_row(variant: Variant, controller: str, horizon: float | None) -> dict[str, Any]:
    """A row with everything a run has not measured yet: a failed run, until it runs."""
    return {
        "robot": variant.robot, "experiment": variant.experiment, "variant": variant.name,
        "changed": variant.changed, "overrides": variant.overrides.summary(),
        "settings": list(variant.settings), "voltage_limit": variant.voltage_limit,
        "controller": controller, "model_used_by_law": (
            "nominal analytic model" if controller == "ideal" else "none (model-free)"),
        "status": "failed", "bounded": None, "tracked": None, "verdict": None,
        "t_diverged": None, "message": "",
        "error": None, "horizon": horizon, "t_reached": None, "iae": None, "iae_sum": None,
        "max_error_after_transient": None, "transient": None, "max_control": None,
        "max_actuator_force": None, "actuated_joint": None, "max_actuated_travel": None,
        "contacts": None, "contact_steps": None, "first_contact": None,
        "limits": None, "limit_steps": None, "first_limit": None,
        "noise_variance": None, "seed": None, "wall_time": 0.0,
    }


def physics_row(variant: Variant, controller: str, horizon: float | None,
                record: Mapping[str, Any]) -> dict:
    """The table row (JSON-ready) of one run's sweep record: ``status`` is ``"bounded"``,
    ``"diverged"`` (metrics of the partial run; ``t_diverged`` is the time of its last
    recorded sample, the step before the state left its bounds) or ``"failed"``
    (``error`` says why)."""
    row = _base_row(variant, controller, horizon)
    row["wall_time"] = record.get("wall_time_s") or 0.0
    if record["status"] == "failed":
        row["error"] = row["message"] = record["error"]
        return row
    metrics, bounded = record["metrics"], record["status"] in ("ok", "untracked")
    row.update(record["measures"])
    row.update({
        "status": "bounded" if bounded else "diverged", "bounded": bounded,
        "tracked": record["status"] == "ok", "verdict": metrics.get("summary"),
        "t_diverged": None if bounded else metrics["t_end"], "t_reached": metrics["t_end"],
        "iae": metrics["iae"], "iae_sum": metrics["iae_sum"],
        "max_error_after_transient": metrics["max_error_after_transient"],
        "transient": metrics["transient"], "max_control": metrics["max_control"],
    })
    return row


def run_variant(variant: Variant, controller: str, *, horizon: float | None = None) -> dict:
    """One (variant, controller) pair run here, as the table runs it; its row. Never
    raises for a failing run."""
    record = run_physics(physics_payload(variant, controller, horizon=horizon))
    return physics_row(variant, controller, horizon, record)


# --------------------------------------------------------------------------- output


def _status(row: Mapping) -> str:
    if row["status"] == "bounded":
        return "yes" if row.get("tracked", True) else f"yes, but {row.get('verdict')}"
    if row["status"] == "diverged":
        return f"no: diverged at t = {row['t_diverged']:.2f} s"
    return f"failed: {row['error']}"


def _events(row: Mapping, key: str) -> str:
    """The contacts or joint-limit cell: no, or yes from when and for how many steps."""
    if row[f"{key}s"] is None:
        return "—"
    if not row[f"{key}s"]:
        return "no"
    return f"yes (from t = {row[f'first_{key}']:.2f} s, {row[f'{key}_steps']} steps)"


def format_physics_table(rows: Sequence[Mapping], *, quick: bool = False) -> str:
    """The table as GitHub markdown, with the notes that say how to read it."""
    transient = next((r["transient"] for r in rows if r["transient"] is not None), TRANSIENT)
    head = ["robot", "variant", "what changed", "controller", "bounded", "horizon (s)",
            r"IAE $\int\|e\|dt$", rf"max $\|e\|$, t ≥ {transient:g} s", r"max $\|u\|$ (law)",
            r"max $\|$actuator force$\|$", r"max $\|q\|$ actuated joint", "contacts",
            "joint limits"]
    lines = md_head(head)
    previous = None
    for r in rows:
        first = (r["robot"], r["variant"]) != previous  # "what changed" once per variant
        previous = (r["robot"], r["variant"])
        cells = [r["robot"], r["variant"], r["changed"] if first else "″", CONTROLLER_NAMES.get(
            r["controller"], r["controller"]), _status(r), fmt(r["horizon"]), fmt(r["iae"]),
            fmt(r["max_error_after_transient"]), fmt(r["max_control"]),
            fmt(r["max_actuator_force"]), fmt(r["max_actuated_travel"]), _events(r, "contact"),
            _events(r, "limit")]
        lines.append(md_row(cells))
    notes = [
        "",
        "How to read it:",
        "",
        "* cartpole = Ex. 1 (x_1 = pole angle, rad; u = cart force, N; h = 0.01 s, RK4); "
        "arm = Ex. 3 (x_1 = joint angle, rad; u = armature voltage, V, through the Python DC "
        "motor; actuator force = joint torque, N m; h = 0.001 s, RK4).",
        "* The ideal backstepping controller keeps the NOMINAL analytic model (it is ideal "
        "for the nominal plant; the analytic plants cannot represent friction, damping "
        "changes or contacts), so each variant is an unmodelled change for it. AFBC and IAFC "
        "use no plant model. IAFC exists for Ex. 1 only (second-order plants).",
        "* bounded: the run completed its horizon inside the experiment's state bounds "
        "(Ex. 1: |x_1| <= pi/2, |x_2| <= 100; Ex. 3: |x_i| <= 1000) with a finite control; "
        "IAE and max |u| of a diverged run are those of its partial run up to divergence.",
        "* max |u| is the law's output (before any actuator limit, the voltage limit "
        "included). max |actuator force| is MuJoCo's data.actuator_force in each "
        "physics step: the force the cart or the joint really received.",
        "* max |q| actuated joint: the position of the joint the actuator drives, after each "
        "step: for the cart-pole the cart (cart_slide, m), which Ex. 1's laws never "
        "control and which drifts tens of metres in 20 s on the shipped 50 m rail (hence the "
        "end-stop variants); for the arm the shoulder (rad), i.e. x_1. Not part of x and not "
        "bounded.",
        "* contacts: data.ncon > 0 in some physics step; joint limits: an active joint-limit "
        "constraint in some step (each with the end time of the first such step and the "
        "number of such steps).",
        "* Limits: force_limit uses the cart actuator's forcerange and torque_limit the arm "
        "actuator's ctrlrange (the motor state x_3 the law sees is kept within it, so it is "
        "what MuJoCo applies). voltage_limit is the drive's (mujoco.motor.voltage_limit): "
        "the motor's armature voltage saturates inside the motor model.",
        "* Every run is a sweep run on the compiled MuJoCo engine (the same numbers as the "
        "control-callback engine).",
        "* Noise: seeded (simulation.seed), added to the measured x_1 the law sees; the "
        "IAE uses the true x_1.",
    ]
    if quick:
        notes += ["", f"QUICK run: {QUICK_HORIZON:g} s horizons and a subset of the "
                  "variants: a smoke test, not the results."]
    return "\n".join(lines + notes) + "\n"


_CSV_FIELDS = ("robot", "experiment", "variant", "changed", "overrides", "controller",
               "status", "bounded", "tracked", "verdict", "t_diverged", "horizon", "t_reached",
               "iae", "iae_sum",
               "max_error_after_transient", "transient", "max_control", "max_actuator_force",
               "actuated_joint", "max_actuated_travel",
               "contacts", "contact_steps", "first_contact", "limits", "limit_steps",
               "first_limit", "noise_variance", "seed",
               "voltage_limit", "model_used_by_law", "wall_time", "error", "message")


def plot_physics_table(rows: Sequence[Mapping], *, title: str):
    """Heat map of log10 IAE per variant (rows) and controller (columns), one panel per
    robot, one colour scale for all. Only runs that completed their horizon are coloured;
    a diverged run's cell says "diverged at t = ..." on light red (its partial-run IAE
    would look good), a failed one is grey, and a completed run that did not track is
    framed in orange dashes and says why."""
    from matplotlib import colormaps
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    from fuzzyctl.outputs.plots import new_figure

    robots = [r for r in ROBOTS if any(row["robot"] == r for row in rows)]
    variants = {r: list(dict.fromkeys(row["variant"] for row in rows if row["robot"] == r))
                for r in robots}
    controllers = {r: [c for c in CONTROLLERS if any(
        row["robot"] == r and row["controller"] == c for row in rows)] for r in robots}
    iae = [row["iae"] for row in rows
           if row["status"] == "bounded" and row["iae"] is not None and row["iae"] > 0]
    low, high = (math.log10(min(iae)), math.log10(max(iae))) if iae else (-2.0, 0.0)
    if high - low < 1e-6:
        low, high = low - 0.5, high + 0.5
    norm, cmap = Normalize(low, high), colormaps["viridis"]
    tallest = max((len(v) for v in variants.values()), default=1)
    fig, axes = new_figure(1, max(len(robots), 1), width=5.6, row_height=0.42 * tallest + 1.2,
                           sharex=False)
    image = None
    for ax, robot in zip(axes[0], robots, strict=False):
        names, ctrls = variants[robot], controllers[robot]
        grid = np.full((len(names), len(ctrls)), np.nan)
        for row in rows:
            if row["robot"] != robot:
                continue
            i, j = names.index(row["variant"]), ctrls.index(row["controller"])
            completed = row["status"] == "bounded"
            if completed and row["iae"] is not None and row["iae"] > 0:
                grid[i, j] = math.log10(row["iae"])
            if row["status"] == "failed":
                text = "failed"
            elif row["status"] == "diverged":
                text = f"diverged\nat t = {row['t_diverged']:.1f} s"
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1.0, 1.0, facecolor="#f6c9c4",
                                       edgecolor="tab:red", linewidth=1.5, zorder=0.5))
            else:
                text = fmt(row["iae"], 3)
                if not row.get("tracked", True):
                    text += "\nnot tracked"
                    ax.add_patch(Rectangle((j - 0.45, i - 0.45), 0.9, 0.9, fill=False,
                                           linestyle="--", edgecolor="tab:orange",
                                           linewidth=1.5, zorder=3))
            value = grid[i, j]
            dark = np.isfinite(value) and norm(value) < 0.55
            ax.text(j, i, text, ha="center", va="center", fontsize=7,
                    color="white" if dark else "black", zorder=4,
                    fontweight="bold" if row["status"] != "bounded" else "normal")
        image = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap.with_extremes(bad="0.85"),
                          norm=norm, aspect="auto", zorder=0)
        ax.set_xticks(range(len(ctrls)), [CONTROLLER_NAMES.get(c, c) for c in ctrls],
                      fontsize=8)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.set_title(f"{robot} ({ROBOTS[robot]})", fontsize=10)
    if image is not None:
        fig.colorbar(image, ax=list(axes[0]), label=r"log$_{10}$ IAE (rad s), completed runs",
                     shrink=0.8)
    fig.suptitle(title, fontsize=11)
    fig.supxlabel("light red: diverged at time t (not coloured by its partial IAE); orange "
                  "dashes: completed but did not track; grey: failed run", fontsize=8)
    return fig


# --------------------------------------------------------------------------- driver


def write_physics_table(
    out_dir: str | Path,
    *,
    quick: bool = False,
    progress: bool = True,
    controllers: Sequence[str] = CONTROLLERS,
    variants: Sequence[Variant] | None = None,
    workers: int | None = None,
    pool: str = "threads",
) -> dict:
    """Run every (variant, controller) pair on MuJoCo, as sweep runs, and write the table,
    figure and manifest into ``out_dir``.

    Args:
        out_dir: output folder (created; files replaced atomically).
        quick: :data:`QUICK_HORIZON` s horizons and, unless ``variants`` is given, only the
            variants marked ``quick``: a smoke test.
        progress: a progress bar over runs (on a terminal only).
        controllers: which controllers; each runs on the variants whose experiment has it
            (IAFC: Ex. 1 only).
        variants: the variants to run (default :data:`VARIANTS`).
        workers, pool: the sweep executor's (:func:`fuzzyctl.sweep.execute.execute`): default
            threads on every CPU this process may use; 0 runs in this thread.

    Returns:
        ``{"rows": [...], "files": [...], "out_dir": ..., "elapsed_s": ...,
        "executor": ...}``.

    Raises:
        ConfigError: an unknown controller or pool, or ``workers`` < 0.
    """
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise ConfigError(f"unknown controller {unknown[0]!r}; available: "
                          f"{', '.join(CONTROLLERS)}")
    if workers is not None and workers < 0:
        raise ConfigError(f"workers must be >= 0, got {workers}")
    start = time.perf_counter()
    if variants is None:
        variants = quick_variants() if quick else VARIANTS
    horizon = QUICK_HORIZON if quick else None
    files_data = {name: designed_data(name) for name in {v.experiment for v in variants}}
    available = {name: build_config(data).available_controllers()
                 for name, data in files_data.items()}
    jobs = [(v, c) for v in variants for c in controllers if c in available[v.experiment]]
    payloads = [physics_payload(v, c, horizon=horizon, data=files_data[v.experiment])
                for v, c in jobs]
    rows: dict[str, dict] = {}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    by_id = {_job_id(v, c): (v, c) for v, c in jobs}
    bar = progress_bar(total=len(payloads), desc="physics table", enabled=progress,
                       unit="run", keep=True)

    def on_result(record: dict) -> None:
        variant, controller = by_id[record["id"]]
        rows[record["id"]] = physics_row(variant, controller, horizon, record)
        bar.set_postfix_str(record["id"], refresh=False)
        bar.update()

    with bar:
        executor = execute(payloads, on_result, workers=workers, pool=pool, fn=run_physics)
    table = [rows[_job_id(v, c)] for v, c in jobs]

    title = "Controllers on MuJoCo physics variants: IAE"
    if quick:
        title += f" (QUICK: {QUICK_HORIZON:g} s)"
    files = [
        write_text(out / "physics_table.md", "# Physics variants: AFBC, IAFC and ideal "
                   "backstepping on MuJoCo\n\n" + format_physics_table(table, quick=quick)),
        *write_csv(out / "physics_table.csv", csv_text(table, _CSV_FIELDS)),  # .parquet too
        write_json(out / "physics_table.json", {"quick": quick, "rows": table}),
    ]
    from fuzzyctl.outputs.plots import save_figure

    png = save_figure(plot_physics_table(table, title=title), out / "physics_table.png")
    files += [png, png.with_suffix(".svg")]
    elapsed = time.perf_counter() - start
    manifest = {
        "metadata": run_metadata(),
        "quick": quick,
        "elapsed_s": round(elapsed, 3),
        "executor": executor,
        "controllers": list(controllers),
        "horizon_override": horizon,
        "transient": TRANSIENT,
        "experiment_files": files_data,
        "variants": [{
            "robot": v.robot, "name": v.name, "experiment": v.experiment,
            "changed": v.changed, "overrides": v.overrides.to_data(),
            "settings": list(v.settings), "voltage_limit": v.voltage_limit,
            "config_overrides": list(v.config_overrides(horizon=horizon)),
            "config": _config_data(v, horizon),
        } for v in variants],
        "runs": [{k: r[k] for k in ("robot", "variant", "controller", "status", "seed",
                                    "noise_variance", "horizon", "wall_time")}
                 for r in table],
        "files": sorted(p.name for p in files) + ["manifest.json"],
    }
    files.append(write_json(out / "manifest.json", manifest))
    return {"out_dir": str(out), "rows": table, "files": sorted(p.name for p in files),
            "elapsed_s": elapsed, "executor": executor}


def _job_id(variant: Variant, controller: str) -> str:
    return f"{variant.robot}-{variant.name}-{controller}"


def _config_data(variant: Variant, horizon: float | None) -> dict | str:
    try:
        return to_data(variant.config(horizon=horizon))
    except Exception as exc:  # a broken variant still gets its manifest entry
        return f"{type(exc).__name__}: {exc}"
