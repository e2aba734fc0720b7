"""How a sweep's runs are executed: one run from plain data (:func:`execute_run`), and
many in this process, in threads, in spawned processes or on a Dask cluster
(:func:`execute`). The sweep itself, its table and its CLI: :mod:`fuzzyctl.sweep.run`.
"""

from __future__ import annotations

import math
import os
import tempfile
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

from fuzzyctl.config.toml import apply_overrides
from fuzzyctl.core.data import from_data
from fuzzyctl.errors import ConfigError, FuzzyctlError
from fuzzyctl.sweep.spec import POOLS

#: Start method of the local worker processes (see :mod:`fuzzyctl.sweep.run`).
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


def reach_scheduler(scheduler: str) -> None:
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
            raise ConfigError("a Dask cluster runs fuzzyctl.sweep.execute.execute_run only")
        return _run_dask(payloads, on_result, scheduler)
    if workers == 0:
        return _run_inline(payloads, on_result, fn)
    workers = workers or usable_cpus()
    if pool == "threads":
        return _run_threads(payloads, on_result, workers, fn)
    with tempfile.TemporaryDirectory(prefix="fuzzyctl-sweep-") as markers:
        return _run_pool(payloads, on_result, workers, Path(markers), fn)


def usable_cpus() -> int:
    """CPUs this process may use (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1
