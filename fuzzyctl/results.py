"""Results folders: ``results/<experiment>/<run-id>/``, created once, never overwritten.

Each run folder holds the resolved config, the seed, package versions and git revision
(``manifest.json``), the trajectory (``trajectory.npz``), metrics (``metrics.json``),
plots (PNG) and, for MuJoCo runs, a video (MP4). Every file is written atomically.
"""

from __future__ import annotations

import datetime
import os
import re
from pathlib import Path

_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def safe_name(text: str) -> str:
    """A file-name-safe version of ``text``."""
    return _SAFE.sub("-", text).strip("-") or "run"


def new_run_dir(root: str | os.PathLike, experiment: str, label: str) -> Path:
    """Create and return a fresh ``root/experiment/<UTC time>-<label>[-k]`` folder.

    The folder is created with ``exist_ok=False``: two runs never share (or overwrite) a
    folder, even when started in the same second.
    """
    base = Path(root) / safe_name(experiment)
    base.mkdir(parents=True, exist_ok=True)
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    stem = f"{stamp}-{safe_name(label)}"
    for k in range(1, 10_000):
        candidate = base / (stem if k == 1 else f"{stem}-{k}")
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise RuntimeError(f"could not create a new run folder under {base}")
