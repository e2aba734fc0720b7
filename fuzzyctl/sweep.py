"""Parameter sweeps: many rollouts of one experiment, in parallel, resumable, one table.

A sweep file (TOML) names a base experiment and what to vary::

    experiment = "ex1_pendulum"        # a name from `fuzzyctl list`, or a path (.toml)
    backend = "analytic"               # or "mujoco"
    controllers = ["afbc", "iafc"]     # an axis of its own (default: the experiment's)
    overrides = ["simulation.duration=10.0"]   # applied to every run, before the axes
    heatmap = ["afbc.steps.1.k", "afbc.steps.1.rate_theta"]  # default: first two grid axes
    transient = 5.0                    # s; "max error after transient" starts here

    [grid]                             # the Cartesian product of every axis
    "afbc.steps.1.k" = [2.0, 4.0, 8.0]                 # any config value, as --set takes it
    seed = { keys = ["simulation.seed", "iafc.seed"], values = [0, 1, 2] }  # one axis, 2 keys

    [random]                           # n samples, drawn once (numpy PCG64, ``seed``)
    n = 20
    seed = 0
    "plant_params.pole_mass" = { low = 0.05, high = 0.5 }           # uniform
    "afbc.steps.1.gamma" = { low = 0.1, high = 10.0, log = true }   # log-uniform
    "simulation.mode" = { choices = ["rk4", "zoh"] }

Runs are controllers x grid points x random samples, in that order (the first grid axis
varies slowest). An axis on another controller's section (``afbc.*``, ``iafc.*``,
``ideal.*``) is not applied to that controller's runs, so an AFBC gain grid does not
repeat each IAFC run: the duplicates collapse and the axis column is left empty there.

Each run has a stable id, a hash of everything that decides it (the base experiment's
data, backend, controller, the override strings, ``transient``). Finished runs, whatever
their outcome, are written one JSON file each, atomically, to ``OUT/runs/<id>.json`` by
the process that drives the sweep as results come in: killing a sweep loses only the
runs in flight, and a rerun skips every run whose record exists. A run that raises
(a :class:`ConfigError` from an axis value, a crash in a law) is recorded as ``failed``
with the error; one that leaves its bounds as ``diverged``; the others go on.

At the end: ``OUT/sweep.csv`` (one row per run, in run order; floats written exactly, so
the same sweep gives the same table on a process pool and on Dask; ``wall_time_s`` is the
one column that differs), ``iae_boxplot.png``, ``heatmap.png`` and ``manifest.json``.

Executors: a local process pool (``workers``; 'spawn' processes, because MuJoCo and fork
do not mix well), or a Dask distributed cluster (``scheduler``: its address; dask is only
imported then). Both call the same :func:`execute_run` on plain data. Dask workers must
have the same fuzzyctl installed; they need no shared file system. One sweep per OUT
folder at a time.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import sys
import tempfile
import threading
import time
import tomllib
import traceback
import types
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Union, get_args, get_origin, get_type_hints

from fuzzyctl.config import apply_overrides, from_data, parse_override
from fuzzyctl.errors import ConfigError, FuzzyctlError
from fuzzyctl.io import write_json, write_text

if TYPE_CHECKING:
    import numpy as np

# numpy, fuzzyctl.experiment (and MuJoCo through it) are imported where used, so that
# building the CLI's parser (add_sweep_parser) stays as quick as the rest of fuzzyctl's.

#: Start method of the local worker processes (see the module docstring).
START_METHOD = "spawn"
STATUSES = ("ok", "diverged", "failed")
#: Metric columns of the table, in order (from :func:`fuzzyctl.metrics.compute_metrics`).
METRICS = ("iae", "iae_sum", "max_error_after_transient", "max_control", "t_end")
_FIXED_COLUMNS = ("run", "id", "controller")
_RESULT_COLUMNS = ("status", "error", *METRICS, "wall_time_s")
_RESERVED = {*_FIXED_COLUMNS, *_RESULT_COLUMNS}


# ---------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class GridAxis:
    """One grid axis: every value is set on every key (usually one key, named by it)."""

    name: str
    keys: tuple[str, ...]
    values: tuple[Any, ...]


@dataclass(frozen=True)
class RandomAxis:
    """One sampled axis: uniform in [low, high] (log-uniform with ``log``) or a choice."""

    name: str
    keys: tuple[str, ...]
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple[Any, ...] | None = None

    def __post_init__(self) -> None:
        where = f"random.{self.name}"
        if self.choices is not None:
            if self.low is not None or self.high is not None or self.log:
                raise ConfigError(f"{where}: give either choices or low/high, not both")
            if not self.choices:
                raise ConfigError(f"{where}.choices is empty")
            return
        if self.low is None or self.high is None:
            raise ConfigError(f"{where} needs low and high (uniform) or choices")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ConfigError(f"{where}: need finite low < high, got {self.low}, {self.high}")
        if self.log and self.low <= 0:
            raise ConfigError(f"{where}: log sampling needs low > 0, got {self.low}")

    def draw(self, rng: np.random.Generator) -> Any:
        if self.choices is not None:
            return self.choices[int(rng.integers(len(self.choices)))]
        if self.log:
            return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class _NamedGridAxis:
    keys: tuple[str, ...]
    values: tuple[Any, ...]


@dataclass(frozen=True)
class _RandomAxisTable:
    keys: tuple[str, ...] = ()
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple[Any, ...] | None = None


def _flatten(data: Mapping[str, Any], is_leaf: Callable[[Any], bool], prefix: str = ""):
    """TOML dotted keys (``afbc.steps.1.k = [...]`` unquoted) arrive as nested tables."""
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and not is_leaf(value):
            yield from _flatten(value, is_leaf, f"{name}.")
        else:
            yield name, value


@dataclass(frozen=True)
class Grid:
    """``[grid]``: key -> list of values, or name -> {keys = [...], values = [...]}."""

    axes: tuple[GridAxis, ...] = ()

    @classmethod
    def from_config(cls, data: Mapping[str, Any], *, where: str = "grid") -> Grid:
        axes = []
        for name, value in _flatten(data, lambda v: "values" in v):
            at = f"{where}.{name}"
            if isinstance(value, Mapping):
                named = from_data(_NamedGridAxis, value, where=at)
                keys, values = named.keys, named.values
            elif isinstance(value, list):
                keys, values = (name,), tuple(value)
            else:
                raise ConfigError(f"{at} must be a list of values or a table "
                                  f"{{keys = [...], values = [...]}}, got {value!r}")
            if not values:
                raise ConfigError(f"{at} has no values")
            axes.append(GridAxis(name, keys, values))
        return cls(tuple(axes))


@dataclass(frozen=True)
class RandomSamples:
    """``[random]``: ``n`` samples with ``seed``; every other key is a sampled axis."""

    n: int
    seed: int = 0
    axes: tuple[RandomAxis, ...] = ()

    @classmethod
    def from_config(cls, data: Mapping[str, Any], *, where: str = "random") -> RandomSamples:
        rest = {k: v for k, v in data.items() if k not in ("n", "seed")}
        if "n" not in data:
            raise ConfigError(f"missing required key {where}.n (the number of samples)")
        n, seed = data["n"], data.get("seed", 0)
        for key, value in (("n", n), ("seed", seed)):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{where}.{key} must be an integer, got {value!r}")
        if n < 1:
            raise ConfigError(f"{where}.n must be >= 1, got {n}")
        axes = []
        leaf = {"low", "high", "choices", "keys", "log"}
        for name, value in _flatten(rest, lambda v: bool(set(v) & leaf)):
            at = f"{where}.{name}"
            if not isinstance(value, Mapping):
                raise ConfigError(f"{at} must be a table {{low, high}} or {{choices = [...]}}, "
                                  f"got {value!r}")
            table = from_data(_RandomAxisTable, value, where=at)
            axes.append(RandomAxis(name, table.keys or (name,), table.low, table.high,
                                   table.log, table.choices))
        if not axes:
            raise ConfigError(f"{where} has no axes (keys other than n and seed)")
        return cls(n, seed, tuple(axes))


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file, validated (unknown keys are errors naming them).

    Attributes:
        experiment: base experiment: a name from ``fuzzyctl list`` or a ``.toml`` path
            (relative to the sweep file).
        name: the sweep's name (default: the file's stem).
        backend: "analytic" or "mujoco".
        controllers: the controllers to run (default: the experiment's own).
        overrides: ``section.key=value`` strings applied to every run, before the axes.
        grid, random: the axes (see the module docstring).
        heatmap: two grid axis names (or "controller") for ``heatmap.png``.
        transient: the start (s) of "max error after transient".
    """

    experiment: str
    name: str = ""
    description: str = ""
    backend: Literal["analytic", "mujoco"] = "analytic"
    controllers: tuple[str, ...] = ()
    overrides: tuple[str, ...] = ()
    grid: Grid = field(default_factory=Grid)
    random: RandomSamples | None = None
    heatmap: tuple[str, str] | None = None
    transient: float = 5.0

    def __post_init__(self) -> None:
        from fuzzyctl.experiment import CONTROLLERS

        for c in self.controllers:
            if c not in CONTROLLERS:
                raise ConfigError(f"controllers: unknown controller {c!r}; available: "
                                  f"{', '.join(CONTROLLERS)}")
        if len(set(self.controllers)) != len(self.controllers):
            raise ConfigError(f"controllers has duplicates: {list(self.controllers)}")
        names = [a.name for a in self.axes]
        for name in names:
            if name in _RESERVED:
                raise ConfigError(f"axis name {name!r} is reserved for a table column"
                                  + ("; list controllers in controllers = [...]"
                                     if name == "controller" else ""))
            if names.count(name) > 1:
                raise ConfigError(f"axis {name!r} is given twice (grid and random?)")
        keys = [k for a in self.axes for k in a.keys]
        for key in keys:
            if keys.count(key) > 1:
                raise ConfigError(f"config key {key!r} is set by two axes")
        if self.heatmap is not None:
            allowed = ["controller", *(a.name for a in self.grid.axes)]
            for name in self.heatmap:
                if name not in allowed:
                    raise ConfigError(f"heatmap: {name!r} is not a grid axis; use two of "
                                      f"{', '.join(allowed)}")
            if self.heatmap[0] == self.heatmap[1]:
                raise ConfigError(f"heatmap needs two different axes, got {list(self.heatmap)}")
        if not math.isfinite(self.transient) or self.transient < 0:
            raise ConfigError(f"transient must be finite and >= 0, got {self.transient}")

    @property
    def axes(self) -> tuple[GridAxis | RandomAxis, ...]:
        return self.grid.axes + (self.random.axes if self.random else ())

    @property
    def heatmap_axes(self) -> tuple[str, str] | None:
        """The heat map's two axes: as given, else the first two grid axes (or None)."""
        if self.heatmap is not None:
            return self.heatmap
        names = [a.name for a in self.grid.axes]
        if len(names) >= 2:
            return names[0], names[1]
        if len(names) == 1 and len(self.controllers) > 1:
            return "controller", names[0]
        return None


# ------------------------------------------------------------------- config-key checks


def _unwrap(tp: Any) -> list[Any]:
    if get_origin(tp) in (Union, types.UnionType):
        return [a for a in get_args(tp) if a is not type(None)]
    return [tp]


def check_config_key(key: str, plant: str) -> None:
    """Raise :class:`ConfigError` unless ``key`` (``afbc.steps.1.k``) names a config value
    of an :class:`ExperimentConfig` whose plant is ``plant``."""
    from fuzzyctl.experiment import ExperimentConfig
    from fuzzyctl.plants import PLANTS

    parts = key.split(".")
    candidates: list[Any] = [ExperimentConfig]
    for i, part in enumerate(parts):
        here = ".".join(parts[:i])
        nxt, allowed = [], []
        for tp in (t for c in candidates for t in _unwrap(c)):
            if dataclasses.is_dataclass(tp):
                if hasattr(tp, "from_config"):
                    return  # a custom table (e.g. memberships): checked when the run loads
                hints = get_type_hints(tp)
                names = [f.name for f in dataclasses.fields(tp) if f.init]
                allowed += names
                if part in names:
                    nxt.append(hints[part])
            elif get_origin(tp) is tuple:
                if part.isdigit():
                    args = get_args(tp)
                    if len(args) == 2 and args[1] is Ellipsis:
                        nxt.append(args[0])
                    elif int(part) < len(args):
                        nxt.append(args[int(part)])
                allowed.append("a list index")
            elif tp is dict or get_origin(tp) is dict:
                if here == "plant_params" and plant in PLANTS:
                    names = [f.name for f in dataclasses.fields(PLANTS[plant])]
                    if part not in names:
                        allowed += names
                        break
                return  # a free-form table
        if not nxt:
            prefix = f"{here}." if here else ""
            hint = (f"; allowed keys here: {', '.join(sorted(set(allowed)))}" if allowed
                    else f" ({here} is a single value)")
            raise ConfigError(f"unknown config key {prefix}{part} (in {key!r}){hint}")
        candidates = nxt


# ------------------------------------------------------------------------- expansion


def toml_value(value: Any) -> str:
    """``value`` as a TOML literal, so ``key=<it>`` parses back to ``value`` exactly."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value)
                                                         else ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(v)}"
                               for k, v in value.items()) + "}"
    raise ConfigError(f"cannot write {value!r} ({type(value).__name__}) as a config value")


@dataclass(frozen=True)
class Run:
    """One run of a sweep: a controller and the override strings that make its config."""

    index: int
    id: str
    controller: str
    overrides: tuple[str, ...]
    axes: dict[str, Any]  # axis name -> value (absent where the axis does not apply)


@dataclass(frozen=True)
class Sweep:
    """A loaded sweep: the spec, its base experiment's data and the expanded runs."""

    spec: SweepSpec
    path: Path | None
    experiment_file: Path
    experiment_data: dict
    controllers: tuple[str, ...]
    runs: tuple[Run, ...]
    raw: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.spec.name or (self.path.stem if self.path else "sweep")


def _applies(key: str, controller: str) -> bool:
    from fuzzyctl.experiment import CONTROLLERS

    head = key.split(".", 1)[0]
    return head not in CONTROLLERS or head == controller


def _digest(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _canonical(value: Any) -> str:
    """JSON text that tells 1 from 1.0 and True from 1, and equates NaN with NaN."""
    return json.dumps(value, sort_keys=True, default=str)


def _override(key: str, value: Any, where: str) -> str:
    text = f"{key}={toml_value(value)}"
    parsed = parse_override(text)[1]
    if _canonical(parsed) != _canonical(value):
        raise ConfigError(f"{where}: value {value!r} does not survive as an override "
                          f"({text!r} reads back as {parsed!r})")
    return text


def expand(spec: SweepSpec, experiment_data: Mapping[str, Any],
           controllers: Sequence[str]) -> tuple[Run, ...]:
    """The deterministic list of runs (see the module docstring for the order)."""
    import numpy as np

    grid_points = list(itertools.product(*(a.values for a in spec.grid.axes)))
    samples: list[tuple[Any, ...]] = [()]
    if spec.random is not None:
        rng = np.random.default_rng(spec.random.seed)
        samples = [tuple(a.draw(rng) for a in spec.random.axes) for _ in range(spec.random.n)]
    axes = spec.axes
    base = {"experiment": _digest(experiment_data), "backend": spec.backend,
            "transient": spec.transient}
    runs: list[Run] = []
    seen: set[str] = set()
    for controller in controllers:
        for point in grid_points:
            for sample in samples:
                overrides = [o for o in spec.overrides if _applies(o, controller)]
                values = {}
                for axis, value in zip(axes, point + sample, strict=True):
                    keys = [k for k in axis.keys if _applies(k, controller)]
                    if keys:
                        values[axis.name] = value
                        overrides += [_override(k, value, f"axis {axis.name}") for k in keys]
                run_id = _digest({**base, "controller": controller,
                                  "overrides": overrides})[:16]
                if run_id not in seen:
                    seen.add(run_id)
                    runs.append(Run(len(runs), run_id, controller, tuple(overrides), values))
    return tuple(runs)


def sweeps_dir() -> Path:
    """The folder of the shipped sweep files (``experiments/sweeps``)."""
    from fuzzyctl.experiment import experiments_dir

    return experiments_dir() / "sweeps"


def sweep_path(name_or_path: str | os.PathLike) -> Path:
    path = Path(name_or_path)
    if path.is_file():
        return path
    candidate = sweeps_dir() / f"{name_or_path}.toml"
    if candidate.is_file():
        return candidate
    available = sorted(p.stem for p in sweeps_dir().glob("*.toml"))
    raise ConfigError(f"no sweep file {str(name_or_path)!r} (nor {candidate}); shipped "
                      f"sweeps: {', '.join(available) or 'none'}")


def load_sweep(name_or_path: str | os.PathLike | Mapping[str, Any]) -> Sweep:
    """Read, validate and expand a sweep file (a path, a shipped name, or parsed data).

    Everything that can be checked without running is checked here: keys of the spec and
    of every axis, the base experiment with the base overrides, the controllers. A bad
    axis *value* (k = -1) is not an error here: that run is recorded as failed.
    """
    from fuzzyctl.experiment import ExperimentConfig, experiment_path, read_experiment_data

    if isinstance(name_or_path, Mapping):
        path, raw = None, dict(name_or_path)
    else:
        path = sweep_path(name_or_path)
        try:
            raw = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    try:
        spec = from_data(SweepSpec, raw)
    except ConfigError as exc:
        raise ConfigError(f"{path or 'sweep'}: {exc}") from None
    where = f"{path or 'sweep'}"
    exp = Path(spec.experiment)
    if exp.suffix == ".toml":
        exp = exp if exp.is_absolute() or path is None else path.parent / exp
        if not exp.is_file():
            raise ConfigError(f"{where}: experiment file {exp} does not exist")
    exp = experiment_path(exp if exp.suffix == ".toml" else spec.experiment)
    data = read_experiment_data(exp)
    try:
        config = from_data(ExperimentConfig, apply_overrides(data, spec.overrides))
    except ConfigError as exc:
        raise ConfigError(f"{where}: the base experiment with overrides "
                          f"{list(spec.overrides)} is invalid: {exc}") from None
    controllers = spec.controllers or (config.controller,)
    for c in controllers:
        if c not in config.available_controllers():
            raise ConfigError(f"{where}: controllers: experiment {config.name!r} has no "
                              f"[{c}] table; it has {', '.join(config.available_controllers())}")
    if spec.backend == "mujoco" and config.mujoco is None:
        raise ConfigError(f"{where}: backend = 'mujoco' but experiment {config.name!r} has "
                          "no [mujoco] table")
    for axis in spec.axes:
        section = "grid" if isinstance(axis, GridAxis) else "random"
        for key in axis.keys:
            if key.split(".", 1)[0] == "controller":
                raise ConfigError(f"{where}: {section}.{axis.name}: list controllers in "
                                  "controllers = [...], not as an axis")
            try:
                check_config_key(key, config.plant)
                probe = axis.values[0] if isinstance(axis, GridAxis) else (
                    axis.choices[0] if axis.choices else axis.low)
                apply_overrides(data, [*spec.overrides, _override(key, probe, key)])
            except ConfigError as exc:
                raise ConfigError(f"{where}: {section}.{axis.name}: {exc}") from None
    runs = expand(spec, data, controllers)
    return Sweep(spec, path, exp, data, tuple(controllers), runs, raw)


# ---------------------------------------------------------------------- one run


_MUJOCO_LOCK = threading.Lock()  # MuJoCo's control callback is one per process


def execute_run(payload: Mapping[str, Any]) -> dict:
    """Run one sweep run from plain data; never raises for the run's own errors.

    ``payload``: id, experiment_data, backend, controller, overrides, transient. Returns
    the run's record: status ("ok", "diverged", "failed"), error, metrics, wall time.
    """
    from fuzzyctl.experiment import ExperimentConfig
    from fuzzyctl.metrics import compute_metrics
    from fuzzyctl.runner import rollout

    record = {k: payload[k] for k in ("id", "controller", "backend")}
    record["overrides"] = list(payload["overrides"])
    started = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            config = from_data(ExperimentConfig,
                               apply_overrides(payload["experiment_data"], payload["overrides"]))
            lock = _MUJOCO_LOCK if payload["backend"] == "mujoco" else nullcontext()
            with lock:
                traj = rollout(config, backend=payload["backend"],
                               controller=payload["controller"])
            metrics = compute_metrics(traj, transient=payload["transient"])
        metrics = {k: (None if v is None or not math.isfinite(v) else v)
                   for k, v in metrics.items()}
        metrics["t_end"] = metrics.pop("duration")
        record |= {"status": "ok" if traj.success else "diverged",
                   "error": "" if traj.success else traj.message, "metrics": metrics,
                   "warnings": sorted({str(w.message) for w in caught})[:5]}
    except Exception as exc:  # noqa: BLE001  (recorded, the sweep goes on)
        record |= {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc(), "metrics": {}}
    record["wall_time_s"] = round(time.perf_counter() - started, 4)
    return record


def _failed(payload: Mapping[str, Any], message: str) -> dict:
    return {**{k: payload[k] for k in ("id", "controller", "backend")},
            "overrides": list(payload["overrides"]), "status": "failed", "error": message,
            "metrics": {}, "wall_time_s": None}


# ------------------------------------------------------------------------ executors


OnResult = Callable[[dict], None]


def _run_inline(payloads: Sequence[dict], on_result: OnResult) -> dict:
    for payload in payloads:
        on_result(execute_run(payload))
    return {"kind": "inline"}


RunFunction = Callable[[Mapping[str, Any]], dict]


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
    with Client(scheduler) as client:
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


def _worker_versions() -> dict:
    from fuzzyctl.provenance import package_versions

    return package_versions()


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


def _read_record(path: Path, run: Run) -> dict | None:
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if (record.get("id") != run.id or record.get("overrides") != list(run.overrides)
            or record.get("status") not in STATUSES):
        return None
    return record


def run_sweep(
    sweep: Sweep, out: str | os.PathLike, *, workers: int | None = None,
    scheduler: str | None = None, limit: int | None = None, retry_failed: bool = False,
    progress: bool = True, argv: Sequence[str] | None = None,
) -> SweepResult:
    """Run the sweep's missing runs, then write the table, plots and manifest under ``out``.

    Local workers are 'spawn'ed: a script calling this must do so under
    ``if __name__ == "__main__":`` (the workers import the main module).

    Args:
        workers: local processes (default: the CPUs this process may use); 0 runs in
            this process (no pickling; a debugger works).
        scheduler: a Dask scheduler address (``tcp://host:8786``): run there instead.
        limit: run at most this many of the missing runs (the rest stay pending).
        retry_failed: rerun the runs recorded as failed (not the diverged ones).
    """
    from fuzzyctl.progress import progress_bar

    out = Path(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    for stale in runs_dir.glob(".*.tmp"):  # a write cut short by a kill (io.atomic_path)
        stale.unlink(missing_ok=True)
    if workers is not None and workers < 0:
        raise ConfigError(f"workers must be >= 0, got {workers}")
    if limit is not None and limit < 0:
        raise ConfigError(f"limit must be >= 0, got {limit}")
    records: dict[str, dict] = {}
    for run in sweep.runs:
        record = _read_record(runs_dir / f"{run.id}.json", run)
        if record is not None and not (retry_failed and record["status"] == "failed"):
            records[run.id] = record
    skipped = len(records)
    todo = [r for r in sweep.runs if r.id not in records]
    todo = todo[:limit] if limit is not None else todo
    payloads = [{"id": r.id, "experiment_data": sweep.experiment_data,
                 "backend": sweep.spec.backend, "controller": r.controller,
                 "overrides": list(r.overrides), "transient": sweep.spec.transient}
                for r in todo]
    bar = progress_bar(total=len(todo), desc=f"sweep {sweep.name}", enabled=progress,
                       unit="run")
    failures = 0

    def on_result(record: dict) -> None:
        nonlocal failures
        write_json(runs_dir / f"{record['id']}.json", record)
        records[record["id"]] = record
        failures += record["status"] != "ok"
        bar.set_postfix_str(f"{failures} not ok", refresh=False)
        bar.update()

    executor: dict = {"kind": "none"}
    started = time.perf_counter()
    with bar:
        if payloads and scheduler:
            executor = _run_dask(payloads, on_result, scheduler)
        elif payloads and workers == 0:
            executor = _run_inline(payloads, on_result)
        elif payloads:
            with tempfile.TemporaryDirectory(prefix="fuzzyctl-sweep-") as markers:
                executor = _run_pool(payloads, on_result, workers or _cpus(), Path(markers))
    elapsed = time.perf_counter() - started
    rows = table_rows(sweep, records)
    write_text(out / "sweep.csv", rows_to_csv(sweep, rows))
    files = ["sweep.csv", *_write_plots(sweep, rows, out)]
    counts = {s: sum(r["status"] == s for r in rows) for s in (*STATUSES, "pending")}
    _write_manifest(sweep, out, counts, executor, elapsed, len(todo), files, argv)
    return SweepResult(out, rows, counts, len(todo), skipped, [*files, "manifest.json"])


def _cpus() -> int:
    """CPUs this process may use (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _write_manifest(sweep: Sweep, out: Path, counts: dict, executor: dict, elapsed: float,
                    executed: int, files: list[str], argv: Sequence[str] | None) -> None:
    from fuzzyctl.provenance import DEFAULT_PACKAGES, run_metadata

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
    return [*_FIXED_COLUMNS, *(a.name for a in sweep.spec.axes), *_RESULT_COLUMNS]


def table_rows(sweep: Sweep, records: Mapping[str, dict]) -> list[dict]:
    """One row per run, in run order; runs without a record are ``pending``."""
    rows = []
    for run in sweep.runs:
        record = records.get(run.id)
        row: dict[str, Any] = {"run": run.index, "id": run.id, "controller": run.controller}
        row |= {a.name: run.axes.get(a.name) for a in sweep.spec.axes}
        if record is None:
            row |= {"status": "pending", "error": ""}
        else:
            metrics = record.get("metrics") or {}
            row |= {"status": record["status"], "error": record.get("error", ""),
                    "wall_time_s": record.get("wall_time_s")}
            row |= {m: metrics.get(m) for m in METRICS}
        rows.append(row)
    return rows


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | tuple | Mapping):
        return toml_value(value)
    return str(value)


def rows_to_csv(sweep: Sweep, rows: Iterable[Mapping[str, Any]]) -> str:
    """The table as CSV text; floats exact (``repr``), empty where not applicable."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    columns = table_columns(sweep)
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])
    return buffer.getvalue()


# ------------------------------------------------------------------------ the plots


def _write_plots(sweep: Sweep, rows: list[dict], out: Path) -> list[str]:
    from fuzzyctl.plots import save_figure

    files = []
    if any(r["status"] != "pending" for r in rows):
        save_figure(plot_iae_boxplot(sweep, rows), out / "iae_boxplot.png")
        files.append("iae_boxplot.png")
        pair = sweep.spec.heatmap_axes
        fig = plot_heatmap(sweep, rows, pair) if pair else None
        if fig is not None:
            save_figure(fig, out / "heatmap.png")
            files.append("heatmap.png")
    return files


def plot_iae_boxplot(sweep: Sweep, rows: Sequence[Mapping[str, Any]]):
    """IAE of the completed runs per controller; diverged and failed runs are counted."""
    import numpy as np

    from fuzzyctl.plots import new_figure

    fig, axes = new_figure(1, 1, width=max(4.0, 1.6 * len(sweep.controllers) + 2),
                           row_height=4.0)
    ax = axes[0, 0]
    data, labels = [], []
    for c in sweep.controllers:
        mine = [r for r in rows if r["controller"] == c]
        iae = [r["iae"] for r in mine if r["status"] == "ok" and r.get("iae") is not None]
        bad = {s: sum(r["status"] == s for r in mine) for s in ("diverged", "failed")}
        data.append(iae)
        note = ", ".join(f"{n} {s}" for s, n in bad.items() if n)
        labels.append(f"{c}\n{len(iae)} ok" + (f"\n{note}" if note else ""))
    ax.boxplot(data, tick_labels=labels, showfliers=False)
    rng = np.random.default_rng(0)
    for i, values in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.12, 0.12, len(values)), values, ".", color="C0",
                alpha=0.6)
    flat = [v for d in data for v in d]
    if flat and min(flat) > 0 and max(flat) / min(flat) > 50:
        ax.set_yscale("log")
    ax.set_ylabel(r"IAE $\int |x_1 - y_m|\,dt$")
    ax.set_title(f"{sweep.name}: IAE per controller ({sweep.spec.backend}; completed runs)",
                 fontsize=10)
    return fig


def plot_heatmap(sweep: Sweep, rows: Sequence[Mapping[str, Any]], pair: tuple[str, str]):
    """Mean IAE of the completed runs in each cell of two axes (one panel per controller
    unless "controller" is one of them); cells with diverged or failed runs say how many,
    cells with none completed are grey. None if no run has both axes."""
    import matplotlib
    import numpy as np
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.patches import Rectangle

    from fuzzyctl.plots import new_figure

    a_name, b_name = pair

    def axis_values(name: str) -> list[Any]:
        if name == "controller":
            return list(sweep.controllers)
        return list(next(a for a in sweep.spec.grid.axes if a.name == name).values)

    def value(row: Mapping[str, Any], name: str) -> Any:
        return row["controller"] if name == "controller" else row.get(name)

    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="lightgrey")
    a_vals, b_vals = axis_values(a_name), axis_values(b_name)
    a_idx = {_cell(v): i for i, v in enumerate(a_vals)}
    b_idx = {_cell(v): i for i, v in enumerate(b_vals)}
    by_panel: dict[str, list] = {}
    for row in rows:
        if value(row, a_name) is None or value(row, b_name) is None:
            continue
        panel = "all" if "controller" in pair else row["controller"]
        by_panel.setdefault(panel, []).append(row)
    if not by_panel:
        return None
    fig, axes = new_figure(1, len(by_panel), width=max(4.5, 0.9 * len(a_vals) + 2.5),
                           row_height=max(3.5, 0.6 * len(b_vals) + 1.5), sharex=False)
    for ax, (panel, panel_rows) in zip(axes[0], by_panel.items(), strict=True):
        cells: dict[tuple[int, int], list] = {}
        for row in panel_rows:
            key = (b_idx[_cell(value(row, b_name))], a_idx[_cell(value(row, a_name))])
            cells.setdefault(key, []).append(row)
        mean = np.full((len(b_vals), len(a_vals)), np.nan)
        for (i, j), members in cells.items():
            iae = [r["iae"] for r in members if r["status"] == "ok" and r["iae"] is not None]
            if iae:
                mean[i, j] = float(np.mean(iae))
        finite = mean[np.isfinite(mean)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        norm = LogNorm(lo, hi) if lo > 0 and hi / lo > 20 else Normalize(lo, hi)
        image = ax.imshow(np.ma.masked_invalid(mean), origin="lower", aspect="auto",
                          cmap=cmap, norm=norm)
        for (i, j), members in cells.items():
            n = len(members)
            bad = {s: sum(r["status"] == s for r in members) for s in ("diverged", "failed")}
            pending = sum(r["status"] == "pending" for r in members)
            lines = [f"{mean[i, j]:.3g}"] if np.isfinite(mean[i, j]) else []
            lines += [f"{k}/{n} {s}" for s, k in bad.items() if k]
            lines += [f"{pending}/{n} pending"] if pending else []
            ax.text(j, i, "\n".join(lines), ha="center", va="center", fontsize=7,
                    color="black" if not np.isfinite(mean[i, j]) else "white")
            if bad["diverged"] or bad["failed"]:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//",
                                       edgecolor="tab:red", linewidth=1.2))
        ax.set_xticks(range(len(a_vals)), [_label(v) for v in a_vals], fontsize=8)
        ax.set_yticks(range(len(b_vals)), [_label(v) for v in b_vals], fontsize=8)
        ax.set_xlabel(a_name)
        ax.set_ylabel(b_name)
        ax.set_title(f"{panel}: mean IAE" if panel != "all" else "mean IAE", fontsize=10)
        fig.colorbar(image, ax=ax, shrink=0.85)
    fig.suptitle(f"{sweep.name} ({sweep.spec.backend})\nred hatch: some runs diverged or "
                 "failed; grey: none completed", fontsize=9)
    return fig


def _label(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else _cell(value)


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
                   help="local worker processes (default: all CPUs; 0 = in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS (e.g. tcp://host:8786) instead "
                   "of local processes; needs dask[distributed]")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="run at most N of the missing runs, then write the table")
    p.add_argument("--retry-failed", action="store_true",
                   help="rerun the runs recorded as failed (diverged runs are kept)")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """``fuzzyctl sweep``: run, then print the counts and where the table is."""
    sweep = load_sweep(args.sweep_file)
    print(f"sweep {sweep.name}: {len(sweep.runs)} runs ({', '.join(sweep.controllers)} on "
          f"{sweep.spec.backend}) -> {args.out}")
    result = run_sweep(sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                       limit=args.limit, retry_failed=args.retry_failed, argv=sys.argv)
    c = result.counts
    print(f"  ran {result.executed}, skipped {result.skipped} already done: {c['ok']} ok, "
          f"{c['diverged']} diverged, {c['failed']} failed, {c['pending']} pending")
    failed = [row for row in result.rows if row["status"] == "failed"]
    for row in failed[:10]:
        print(f"  failed {row['id']}: {row['error']}")
    if len(failed) > 10:
        print(f"  ... and {len(failed) - 10} more (see the error column)")
    print(f"  table: {result.out / 'sweep.csv'}")
    return 1 if c["failed"] else 0


def main(argv: list[str] | None = None) -> int:
    """``python -m fuzzyctl.sweep FILE --out DIR ...`` (the same as ``fuzzyctl sweep``)."""
    parser = argparse.ArgumentParser(prog="fuzzyctl")
    sub = parser.add_subparsers(dest="command", required=True)
    add_sweep_parser(sub)
    args = parser.parse_args(["sweep", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.func(args)
    except FuzzyctlError as exc:
        print(f"fuzzyctl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
