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

Executors (:func:`execute`): by default a pool of ``workers`` threads in this process:
the compiled loops release the GIL and the models (:func:`fuzzyctl.runner.cached_model`),
compiled laws and imports stay warm from run to run. MuJoCo's control callback is one per
process: the compiled engine's own (a staged input disturbance, the motor at RK4's
stages) is shared by the threads, a callback written in Python (the callback engine) takes
turns with every other MuJoCo run (:class:`_CallbackGuard`). Or a local process pool
(``pool = "processes"`` in the sweep file, or ``run_sweep(pool=...)``; 'spawn' processes,
because MuJoCo and fork do not mix well; a run that kills its process is found and
recorded), or a Dask distributed cluster
(``scheduler``: its address; dask is only imported then). All call the same
:func:`execute_run` on plain data. Dask workers must have the same fuzzyctl installed;
they need no shared file system. One sweep per OUT folder at a time.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import tempfile
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fuzzyctl.config.toml import apply_overrides
from fuzzyctl.core.data import from_data
from fuzzyctl.core.io import read_json, writable_dir, write_json
from fuzzyctl.errors import ConfigError, FuzzyctlError, ResultsError
from fuzzyctl.outputs.results import marked_incomplete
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

# numpy, fuzzyctl.config.experiment (and MuJoCo through it) are imported where used, so that
# building the CLI's parser (add_sweep_parser) stays as quick as the rest of fuzzyctl's.

__all__ = [
    # running a sweep, and its CLI
    "POOLS", "START_METHOD", "STATUSES", "SweepResult", "add_sweep_parser", "cmd_sweep",
    "execute", "execute_run", "rows_to_csv", "run_sweep", "table_columns", "table_rows",
    # re-exported from fuzzyctl.sweep.spec and fuzzyctl.sweep.plots
    "METRICS", "Grid", "GridAxis", "RandomAxis", "RandomSamples", "Run", "Sweep",
    "SweepSpec", "check_config_key", "expand", "load_sweep", "plot_heatmap",
    "plot_iae_boxplot", "sweep_path", "sweeps_dir", "toml_value",
]

#: Start method of the local worker processes (see the module docstring).
START_METHOD = "spawn"
#: ok: tracked (the verdict's success); untracked: reached its horizon but the verdict
#: failed (a joint on its limit, a fallen pole...) or did not judge it (too short);
#: diverged: stopped early; failed: an error. The table's ``verdict`` column has the
#: verdict's own status (tracked, failed, not judged).
STATUSES = ("ok", "untracked", "diverged", "failed")


# ---------------------------------------------------------------------- one run


#: Extra measures of one run, taken where it ran (in the worker): ``measure(config,
#: trajectory)`` returns plain data, stored as the record's ``measures``.
Measure = Callable[[Any, Any], dict]


class _CallbackGuard:
    """Who may step MuJoCo while others do: its control callback is one per process.

    A run that installs a callback written in Python (the callback engine) runs alone
    ("exclusive"). Compiled runs share the compiled engine's own callback when they need
    it (an input disturbance, the motor under RK4: :func:`fuzzyctl.plants.mujoco.callback.
    shared_callback`, safe for every model and data), and their model compiles suspend
    any other callback only (:func:`~fuzzyctl.plants.mujoco.callback.callbacks_suspended`), so they
    run together ("shared"), never beside an exclusive run. Exclusive runs waiting go
    first. Analytic runs take neither. Each side yields the seconds it waited.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._shared = 0
        self._exclusive = False
        self._waiting = 0  # exclusive runs waiting

    @contextmanager
    def shared(self) -> Iterator[float]:
        start = time.perf_counter()
        with self._cond:
            self._cond.wait_for(lambda: not self._exclusive and not self._waiting)
            self._shared += 1
        try:
            yield time.perf_counter() - start
        finally:
            with self._cond:
                self._shared -= 1
                self._cond.notify_all()

    @contextmanager
    def exclusive(self) -> Iterator[float]:
        start = time.perf_counter()
        with self._cond:
            self._waiting += 1
            self._cond.wait_for(lambda: not self._exclusive and not self._shared)
            self._waiting -= 1
            self._exclusive = True
        try:
            yield time.perf_counter() - start
        finally:
            with self._cond:
                self._exclusive = False
                self._cond.notify_all()


_MUJOCO_GUARD = _CallbackGuard()


def _guard(config, backend: str, engine: str | None, controller: str = "afbc"):
    """The :class:`_CallbackGuard` side a run needs (a null context off MuJoCo)."""
    if backend != "mujoco" or config.mujoco is None:
        return nullcontext(0.0)
    import numba

    from fuzzyctl.laws.controllers import is_spec

    # The compiled engine's own callback (a staged disturbance, the motor at RK4's stages)
    # is shared by the threads (fuzzyctl.plants.mujoco.callback.shared_callback): only a callback in
    # Python (the callback engine; NUMBA_DISABLE_JIT falls back to it) runs alone, and so
    # does a law of your own (it may be written in Python, its factory may compile a
    # model).
    if engine == "callback" or numba.config.DISABLE_JIT or is_spec(controller):
        return _MUJOCO_GUARD.exclusive()
    if not _WARM.is_set():
        return _first_compiled_run()
    return _MUJOCO_GUARD.shared()


_WARM = threading.Event()  # set once a compiled MuJoCo run got through in this process


@contextmanager
def _first_compiled_run() -> Iterator[float]:
    """The process's first compiled MuJoCo runs, alone until one gets through: the
    compiled engine links libmujoco, builds its callback and checks MuJoCo's data layout
    on first use, which two threads must not do at once."""
    with _MUJOCO_GUARD.exclusive() as waited:
        yield waited
        _WARM.set()  # not reached when the run raised


_THREAD = threading.local()  # in a pool thread: pooled = True; during a run: caught


@contextmanager
def _run_warnings() -> Iterator[list]:
    """Every warning the run raises, recorded. ``warnings.catch_warnings`` swaps global
    state and is not thread-safe, so on a pool thread the pool's recorder
    (:func:`_pool_warnings`) hands each warning to the list of the thread that raised it."""
    if getattr(_THREAD, "pooled", False):
        _THREAD.caught = []
        try:
            yield _THREAD.caught
        finally:
            del _THREAD.caught
    else:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield caught


@contextmanager
def _pool_warnings() -> Iterator[None]:
    """Around a thread pool (in the thread that drives it): every warning shown, each to
    the run of the thread that raised it (:func:`_run_warnings`), others as before; the
    warning filters and display come back afterwards."""
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        shown = warnings.showwarning

        def dispatch(message, category, filename, lineno, file=None, line=None):
            caught = getattr(_THREAD, "caught", None)
            if caught is None:
                return shown(message, category, filename, lineno, file, line)
            caught.append(warnings.WarningMessage(message, category, filename, lineno, file,
                                                  line))
            return None

        warnings.showwarning = dispatch
        yield


def _pooled() -> None:
    _THREAD.pooled = True


def execute_run(payload: Mapping[str, Any], measure: Measure | None = None) -> dict:
    """Run one sweep run from plain data; never raises for the run's own errors.

    ``payload``: id, experiment_data, backend, controller, overrides, transient; optional
    engine and sample_period (the grid of the sum of |e_k|, default 0.01 s). Returns the
    run's record: status (:data:`STATUSES`), error, metrics, wall time (not
    counting ``waited_s``, the time it waited for the MuJoCo callback), and with
    ``measure`` its ``measures``. Safe to call from several threads at once.
    """
    from fuzzyctl.analysis.metrics import compute_metrics
    from fuzzyctl.config.experiment import ExperimentConfig
    from fuzzyctl.config.spec import check_run
    from fuzzyctl.runner import rollout

    record = {k: payload[k] for k in ("id", "controller", "backend")}
    record["overrides"] = list(payload["overrides"])
    started, waited = time.perf_counter(), 0.0
    try:
        with _run_warnings() as caught:
            config = from_data(ExperimentConfig,
                               apply_overrides(payload["experiment_data"], payload["overrides"]))
            # the measures too may reach MuJoCo (a model from the cache, compiled on a miss)
            with _guard(config, payload["backend"], payload.get("engine"),
                        payload["controller"]) as waited:
                # memory, orders; it may compile a model, so inside the guard too
                check_run(config, payload["backend"], payload["controller"])
                traj = rollout(config, backend=payload["backend"],
                               controller=payload["controller"],
                               engine=payload.get("engine"))
                metrics = compute_metrics(traj, transient=payload["transient"],
                                          sample_period=payload.get("sample_period", 0.01))
                if measure is not None:
                    record["measures"] = measure(config, traj)
        metrics = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                   for k, v in metrics.items()}  # JSON-ready: NaN and inf as None
        metrics["t_end"] = metrics.pop("duration")
        tracked = traj.success and metrics.get("success") is True
        status = "ok" if tracked else ("untracked" if traj.success else "diverged")
        error = "" if tracked else (metrics.get("summary") or traj.message
                                    if traj.success else traj.message)
        record |= {"status": status, "error": error, "metrics": metrics,
                   "warnings": sorted({str(w.message) for w in caught})[:5]}
    except Exception as exc:  # noqa: BLE001  (recorded, the sweep goes on)
        record |= {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc(), "metrics": {}}
        record.pop("measures", None)
    record["wall_time_s"] = round(time.perf_counter() - started - waited, 4)
    if waited > 1e-3:
        record["waited_s"] = round(waited, 4)  # for another run's MuJoCo callback
    return record


def _failed(payload: Mapping[str, Any], message: str) -> dict:
    return {**{k: payload[k] for k in ("id", "controller", "backend")},
            "overrides": list(payload["overrides"]), "status": "failed", "error": message,
            "metrics": {}, "wall_time_s": None}


# ------------------------------------------------------------------------ executors


OnResult = Callable[[dict], None]
RunFunction = Callable[[Mapping[str, Any]], dict]


def _run_inline(payloads: Sequence[dict], on_result: OnResult,
                fn: RunFunction = execute_run) -> dict:
    for payload in payloads:
        on_result(fn(payload))
    return {"kind": "inline"}


def _run_threads(payloads: Sequence[dict], on_result: OnResult, workers: int,
                 fn: RunFunction = execute_run) -> dict:
    """Threads in this process: the compiled loops release the GIL, and every model,
    compiled law and import is already warm. Results reach ``on_result`` in this thread,
    as they finish; a run function that raises is recorded as failed. Ctrl-C cancels the
    runs not started and waits for those in flight."""
    from fuzzyctl.plants.mujoco.callback import control_callback

    with control_callback(None), _pool_warnings():  # none from before: each run sets its own
        pool = ThreadPoolExecutor(workers, thread_name_prefix="fuzzyctl-run",
                                  initializer=_pooled)
        try:
            futures = {pool.submit(fn, p): p for p in payloads}
            for future in as_completed(futures):
                try:
                    record = future.result()
                except Exception as exc:  # noqa: BLE001  (a bug outside the run's own try)
                    record = _failed(futures[future], f"{type(exc).__name__}: {exc}")
                on_result(record)
        finally:  # on Ctrl-C: the runs not started are cancelled, those in flight end
            pool.shutdown(wait=True, cancel_futures=True)
    return {"kind": "thread-pool", "workers": workers}


def _marked_call(fn: RunFunction, payload: Mapping[str, Any], marker: str) -> dict:
    """``fn(payload)`` with ``marker`` present while it runs (which run killed a worker?)."""
    Path(marker).touch()
    try:
        return fn(payload)
    finally:
        Path(marker).unlink(missing_ok=True)


def _pool_batch(batch: Sequence[dict], size: int, context, on_result: OnResult,
                fn: RunFunction, marker_dir: Path) -> list:
    """Run ``batch`` on a fresh pool of ``size`` processes; return the runs a broken pool
    took down (a dead worker fails every unfinished future)."""
    broken = []
    pool = ProcessPoolExecutor(size, mp_context=context)
    try:
        futures = {pool.submit(_marked_call, fn, p, str(marker_dir / p["id"])): p
                   for p in batch}
        for future in as_completed(futures):
            payload = futures[future]
            try:
                record = future.result()
            except BrokenProcessPool:
                broken.append(payload)
            except Exception as exc:  # noqa: BLE001  (e.g. a result that cannot pickle)
                on_result(_failed(payload, f"{type(exc).__name__}: {exc}"))
            else:
                on_result(record)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return broken


def _run_pool(payloads: Sequence[dict], on_result: OnResult, workers: int,
              marker_dir: Path, fn: RunFunction = execute_run) -> dict:
    """Local process pool. A worker that dies (segfault, OOM kill) breaks the pool: the
    runs that were running then (each touches a marker file) are retried one at a time,
    so the one that kills its worker is found and recorded as failed; the others are
    retried as before."""
    import multiprocessing

    context = multiprocessing.get_context(START_METHOD)
    queue = list(payloads)
    suspects: list[dict] = []
    breaks = unexplained = 0
    while queue or suspects:
        if suspects:
            batch, size = [suspects.pop(0)], 1
        else:
            batch, queue, size = queue, [], min(workers, len(queue))
        broken = _pool_batch(batch, size, context, on_result, fn, marker_dir)
        if not broken:
            continue
        breaks += 1
        if len(batch) == 1:
            on_result(_failed(broken[0], "the worker process died while running this run "
                                         "(a crash, or killed, e.g. out of memory)"))
            continue
        running = set(os.listdir(marker_dir))
        for name in running:
            (marker_dir / name).unlink(missing_ok=True)
        suspects += [p for p in broken if p["id"] in running]
        queue += [p for p in broken if p["id"] not in running]
        unexplained += not running
        if unexplained >= 3:
            raise FuzzyctlError("the sweep's worker processes keep dying before running "
                                "anything; try --workers 0 to see the error in this process")
    return {"kind": "process-pool", "workers": workers, "start_method": START_METHOD,
            "pool_breaks": breaks}


def _run_dask(payloads: Sequence[dict], on_result: OnResult, scheduler: str) -> dict:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ConfigError("--scheduler needs Dask: pip install 'dask[distributed]'") from None
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(_unreachable(scheduler, exc)) from None
    with client:
        try:
            versions = client.run(_worker_versions)
        except Exception as exc:  # noqa: BLE001  (typically fuzzyctl missing on a worker)
            raise ConfigError(f"the Dask workers at {scheduler} cannot run fuzzyctl "
                              f"({type(exc).__name__}: {exc}); install the same fuzzyctl "
                              "there") from None
        if not versions:
            raise ConfigError(f"the Dask cluster at {scheduler} has no workers")
        futures = {client.submit(execute_run, p, key=f"fuzzyctl-run-{p['id']}", pure=False): p
                   for p in payloads}
        try:
            for future in dask_completed(list(futures)):
                payload = futures[future]
                try:
                    on_result(future.result())
                except Exception as exc:  # noqa: BLE001  (e.g. KilledWorker)
                    on_result(_failed(payload, f"{type(exc).__name__}: {exc}"))
        except BaseException:
            client.cancel(list(futures))
            raise
    return {"kind": "dask", "scheduler": scheduler, "workers": versions}


#: Seconds to wait for a Dask scheduler before giving up (Dask's own default is 30).
DASK_CONNECT_TIMEOUT = 5.0


def _unreachable(scheduler: str, exc: BaseException) -> str:
    return (f"cannot reach the Dask scheduler at {scheduler} within {DASK_CONNECT_TIMEOUT:g} s "
            f"({type(exc).__name__}: {exc}); start it (`dask scheduler`) or fix --scheduler")


def _reach_scheduler(scheduler: str) -> None:
    """Fail fast (before anything is written) when nothing listens at a ``tcp://host:port``
    scheduler address; other address kinds are left to Dask's own connection."""
    import socket
    from urllib.parse import urlsplit

    address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    parts = urlsplit(address)
    if parts.scheme != "tcp":
        return
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise ConfigError(f"--scheduler {scheduler!r} is not an address like "
                          f"tcp://host:8786 ({exc})") from None
    if not host or port is None:
        raise ConfigError(f"--scheduler {scheduler!r} is not an address like tcp://host:8786")
    try:
        socket.create_connection((host, port), timeout=DASK_CONNECT_TIMEOUT).close()
    except OSError as exc:
        raise ConfigError(_unreachable(scheduler, exc)) from None


def _worker_versions() -> dict:
    from fuzzyctl.outputs.provenance import package_versions

    return package_versions()


def execute(payloads: Sequence[dict], on_result: OnResult, *, workers: int | None = None,
            pool: str = "threads", scheduler: str | None = None,
            fn: RunFunction = execute_run) -> dict:
    """Run ``payloads`` (:func:`execute_run`'s plain data) with ``fn`` on one executor;
    ``on_result(record)`` is called in this thread as each run finishes. Returns the
    executor's description (for a manifest).

    Args:
        workers: threads or processes (default: the CPUs this process may use); 0 runs
            them one after the other in this thread (a debugger works).
        pool: "threads" (default: one warm process, the compiled loops release the GIL;
            runs that install MuJoCo's control callback take turns) or "processes"
            ('spawn'ed; a run that kills its process is found and recorded).
        scheduler: a Dask scheduler address: run there instead (``fn`` must be
            :func:`execute_run`).
    """
    if pool not in POOLS:
        raise ConfigError(f"unknown pool {pool!r}; available: {', '.join(POOLS)}")
    if not payloads:
        return {"kind": "none"}
    if scheduler:
        if fn is not execute_run:
            raise ConfigError("a Dask cluster runs fuzzyctl.sweep.run.execute_run only")
        return _run_dask(payloads, on_result, scheduler)
    if workers == 0:
        return _run_inline(payloads, on_result, fn)
    workers = workers or _cpus()
    if pool == "threads":
        return _run_threads(payloads, on_result, workers, fn)
    with tempfile.TemporaryDirectory(prefix="fuzzyctl-sweep-") as markers:
        return _run_pool(payloads, on_result, workers, Path(markers), fn)


# --------------------------------------------------------------------- the sweep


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

    Local runs go to threads of this process by default (:func:`execute`); with
    ``pool="processes"`` they are 'spawn'ed: a script calling this must do so under
    ``if __name__ == "__main__":`` (the workers import the main module).

    Args:
        workers: local threads or processes (default: the CPUs this process may use); 0
            runs in this thread (no pickling; a debugger works).
        scheduler: a Dask scheduler address (``tcp://host:8786``): run there instead.
        limit: run at most this many of the missing runs (the rest stay pending).
        retry_failed: rerun the runs recorded as failed (not the diverged ones).
        pool: "threads" or "processes" (:data:`POOLS`, :func:`execute`); default the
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
        _reach_scheduler(scheduler)  # before anything is written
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
        started = time.perf_counter()
        with bar:
            executor = execute(payloads, on_result, workers=workers,
                               pool=pool or sweep.spec.pool, scheduler=scheduler)
        elapsed = time.perf_counter() - started
        rows = table_rows(sweep, records)
        from fuzzyctl.outputs.export import write_csv

        tables = write_csv(out / "sweep.csv", rows_to_csv(sweep, rows))  # and .parquet
        files = [p.name for p in tables] + write_plots(sweep, rows, out)
        counts = {s: sum(r["status"] == s for r in rows) for s in (*STATUSES, "pending")}
        _write_manifest(sweep, out, counts, executor, elapsed, len(todo), files, argv)
    return SweepResult(out, rows, counts, len(todo), skipped, [*files, "manifest.json"],
                       invalid)


def _cpus() -> int:
    """CPUs this process may use (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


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

