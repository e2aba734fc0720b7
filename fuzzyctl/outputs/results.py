"""Results folders: ``results/<experiment>/<run-id>/``, created once, never overwritten.

Each run folder holds the resolved config, the seed, package versions and git revision
(``manifest.json``), the trajectory (``trajectory.npz``), metrics (``metrics.json``),
plots (PNG) and, for MuJoCo runs, a video (MP4). Every file is written atomically.

A folder is complete or visibly not: it is created holding an ``INCOMPLETE`` file, which
is removed last, after ``manifest.json`` is written. A run stopped by Ctrl-C or an error
keeps the file, saying why; one killed outright keeps it as it was made. A folder is
complete when it has ``manifest.json`` and no ``INCOMPLETE`` (:func:`require_complete`).
"""

from __future__ import annotations

import contextlib
import datetime
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fuzzyctl.core.io import writable_dir, write_text
from fuzzyctl.errors import ResultsError

_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")
#: The marker of a run folder whose run has not finished (its text says why).
INCOMPLETE = "INCOMPLETE"


def safe_name(text: str) -> str:
    """A file-name-safe version of ``text``: one path part, never ``.``, ``..`` or hidden
    (leading and trailing dots and dashes go)."""
    return _SAFE.sub("-", text).strip("-.") or "run"


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")


def new_run_dir(root: str | os.PathLike, experiment: str, label: str) -> Path:
    """Create and return a fresh, empty ``root/experiment/<UTC time>-<label>[-k]`` folder
    (:func:`run_folder` marks it incomplete while the run writes it).

    The folder is created with ``exist_ok=False``: two runs never share (or overwrite) a
    folder, even when started in the same second.

    Raises:
        ResultsError: ``root`` is a file or cannot be written to.
    """
    base = writable_dir(writable_dir(root) / safe_name(experiment))
    stem = f"{_now()}-{safe_name(label)}"
    for k in range(1, 10_000):
        candidate = base / (stem if k == 1 else f"{stem}-{k}")
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise ResultsError(f"could not create a new run folder under {base}")


def mark_incomplete(run_dir: Path, reason: str) -> None:
    """(Re)write ``run_dir``'s INCOMPLETE marker with ``reason``."""
    write_text(run_dir / INCOMPLETE, f"this run did not finish: {reason}\n")


@contextlib.contextmanager
def marked_incomplete(folder: Path) -> Iterator[Path]:
    """Mark ``folder`` incomplete for the block: unmarked when it ends normally; Ctrl-C or
    an error leaves the marker saying so, a kill leaves it as it was made."""
    mark_incomplete(folder, f"started at {_now()} by process {os.getpid()}; still running, "
                            "or killed")
    try:
        yield folder
    except KeyboardInterrupt:
        mark_incomplete(folder, f"interrupted (Ctrl-C) at {_now()}")
        raise
    except BaseException as exc:
        mark_incomplete(folder, f"stopped at {_now()} by {type(exc).__name__}: {exc}")
        raise
    (folder / INCOMPLETE).unlink()


@contextlib.contextmanager
def run_folder(root: str | os.PathLike, experiment: str, label: str) -> Iterator[Path]:
    """A :func:`new_run_dir`, :func:`marked_incomplete` while the block writes it."""
    with marked_incomplete(new_run_dir(root, experiment, label)) as run_dir:
        yield run_dir


def require_complete(run_dir: str | os.PathLike) -> Path:
    """``run_dir`` if it is a complete run folder.

    Raises:
        ResultsError: not a folder, marked incomplete, or without ``manifest.json``.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        what = "a file" if run_dir.exists() else "no such folder"
        raise ResultsError(f"{run_dir} is not a run folder ({what}); give a "
                           "results/<experiment>/<run-id> folder")
    marker = run_dir / INCOMPLETE
    if marker.exists():
        try:
            why = marker.read_text(errors="replace").strip()
        except OSError:
            why = "this run did not finish"
        raise ResultsError(f"{run_dir} is incomplete ({why}); run the experiment again")
    if not (run_dir / "manifest.json").exists():
        raise ResultsError(f"{run_dir} is incomplete (no manifest.json: the run did not "
                           "finish, or it is not a run folder); run the experiment again")
    return run_dir


@dataclass(frozen=True)
class SavedRun:
    """A complete run folder read back: its config, trajectory, metrics and manifest."""

    path: Path
    config: Any  # fuzzyctl.config.experiment.ExperimentConfig
    trajectory: Any  # fuzzyctl.sim.trajectory.Trajectory
    metrics: dict
    manifest: dict


def load_run(run_dir: str | os.PathLike) -> SavedRun:
    """Read a complete run folder (``fuzzyctl run``'s): what ``render``, ``compare`` and
    ``view`` start from.

    Raises:
        ResultsError: the folder is not a complete run (:func:`require_complete`), or its
            config.json, trajectory.npz or metrics.json is missing or cannot be read.
    """
    from fuzzyctl.config.experiment import ExperimentConfig
    from fuzzyctl.core.data import from_data
    from fuzzyctl.core.io import read_json
    from fuzzyctl.errors import ConfigError
    from fuzzyctl.sim.trajectory import Trajectory

    run_dir = require_complete(run_dir)
    for name in ("config.json", "trajectory.npz"):
        if not (run_dir / name).exists():
            raise ResultsError(f"{run_dir} is not a run folder: {name} is missing")
    try:
        config = from_data(ExperimentConfig, read_json(run_dir / "config.json"))
    except ResultsError as exc:
        raise ResultsError(f"{exc}: run the experiment again") from None
    except ConfigError as exc:
        raise ResultsError(f"{run_dir / 'config.json'} does not describe an experiment ({exc}); "
                           "run the experiment again") from None
    traj = Trajectory.load(run_dir / "trajectory.npz")
    extra = {}
    for name in ("metrics.json", "manifest.json"):
        try:
            extra[name] = read_json(run_dir / name) if (run_dir / name).exists() else {}
        except ResultsError as exc:
            raise ResultsError(f"{exc}: run the experiment again") from None
    return SavedRun(run_dir, config, traj, extra["metrics.json"], extra["manifest.json"])
