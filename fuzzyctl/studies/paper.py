"""Reproduce Section 6 of Ho, Wong & Rad (2008): Figs. 3-8, the IAE values, and the IAFC
comparison of Example 1, as files in one folder.

Two choices the paper leaves to us are made in the open:

* **The step** (:mod:`fuzzyctl.studies.steps`): the printed 0.01 s first, a smaller step
  only when it diverges (the noise sample held for the printed step), every attempt in
  the table, and the chosen run repeated at the next smaller step.
* **What "IAE" means.** Both the integral of |e| and the paper-style sum of |e_k| on the
  printed 0.01 s grid are reported (EQUATIONS.md, open point 6).

``reproduce_paper(out_dir)`` writes::

    fig3.png ... fig8.png          the paper's figures (Fig. 3 IAFC, Figs. 4-8 AFBC)
    compare_<experiment>.png       every controller of an experiment overlaid
    <experiment>_<controller>.npz  each trajectory (fuzzyctl.sim.trajectory.Trajectory)
    iae_table.md/.csv/.json        one row per experiment and controller
    iafc_survival.md/.json/.png    Ex. 1's IAFC over random initialisations, +- projection
    manifest.json                  configs, overrides, seeds, versions, git revision

Every run goes through the runner (:func:`fuzzyctl.runner.rollout`, analytic simulator).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from fuzzyctl.analysis.metrics import TRANSIENT, compute_metrics
from fuzzyctl.config.experiment import build_config
from fuzzyctl.config.spec import designed_data
from fuzzyctl.core.data import to_data
from fuzzyctl.core.io import write_json, write_text
from fuzzyctl.core.progress import progress_bar
from fuzzyctl.outputs.provenance import run_metadata
from fuzzyctl.outputs.tables import csv_text, finite, fmt, md_cell, md_head, md_row
from fuzzyctl.studies.figures import EXPERIMENTS, PAPER_FIGURES, write_figures
from fuzzyctl.studies.steps import (
    ADAPTIVE_TOLERANCE,
    IAE_TOLERANCE,
    STEP_CANDIDATES,
    RunResult,
    check_resolution,
    choose_step,
)
from fuzzyctl.studies.survival import SURVIVAL_EXPERIMENT, SURVIVAL_SEEDS, iafc_survival

#: quick=True: horizon (s) and number of IAFC seeds (for tests).
QUICK_HORIZON = 3.0
QUICK_SEEDS = 4

# --------------------------------------------------------------------------- table


def table_row(run: RunResult, *, transient: float) -> dict:
    """The IAE-table row of one run (JSON-ready: NaN becomes None)."""
    cfg, traj, choice = run.config, run.choice.trajectory, run.choice
    metrics = compute_metrics(traj, transient=transient, sample_period=cfg.printed_step)
    paper = cfg.paper.iae if run.controller == "afbc" else None
    figure = next((f"Fig. {f.number}" for f in PAPER_FIGURES
                   if f.experiment == cfg.name and f.controller == run.controller), "")
    return {
        "experiment": cfg.name,
        "figure": figure,
        "controller": run.controller,
        "bounded": choice.bounded,
        "status": "bounded" if choice.bounded else f"diverged at t = {traj.t[-1]:.2f} s",
        "printed_step": cfg.printed_step,
        "step": choice.step,
        "steps_diverged": choice.diverged_steps,
        "step_reason": choice.reason,
        "horizon": cfg.simulation.duration,
        "t_reached": float(traj.t[-1]),
        "iae": finite(metrics["iae"]),
        "iae_sum": finite(metrics["iae_sum"]),
        "iae_sum_grid": cfg.printed_step,
        "paper_iae": paper,
        "paper_note": cfg.paper.note if run.controller == "afbc" else "",
        "max_error_after_transient": finite(metrics["max_error_after_transient"]),
        "transient": transient,
        "max_control": finite(metrics["max_control"]),
        "n_adapted": int(cfg.build_controller(run.controller).n_adapted),
        "resolution_check": run.check.to_data() if run.check is not None else None,
        "resolved": run.check.resolved if run.check is not None else None,
        "step_check": run.check.describe() if run.check is not None else "not checked",
        "wall_time": sum(a.wall_time for a in choice.tried)
        + (run.check.wall_time if run.check is not None else 0.0),
        "file": run.file,
    }






def format_iae_table(rows: Sequence[Mapping]) -> str:
    """The IAE table as GitHub markdown, with the step-choice notes under it."""
    transient = rows[0]["transient"] if rows else TRANSIENT
    grid = rows[0]["iae_sum_grid"] if rows else 0.01
    head = ["experiment", "fig.", "controller", "status", "step used (s)",
            "diverged at steps (s)", "horizon (s)", r"IAE $\int\|e\|dt$",
            rf"$\sum\|e_k\|$ ({grid:g} s grid)", "paper IAE",
            rf"max $\|e\|$, t ≥ {transient:g} s", r"max $\|u\|$", "adapted params",
            "step check (next smaller step)"]
    lines = md_head(head)
    for r in rows:
        paper = fmt(r["paper_iae"]) if r["paper_iae"] is not None else (
            "not printed" if r["controller"] == "afbc" else "—")
        cells = [r["experiment"], r["figure"] or "—", r["controller"], r["status"],
                 fmt(r["step"]), ", ".join(f"{s:g}" for s in r["steps_diverged"]) or "none",
                 fmt(r["horizon"]), fmt(r["iae"]), fmt(r["iae_sum"]), paper,
                 fmt(r["max_error_after_transient"]), fmt(r["max_control"]),
                 str(r["n_adapted"]), r["step_check"]]
        lines.append(md_row(cells))
    notes = ["", "Step choice (the paper prints 0.01 s; a smaller step is used only when the "
             "printed one diverges, the noise sample held for the printed step):", ""]
    notes += [f"* {r['experiment']} / {r['controller']}: {md_cell(r['step_reason'])}; "
              f"step check {md_cell(r['step_check'])}" for r in rows]
    notes += ["", "Step check: the chosen step's run repeated at the next smaller candidate; "
              f"'resolved' = IAE within {100 * IAE_TOLERANCE:g}% and final adaptive estimates "
              f"within {100 * ADAPTIVE_TOLERANCE:g}% (relative to the smaller step). Bounded "
              "is not resolved: near the stability limit of RK4 the control chatters and the "
              "estimates depend on the step."]
    notes += ["", "IAE two ways: the integral of |x_1 - y_m| dt (the paper's definition) and "
              f"the sum of |e_k| over samples every {grid:g} s with no dt factor, which is "
              "what the paper's printed values look like (EQUATIONS.md, open point 6). "
              "The paper prints no IAE for Ex. 1 and none for the other controllers.", ""]
    return "\n".join(lines + notes)


_CSV_FIELDS = ("experiment", "figure", "controller", "status", "printed_step", "step",
               "steps_diverged", "horizon", "t_reached", "iae", "iae_sum", "iae_sum_grid",
               "paper_iae", "max_error_after_transient", "transient", "max_control",
               "n_adapted", "resolved", "step_check", "wall_time", "step_reason", "file")


def write_iae_table(out: Path, rows: Sequence[Mapping]) -> list[Path]:
    """``iae_table.md``, ``.csv`` (and ``.parquet`` with pyarrow) and ``.json`` in ``out``,
    atomically."""
    from fuzzyctl.outputs.export import write_csv

    rows_csv = [{**r, "steps_diverged": " ".join(f"{s:g}" for s in r["steps_diverged"])}
                for r in rows]
    return [
        write_text(out / "iae_table.md", "# IAE: ours vs the paper\n\n" + format_iae_table(rows)),
        *write_csv(out / "iae_table.csv", csv_text(rows_csv, _CSV_FIELDS)),
        write_json(out / "iae_table.json", {"rows": list(rows)}),
    ]


# --------------------------------------------------------------------------- driver


def paper_runs() -> list[tuple[str, str]]:
    """(experiment, controller) pairs: each paper figure's run, plus the ideal controller."""
    runs = []
    for name in EXPERIMENTS:
        runs += [(f.experiment, f.controller) for f in PAPER_FIGURES if f.experiment == name]
        runs.append((name, "ideal"))
    return runs


def reproduce_paper(
    out_dir: str | Path,
    *,
    progress: bool = True,
    quick: bool = False,
    candidates: Sequence[float] = STEP_CANDIDATES,
    check_steps: bool = True,
) -> dict:
    """Run every experiment of Section 6 and write figures, trajectories and tables.

    Args:
        out_dir: folder for the results (created; existing files are replaced atomically).
        progress: show progress bars (on a terminal only).
        quick: a short horizon (``QUICK_HORIZON`` s) and ``QUICK_SEEDS`` IAFC seeds, for
            tests; the results are not the paper's.
        candidates: the steps :func:`choose_step` may fall back to.
        check_steps: repeat each chosen run at the next smaller candidate
            (:func:`check_resolution`) and report how much IAE, u and estimates change.

    Returns:
        ``{"rows": IAE-table rows, "survival": IAFC summary, "files": [...],
        "elapsed_s": ..., "out_dir": ...}``.
    """
    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    overrides = (f"simulation.duration={QUICK_HORIZON}",) if quick else ()
    files_data = {name: designed_data(name) for name in EXPERIMENTS}  # one snapshot
    configs = {name: build_config(files_data[name], overrides) for name in EXPERIMENTS}
    horizon = min(cfg.simulation.duration for cfg in configs.values())
    transient = TRANSIENT if horizon > TRANSIENT else horizon / 2
    files: list[Path] = []
    results: dict[tuple[str, str], RunResult] = {}

    jobs = paper_runs()
    bar = progress_bar(total=len(jobs), desc="paper runs", enabled=progress, unit="run",
                       keep=True)
    for name, controller in jobs:
        bar.set_postfix_str(f"{name} / {controller}")
        choice = choose_step(configs[name], candidates, controller=controller,
                             progress=progress)
        path = choice.trajectory.save(out / f"{name}_{controller}.npz")
        files.append(path)
        check = None
        if check_steps:
            check = check_resolution(configs[name], choice, candidates, controller=controller,
                                     progress=progress)
        results[(name, controller)] = RunResult(configs[name], controller, choice, path.name,
                                                check)
        bar.update(1)
    bar.close()

    rows = [table_row(r, transient=transient) for r in results.values()]
    files += write_iae_table(out, rows)
    files += write_figures(out, results)
    afbc_ex1 = next(r for r in rows if r["experiment"] == SURVIVAL_EXPERIMENT
                    and r["controller"] == "afbc")
    seeds = SURVIVAL_SEEDS[:QUICK_SEEDS] if quick else SURVIVAL_SEEDS
    survival = iafc_survival(out, seeds=seeds, overrides=overrides, transient=transient,
                             progress=progress, afbc_row=afbc_ex1,
                             data=files_data[SURVIVAL_EXPERIMENT])
    files += [out / name for name in survival["files"]]
    elapsed = time.perf_counter() - start
    manifest = {
        "metadata": run_metadata(),
        "quick": quick,
        "elapsed_s": elapsed,
        "overrides": list(overrides),
        "step_candidates": list(candidates),
        "configs": {name: to_data(cfg) for name, cfg in configs.items()},
        "experiment_files": files_data,
        "runs": [{
            "experiment": r.config.name, "controller": r.controller, "file": r.file,
            "step": r.choice.step, "noise_seed": r.config.simulation.seed,
            "iafc_seed": r.config.iafc.seed if r.controller == "iafc" else None,
            "attempts": [a.to_data() for a in r.choice.tried],
            "resolution_check": r.check.to_data() if r.check is not None else None,
        } for r in results.values()],
        "survival": {"experiment": SURVIVAL_EXPERIMENT, "seeds": list(seeds),
                     "overrides": ["iafc.seed=<seed>", "iafc.projection=<true|false>"]},
        "files": sorted(p.name for p in files) + ["manifest.json"],
    }
    files.append(write_json(out / "manifest.json", manifest))
    return {"out_dir": str(out), "rows": rows, "survival": survival,
            "files": sorted(p.name for p in files), "elapsed_s": elapsed}

