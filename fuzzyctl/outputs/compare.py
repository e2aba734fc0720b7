"""Saved runs side by side: ``fuzzyctl compare RUN RUN ...``.

Reads complete run folders (:func:`fuzzyctl.outputs.results.load_run`) and writes, into a new
folder ``OUT/compare/<UTC time>-<n>-runs/``, one figure overlaying them
(:func:`fuzzyctl.outputs.plots.plot_comparison`: outputs and references, tracking error, control,
and the other joints such as the cart) as ``compare.png`` and ``.svg``, and one metric
table (``compare.md``, ``compare.csv``, and ``compare.parquet`` with pyarrow) with each
run's verdict, IAE, sum of |e_k|, rms error, max |e| after the transient, max |u| and the
time it reached. Multi-joint runs (on the same joints) are drawn one row per joint
(:func:`fuzzyctl.outputs.plots.plot_joints`), their measures over all joints
(:func:`fuzzyctl.analysis.metrics.totals`: the IAE summed).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from fuzzyctl.errors import ConfigError
from fuzzyctl.outputs.results import SavedRun, load_run

#: The metric table's columns: (key in metrics.json or the run, header).
COLUMNS = (
    ("label", "run"), ("experiment", "experiment"), ("controller", "controller"),
    ("backend", "backend"), ("seed", "seed"), ("summary", "verdict"), ("iae", "IAE"),
    ("iae_sum", "sum |e_k|"), ("rms_error", "rms e"),
    ("max_error_after_transient", "max |e| after transient"), ("max_control", "max |u|"),
    ("t_end", "reached t (s)"), ("path", "folder"),
)


@dataclass(frozen=True)
class Comparison:
    """What :func:`compare_runs` wrote: the folder, its files and the table's rows."""

    path: Path
    files: list[str]
    rows: list[dict]
    text: str


def run_labels(runs: Sequence[SavedRun]) -> list[str]:
    """A short, distinct label per run: what differs among experiment, controller,
    backend and seed (the folder name where that is not enough)."""
    keys = [(r.manifest.get("experiment", r.config.name), r.manifest.get("controller", ""),
             r.manifest.get("backend", ""), f"seed {r.manifest.get('seed', '')}")
            for r in runs]
    varying = [i for i in range(4) if len({k[i] for k in keys}) > 1] or [0, 1]
    labels = [" ".join(str(k[i]) for i in varying) for k in keys]
    if len(set(labels)) < len(labels):
        labels = [f"{label} ({r.path.name})" for label, r in zip(labels, runs, strict=True)]
    return labels


def compare_runs(run_dirs: Sequence[str | os.PathLike], *, out: str | os.PathLike = "results",
                 title: str | None = None) -> Comparison:
    """Overlay the saved runs ``run_dirs`` in one figure and one metric table.

    Raises:
        ConfigError: fewer than two runs.
        ResultsError: a folder that is not a complete run (nothing is written then).
    """
    from fuzzyctl.core.io import write_text
    from fuzzyctl.outputs.export import write_csv
    from fuzzyctl.outputs.plots import figure_files, plot_comparison, plot_joints, save_figure
    from fuzzyctl.outputs.results import new_run_dir
    from fuzzyctl.outputs.tables import csv_text, fmt, md_head, md_row

    if len(run_dirs) < 2:
        raise ConfigError(f"compare needs at least two run folders, got {len(run_dirs)}")
    from fuzzyctl.analysis.metrics import totals

    runs = [load_run(d) for d in run_dirs]  # every folder checked before anything is written
    joints = {tuple(j["joint"] for j in r.trajectory.joints or ()) for r in runs}
    if len(joints) > 1:
        raise ConfigError("compare overlays runs on the same joints; these runs have "
                          + " and ".join(f"[{', '.join(j)}]" if j else "one joint"
                                         for j in sorted(joints)))
    labels = run_labels(runs)
    rows = []
    for label, run in zip(labels, runs, strict=True):
        m = run.metrics
        rows.append({  # a multi-joint run's measures over its joints (summed IAE)
            "label": label, "experiment": run.manifest.get("experiment", run.config.name),
            "controller": run.manifest.get("controller"), "backend": run.manifest.get("backend"),
            "seed": run.manifest.get("seed"), "summary": m.get("summary"),
            **totals(m), "t_end": float(run.trajectory.t[-1]), "path": str(run.path),
        })
    folder = new_run_dir(out, "compare", f"{len(runs)}-runs")
    experiments = list(dict.fromkeys(r["experiment"] for r in rows))
    title = title or f"{', '.join(experiments)}: {len(runs)} runs compared"
    by_label = {label: run.trajectory for label, run in zip(labels, runs, strict=True)}
    figure = (plot_joints(by_label, title=title) if runs[0].trajectory.joints is not None
              else plot_comparison(by_label, title=title))
    save_figure(figure, folder / "compare.png")
    keys = [k for k, _ in COLUMNS]
    lines = md_head([h for _, h in COLUMNS])
    for row in rows:
        lines.append(md_row(["" if row[k] is None else fmt(row[k]) for k in keys]))
    text = f"# {title}\n\n![compare](compare.png)\n\n" + "\n".join(lines) + "\n"
    write_text(folder / "compare.md", text)
    tables = write_csv(folder / "compare.csv", csv_text(rows, keys))
    files = figure_files("compare.png") + ["compare.md"] + [p.name for p in tables]
    return Comparison(folder, files, rows, "\n".join(lines) + "\n")
