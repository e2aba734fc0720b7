"""Parameter sweeps: many rollouts of one experiment, in parallel, resumable, one table.

What a sweep file says, and how it expands into runs with stable ids, is
:mod:`fuzzyctl.sweep.spec`; the plots are :mod:`fuzzyctl.sweep.plots`. This module runs
the runs and writes the results.

Finished runs, whatever their outcome, are written one JSON file each, atomically, to
``OUT/runs/<id>.json`` by the process that drives the sweep as results come in: killing
a sweep loses only the runs in flight, and a rerun skips every run whose record exists.
A run that raises (a :class:`ConfigError` from an axis value, a crash in a law) is
recorded as ``failed`` with the error; one that leaves its bounds as ``diverged``; the
others go on.

At the end: ``OUT/sweep.csv`` (one row per run, in run order; floats written exactly, so
the same sweep gives the same table on a process pool and on Dask; ``wall_time_s`` is the
one column that differs), ``iae_boxplot.png``, ``heatmap.png`` and ``manifest.json``.

Executors (:func:`~fuzzyctl.sweep.execute.execute`): by default a pool of ``workers`` threads in
this process: the compiled loops release the GIL and the models
(:func:`fuzzyctl.runner.cached_model`), compiled laws and imports stay warm from run to run.
MuJoCo's control callback is one per process: the compiled engine's own (a staged input disturbance,
the motor at RK4's stages) is shared by the threads, a callback written in Python (the callback
engine) takes turns with every other MuJoCo run (:class:`~fuzzyctl.sweep.execute._CallbackGuard`).
Or a local process pool (``pool = "processes"`` in the sweep file, or ``run_sweep(pool=...)``;
'spawn' processes, because MuJoCo and fork do not mix well; a run that kills its process is found
and recorded), or a Dask distributed cluster
(``scheduler``: its address; dask is only imported then). All call the same
:func:`~fuzzyctl.sweep.execute.execute_run` on plain data. Dask workers must have the same fuzzyctl
installed; they need no shared file system. One sweep per OUT folder at a time.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fuzzyctl.core.io import read_json, writable_dir, write_json
from fuzzyctl.errors import ConfigError, ResultsError
from fuzzyctl.outputs.results import marked_incomplete
from fuzzyctl.sweep.execute import STATUSES, execute, reach_scheduler
from fuzzyctl.sweep.plots import plot_heatmap, plot_iae_boxplot, write_plots
from fuzzyctl.sweep.spec import (
    FIXED_COLUMNS,
    JOINT_METRICS,
    METRICS,
    POOLS,
    RESULT_COLUMNS,
    Grid,
    GridAxis,
    RandomAxis,
    RandomSamples,
    Run,
    Sweep,
    SweepSpec,
    cell_text,
    check_config_key,
    controller_path,
    expand,
    load_sweep,
    sweep_path,
    sweeps_dir,
    toml_value,
)

__all__ = [
    # running a sweep, and its CLI
    "POOLS", "STATUSES", "SweepResult", "add_sweep_parser", "cmd_sweep",
    "execute", "rows_to_csv", "run_sweep", "table_columns", "table_rows",
    # re-exported from fuzzyctl.sweep.spec and fuzzyctl.sweep.plots
    "METRICS", "Grid", "GridAxis", "RandomAxis", "RandomSamples", "Run", "Sweep",
    "SweepSpec", "check_config_key", "expand", "load_sweep", "plot_heatmap",
    "plot_iae_boxplot", "sweep_path", "sweeps_dir", "toml_value",
]


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the table rows (run order) and the files written."""

    out: Path
    rows: list[dict]
    counts: dict[str, int]
    executed: int
    skipped: int
    files: list[str]
    #: run id -> why its record was refused on resume (the run was run again).
    invalid: dict[str, str] = field(default_factory=dict)


def _read_record(path: Path, run: Run) -> dict | None:
    """The record of ``run`` saved at ``path``, or None when there is none.

    Raises:
        ResultsError: a record that is unreadable or not this run's (the message says why).
    """
    if not path.exists():
        return None
    record = read_json(path)
    if not isinstance(record, dict):
        kind = {list: "array", str: "string", bool: "boolean", type(None): "null"}.get(
            type(record), "number")
        raise ResultsError(f"not a record: a JSON {kind}, not an object")
    if record.get("id") != run.id or record.get("overrides") != list(run.overrides):
        raise ResultsError("recorded for other settings than this sweep's run "
                           f"(id {record.get('id')!r}, overrides {record.get('overrides')!r})")
    if record.get("status") not in STATUSES:
        raise ResultsError(f"status {record.get('status')!r} is none of {list(STATUSES)}")
    if not isinstance(record.get("metrics", {}), dict):
        raise ResultsError(f"its metrics are not a JSON object: {record['metrics']!r}")
    return record


def run_sweep(
    sweep: Sweep, out: str | os.PathLike, *, workers: int | None = None,
    scheduler: str | None = None, limit: int | None = None, retry_failed: bool = False,
    progress: bool = True, argv: Sequence[str] | None = None, pool: str | None = None,
) -> SweepResult:
    """Run the sweep's missing runs, then write the table, plots and manifest under ``out``.

    Local runs go to threads of this process by default (:func:`~fuzzyctl.sweep.execute.execute`);
    with ``pool="processes"`` they are 'spawn'ed: a script calling this must do so under
    ``if __name__ == "__main__":`` (the workers import the main module).

    Args:
        workers: local threads or processes (default: the CPUs this process may use); 0
            runs in this thread (no pickling; a debugger works).
        scheduler: a Dask scheduler address (``tcp://host:8786``): run there instead.
        limit: run at most this many of the missing runs (the rest stay pending).
        retry_failed: rerun the runs recorded as failed (not the diverged ones).
        pool: "threads" or "processes" (:data:`POOLS`, :func:`~fuzzyctl.sweep.execute.execute`);
        default the
            sweep file's ``pool`` (threads unless it says otherwise).
    """
    from fuzzyctl.core.progress import progress_bar

    out = Path(out)
    runs_dir = out / "runs"
    if workers is not None and workers < 0:
        raise ConfigError(f"workers must be >= 0, got {workers}")
    if limit is not None and limit < 0:
        raise ConfigError(f"limit must be >= 0, got {limit}")
    records: dict[str, dict] = {}
    invalid: dict[str, str] = {}  # resumed records refused: their runs run again
    for run in sweep.runs:
        try:
            record = _read_record(runs_dir / f"{run.id}.json", run)
        except ResultsError as exc:
            invalid[run.id] = str(exc)
            continue
        if record is not None and not (retry_failed and record["status"] == "failed"):
            records[run.id] = record
    skipped = len(records)
    todo = [r for r in sweep.runs if r.id not in records]
    todo = todo[:limit] if limit is not None else todo
    payloads = [{"id": r.id, "experiment_data": sweep.experiment_data,
                 "backend": sweep.spec.backend, "engine": sweep.spec.engine,
                 "controller": controller_path(r.controller, sweep.path),
                 "overrides": list(r.overrides), "transient": sweep.spec.transient}
                for r in todo]
    if payloads and scheduler:
        reach_scheduler(scheduler)  # before anything is written
    writable_dir(writable_dir(out) / "runs")
    for stale in runs_dir.glob(".*.tmp"):  # a write cut short by a kill (io.atomic_path)
        stale.unlink(missing_ok=True)
    bar = progress_bar(total=len(todo), desc=f"sweep {sweep.name}", enabled=progress,
                       unit="run", keep=True)
    failures = 0

    def on_result(record: dict) -> None:
        nonlocal failures
        write_json(runs_dir / f"{record['id']}.json", record)
        records[record["id"]] = record
        failures += record["status"] != "ok"
        bar.set_postfix_str(f"{failures} not ok", refresh=False)
        bar.update()

    with marked_incomplete(out):  # until the table and manifest are written
        # matplotlib (~1 s) loads beside the runs, whose compiled loops release the GIL
        plotting = threading.Thread(target=_plot_modules, name="fuzzyctl-plot-import",
                                    daemon=True)
        plotting.start()
        started = time.perf_counter()
        with bar:
            executor = execute(payloads, on_result, workers=workers,
                               pool=pool or sweep.spec.pool, scheduler=scheduler)
        elapsed = time.perf_counter() - started
        rows = table_rows(sweep, records)
        from fuzzyctl.outputs.export import write_csv

        tables = write_csv(out / "sweep.csv", rows_to_csv(sweep, rows))  # and .parquet
        plotting.join()
        files = [p.name for p in tables] + write_plots(sweep, rows, out)
        counts = {s: sum(r["status"] == s for r in rows) for s in (*STATUSES, "pending")}
        _write_manifest(sweep, out, counts, executor, elapsed, len(todo), files, argv)
    return SweepResult(out, rows, counts, len(todo), skipped, [*files, "manifest.json"],
                       invalid)


def _plot_modules() -> None:
    """Import what the plots need; an error shows where they are drawn, not here."""
    with suppress(Exception):
        import fuzzyctl.outputs.plots  # noqa: F401


def _write_manifest(sweep: Sweep, out: Path, counts: dict, executor: dict, elapsed: float,
                    executed: int, files: list[str], argv: Sequence[str] | None) -> None:
    from fuzzyctl.outputs.provenance import DEFAULT_PACKAGES, run_metadata

    packages = DEFAULT_PACKAGES + (("dask", "distributed") if executor["kind"] == "dask"
                                   else ())
    write_json(out / "manifest.json", {
        "sweep": sweep.name, "spec_file": str(sweep.path) if sweep.path else None,
        "spec": json.loads(json.dumps(sweep.raw, default=str)),
        "experiment_file": str(sweep.experiment_file), "backend": sweep.spec.backend,
        "controllers": list(sweep.controllers), "axes": [a.name for a in sweep.spec.axes],
        "runs": len(sweep.runs), "counts": counts, "executed_now": executed,
        "wall_time_s": round(elapsed, 3), "executor": executor,
        "heatmap": list(sweep.spec.heatmap_axes or []), "files": files,
        "command": list(argv) if argv is not None else sys.argv,
        "metadata": run_metadata(packages=packages),
    })


# ------------------------------------------------------------------------ the table


def table_columns(sweep: Sweep) -> list[str]:
    """The table's columns: run, id, controller, the axes, status, error, the metrics and
    wall time, then for a multi-joint experiment :data:`JOINT_METRICS` per joint."""
    per_joint = [f"{m}.{j}" for j in sweep.joints for m in JOINT_METRICS]
    return [*FIXED_COLUMNS, *(a.name for a in sweep.spec.axes), *RESULT_COLUMNS, *per_joint]


def table_rows(sweep: Sweep, records: Mapping[str, dict]) -> list[dict]:
    """One row per run, in run order; runs without a record are ``pending``. The metrics
    are single numbers (:func:`fuzzyctl.analysis.metrics.totals`: a multi-joint run's IAE summed
    over its joints, its status the verdict over all joints), plus each joint's."""
    from fuzzyctl.analysis.metrics import totals

    rows = []
    for run in sweep.runs:
        record = records.get(run.id)
        row: dict[str, Any] = {"run": run.index, "id": run.id, "controller": run.controller}
        row |= {a.name: run.axes.get(a.name) for a in sweep.spec.axes}
        if record is None:
            row |= {"status": "pending", "error": ""}
        else:
            metrics = record.get("metrics") or {}
            row |= {"status": record["status"], "verdict": metrics.get("status"),
                    "error": record.get("error", ""), "wall_time_s": record.get("wall_time_s")}
            row |= {m: metrics.get(m) for m in METRICS} | {
                m: v for m, v in totals(metrics).items() if m in METRICS}
            joints = metrics.get("joints") or {}
            row |= {f"{m}.{j}": (joints[j].get("success") if m == "tracked" else
                                 joints[j].get(m)) if j in joints else None
                    for j in sweep.joints for m in JOINT_METRICS}
        rows.append(row)
    return rows


def rows_to_csv(sweep: Sweep, rows: Iterable[Mapping[str, Any]]) -> str:
    """The table as CSV text; floats exact (``repr``), empty where not applicable."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    columns = table_columns(sweep)
    writer.writerow(columns)
    for row in rows:
        writer.writerow([cell_text(row.get(c)) for c in columns])
    return buffer.getvalue()


# ------------------------------------------------------------------------------ CLI


SWEEP_EPILOG = """examples:
  fuzzyctl sweep ex1_gains --out results/sweeps/ex1_gains
  fuzzyctl sweep experiments/sweeps/ex1_gains.toml --out sweep1 --workers 2 --limit 10
  fuzzyctl sweep ex1_gains --out sweep1 --scheduler tcp://10.0.0.5:8786

A rerun with the same --out skips the runs already recorded in OUT/runs/; Ctrl-C or a kill
loses only the runs in flight. Exit status: 0, or 1 when any run failed (raised).
"""


def add_sweep_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to the fuzzyctl CLI's subparsers."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep (grid / random) in parallel, resumable",
        description="Run a sweep file: a base experiment and the config values to vary\n"
        "(grid or random samples; the controllers are an axis too). Runs go to local\n"
        "processes or a Dask cluster; each finished run is saved to OUT/runs/<id>.json;\n"
        "at the end: OUT/sweep.csv, iae_boxplot.png, heatmap.png and manifest.json.",
        epilog=SWEEP_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep_file", metavar="FILE",
                   help="sweep TOML file, or the name of a shipped one (experiments/sweeps)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="output folder (reuse it to resume)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local workers (default: all CPUs; 0 = one at a time in this "
                   "process)")
    p.add_argument("--pool", choices=POOLS, default=None,
                   help="local workers as threads of this process (the default: the "
                   "compiled loops release the GIL, models stay warm) or as processes; "
                   "default: the sweep file's pool key, else threads")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS (e.g. tcp://host:8786) instead "
                   "of local workers; needs dask[distributed]")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="run at most N of the missing runs, then write the table")
    p.add_argument("--retry-failed", action="store_true",
                   help="rerun the runs recorded as failed (diverged runs are kept)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE",
                   help="add a base override for every run, after the sweep file's own, "
                   "e.g. simulation.duration=5 (repeatable; the runs' ids follow, so a "
                   "changed --set never reuses another sweep's records)")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """``fuzzyctl sweep``: run, then print the counts and where the table is. Exit 1 when
    runs failed (errors); diverged and untracked runs are results, counted on the line."""
    sweep = load_sweep(args.sweep_file, overrides=tuple(args.overrides))
    print(f"sweep {sweep.name}: {len(sweep.runs)} runs ({', '.join(sweep.controllers)} on "
          f"{sweep.spec.backend}) -> {args.out}")
    result = run_sweep(sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                       limit=args.limit, retry_failed=args.retry_failed, argv=sys.argv,
                       pool=args.pool)
    c = result.counts
    for run_id, why in list(result.invalid.items())[:10]:
        print(f"  bad record {run_id}.json ({why}): run again")
    if len(result.invalid) > 10:
        print(f"  ... and {len(result.invalid) - 10} more bad records, run again")
    print(f"  ran {result.executed}, skipped {result.skipped} already done: {c['ok']} "
          f"tracked, {c['untracked']} completed without tracking, {c['diverged']} "
          f"diverged, {c['failed']} failed, {c['pending']} pending")
    failed = [row for row in result.rows if row["status"] == "failed"]
    for row in failed[:10]:
        print(f"  failed {row['id']}: {row['error']}")
    if len(failed) > 10:
        print(f"  ... and {len(failed) - 10} more (see the error column)")
    print(f"  table: {result.out / 'sweep.csv'}")
    return 1 if c["failed"] else 0
