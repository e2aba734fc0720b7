"""Run metadata: what produced a result (package versions, git revision, time, platform).

Small and dependency-free so every writer of results (the paper reproduction, a CLI, a
benchmark) can stamp its output the same way::

    from fuzzyctl.outputs.provenance import run_metadata
    write_json(out / "manifest.json", {"metadata": run_metadata(), ...})
"""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

#: The packages whose versions decide a fuzzyctl result.
DEFAULT_PACKAGES = ("fuzzyctl", "numpy", "mujoco", "matplotlib")


def package_versions(names: Sequence[str] = DEFAULT_PACKAGES) -> dict[str, str | None]:
    """Installed version of each package (None when it is not installed)."""
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def source_dir() -> Path:
    """The folder holding the fuzzyctl package (the repository root in a checkout)."""
    return Path(__file__).resolve().parents[2]


def _git(args: Sequence[str], cwd: Path) -> str | None:
    try:
        done = subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_revision(path: str | os.PathLike | None = None) -> str | None:
    """``git rev-parse HEAD`` of the checkout at ``path`` (default: fuzzyctl's own).

    None when git is missing or ``path`` is not in a git work tree (an installed wheel).
    """
    return _git(["rev-parse", "HEAD"], Path(path) if path is not None else source_dir())


def git_dirty(path: str | os.PathLike | None = None) -> bool | None:
    """True when the work tree has uncommitted changes (None when unknown)."""
    status = _git(["status", "--porcelain", "--untracked-files=no"],
                  Path(path) if path is not None else source_dir())
    return None if status is None else bool(status)


def utc_timestamp() -> str:
    """Now, ISO 8601 in UTC, to the second (``2024-05-01T12:00:00+00:00``)."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def run_metadata(*, packages: Sequence[str] = DEFAULT_PACKAGES) -> dict:
    """JSON-ready description of this run's software and time.

    Keys: ``timestamp`` (UTC), ``python``, ``platform``, ``packages`` (name -> version or
    None), ``git`` (``revision`` and ``dirty``, None when not a git checkout).
    """
    return {
        "timestamp": utc_timestamp(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": package_versions(packages),
        "git": {"revision": git_revision(), "dirty": git_dirty()},
    }
