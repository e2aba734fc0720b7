"""Atomic file writes (a reader sees the old file or the complete new one, never a part),
output folders checked before anything is written, and JSON read with a message."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fuzzyctl.errors import ResultsError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are for everyone
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write text atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | os.PathLike, data) -> Path:
    """Write JSON atomically (sorted keys, indented, NaN refused)."""
    return write_text(path, json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n")


def writable_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """Create folder ``path`` (and its parents) if needed and check that files can be
    written in it; nothing is left behind by the check.

    Raises:
        ResultsError: ``path`` is empty, ``path`` (or a parent) is a file, or the folder is
            not writable; the message names ``what`` (the option it came from).
    """
    if isinstance(path, str) and not path.strip():
        raise ResultsError(f"{what} is empty; give a folder (it is created if missing)")
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".fuzzyctl-write-check.")
        os.close(fd)
        os.unlink(probe)
    except FileExistsError:
        raise ResultsError(f"{what} {path} is a file, not a folder; give a folder "
                           "(it is created if missing)") from None
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        if isinstance(exc, NotADirectoryError):
            reason = "a part of it is a file, not a folder"
        raise ResultsError(f"{what} {path}: cannot write there ({reason}); give a folder "
                           "you can write to") from None
    return path


def read_json(path: str | os.PathLike) -> Any:
    """The JSON data in ``path``.

    Raises:
        ResultsError: the file cannot be read, is not UTF-8, or is not valid JSON (the
            message names the file and where it breaks; the caller says what to do).
    """
    path = Path(path)
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise ResultsError(f"cannot read {path} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ResultsError(f"{path} is not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path} is not valid JSON ({exc.msg}: line {exc.lineno} column "
                           f"{exc.colno}); the file is damaged") from None
    except RecursionError:
        raise ResultsError(f"{path} is nested too deeply to read") from None
