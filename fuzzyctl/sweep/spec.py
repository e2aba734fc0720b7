"""Sweep files: the spec, its checks, and its expansion into runs.

A sweep file (TOML) names a base experiment and what to vary::

    experiment = "ex1_pendulum"        # a name from `fuzzyctl list`, or a path (.toml)
    backend = "analytic"               # or "mujoco"
    controllers = ["afbc", "iafc"]     # an axis of its own (default: the experiment's)
    overrides = ["simulation.duration=10.0"]   # applied to every run, before the axes
    heatmap = ["afbc.steps.1.k", "afbc.steps.1.rate_theta"]  # default: first two grid axes
    transient = 5.0                    # s; judged from here (default: each run's derived one)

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
data, backend, controller, the override strings, ``transient``); :mod:`fuzzyctl.sweep.run`
keys its records by it. :func:`load_sweep` checks everything that can be checked without
running (every key, the base experiment, the controllers); a bad axis *value* is left to
its run, which is then recorded as failed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Union, get_args, get_origin, get_type_hints

from fuzzyctl.config.toml import apply_overrides, parse_override, read_toml
from fuzzyctl.core.data import from_data
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.controllers import absolute, is_spec
from fuzzyctl.laws.registry import law_entry

if TYPE_CHECKING:
    import numpy as np

# numpy and fuzzyctl.config.experiment (and MuJoCo through it) are imported where used, so that
# building the CLI's parser (fuzzyctl.sweep.run.add_sweep_parser) stays quick.

#: Metric columns of the sweep table, in order (from
#: :func:`fuzzyctl.analysis.metrics.compute_metrics`).
METRICS = ("iae", "iae_sum", "max_error_after_transient", "max_control", "t_end")
#: A multi-joint sweep's columns per joint, after the others: ``<metric>.<joint>``
#: (``tracked.<joint>``: that joint's verdict).
JOINT_METRICS = ("iae", "max_control", "tracked")
#: The table's columns before the axis columns, and after them.
FIXED_COLUMNS = ("run", "id", "controller")
RESULT_COLUMNS = ("status", "verdict", "error", *METRICS, "wall_time_s")
_RESERVED = {*FIXED_COLUMNS, *RESULT_COLUMNS}  # no axis may take a column's name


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


#: Local executors of a sweep (:func:`fuzzyctl.sweep.execute.execute`).
Pool = Literal["threads", "processes"]
POOLS: tuple[str, ...] = get_args(Pool)


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file, validated (unknown keys are errors naming them).

    Attributes:
        experiment: base experiment: a name from ``fuzzyctl list`` or a ``.toml`` path
            (relative to the sweep file).
        name: the sweep's name (default: the file's stem).
        backend: "analytic" or "mujoco".
        engine: MuJoCo runs: "compiled", "callback" or unset (compiled where it can run; see
            fuzzyctl.sim.mujoco.ENGINES);
            the same numbers either way, so it is not part of a run's id.
        pool: where local runs go (:data:`POOLS`): "threads" of the sweep's own process
            (the default: warm, the compiled loops release the GIL) or "processes"
            (spawned; a run that kills its process is found and recorded). The same
            numbers either way; ``run_sweep(pool=...)`` overrides it.
        controllers: the controllers to run (default: the experiment's own).
        overrides: ``section.key=value`` strings applied to every run, before the axes.
        grid, random: the axes (see the module docstring).
        heatmap: two grid axis names (or "controller") for ``heatmap.png``.
        transient: the start (s) of "max error after transient" and of the verdict's
            judged window; None (the default): each run's derived one
            (:mod:`fuzzyctl.analysis.judging`).
    """

    experiment: str
    name: str = ""
    description: str = ""
    backend: Literal["analytic", "mujoco"] = "analytic"
    engine: Literal["compiled", "callback"] | None = None
    pool: Pool = "threads"
    controllers: tuple[str, ...] = ()
    overrides: tuple[str, ...] = ()
    grid: Grid = field(default_factory=Grid)
    random: RandomSamples | None = None
    heatmap: tuple[str, str] | None = None
    transient: float | None = None

    def __post_init__(self) -> None:
        from fuzzyctl.laws.controllers import check_name

        for c in self.controllers:  # a plain name may be registered by the experiment's
            if not (isinstance(c, str) and c.isidentifier()):  # laws: checked once loaded
                check_name(c, "controllers")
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
        if self.transient is not None and (not math.isfinite(self.transient)
                                           or self.transient < 0):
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
    from fuzzyctl.config.experiment import ExperimentConfig
    from fuzzyctl.plants.analytic import PLANTS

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


def cell_text(value: Any) -> str:
    """An axis value or metric as table text: floats exact (``repr``), lists and tables as
    TOML, empty for None. The heat map matches axis values by this text too."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | tuple | Mapping):
        return toml_value(value)
    return str(value)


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

    @property
    def joints(self) -> tuple[str, ...]:
        """The joints of a multi-joint base experiment (``mujoco.joints``), else ()."""
        table = self.experiment_data.get("mujoco")
        listed = table.get("joints") if isinstance(table, Mapping) else None
        if not isinstance(listed, list):
            return ()
        return tuple(str(j.get("name", "")) for j in listed if isinstance(j, Mapping))


def controller_path(controller: str, sweep_file: Path | None) -> str:
    """A sweep's controller as its runs load it: a ``file.py:factory`` spec relative to
    the sweep file's folder (the working directory for a sweep given as data)."""
    return absolute(controller, sweep_file.parent if sweep_file else Path.cwd())


def _applies(key: str, controller: str) -> bool:
    """Does an override ``key`` concern ``controller``? A key in a registered law's
    settings table (``afbc.steps.1.k``) concerns that law only."""
    from fuzzyctl.laws.registry import law_tables

    owner = law_tables().get(key.split(".", 1)[0])
    return owner is None or owner == controller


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
    from fuzzyctl.config.experiment import experiments_dir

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


def load_sweep(name_or_path: str | os.PathLike | Mapping[str, Any], *,
               overrides: Sequence[str] = ()) -> Sweep:
    """Read, validate and expand a sweep file (a path, a shipped name, or parsed data);
    ``overrides`` (``fuzzyctl sweep --set``) are added after the file's own base overrides.

    Everything that can be checked without running is checked here: keys of the spec and
    of every axis, the base experiment with the base overrides, the controllers. A bad
    axis *value* (k = -1) is not an error here: that run is recorded as failed.
    """
    from fuzzyctl.config.experiment import ExperimentConfig, experiment_path
    from fuzzyctl.config.spec import designed_data

    if isinstance(name_or_path, Mapping):
        path, raw = None, dict(name_or_path)
    else:
        path = sweep_path(name_or_path)
        raw = read_toml(path)  # not UTF-8, too deep, not TOML: one line each
    if overrides:
        if isinstance(overrides, str):
            overrides = (overrides,)
        raw["overrides"] = [*raw.get("overrides", []), *overrides]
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
    data = designed_data(exp)
    try:
        config = from_data(ExperimentConfig, apply_overrides(data, spec.overrides))
    except ConfigError as exc:
        raise ConfigError(f"{where}: the base experiment with overrides "
                          f"{list(spec.overrides)} is invalid: {exc}") from None
    controllers = spec.controllers or (config.controller,)
    for c in controllers:
        if is_spec(c):  # a law of your own: its factory imported and called once here
            try:
                config.build_controller(controller_path(c, path))
            except ConfigError as exc:
                raise ConfigError(f"{where}: controllers: {exc}") from None
        elif c not in config.available_controllers():
            try:
                entry = law_entry(c)  # the experiment's laws are imported by now
            except ConfigError as exc:
                raise ConfigError(f"{where}: controllers: {exc}") from None
            reason = entry.reason_unavailable(config)
            if entry.builtin or reason is not None:
                raise ConfigError(f"{where}: controllers: {reason or ''} (experiment "
                                  f"{config.name!r} can run "
                                  f"{', '.join(config.available_controllers())})")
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
