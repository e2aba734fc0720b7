"""TOML files and ``section.key=value`` overrides, read into plain data.

``apply_overrides`` edits nested dicts from ``section.key=value`` strings (values parsed
as TOML). ``read_toml`` reads a TOML file and turns every way it can be unreadable into a
:class:`ConfigError` naming the file. Typed dataclasses from that data:
:func:`fuzzyctl.core.data.from_data`.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fuzzyctl.errors import ConfigError


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """Parse TOML ``text`` (from ``where``, named in the error).

    Raises:
        ConfigError: invalid TOML, or nested too deeply for the parser.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(_too_deep(where)) from None


def _too_deep(where: str) -> str:
    return (f"{where}: nested too deeply to read (thousands of levels of arrays or tables); "
            "flatten it")


def read_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read and parse the TOML file ``path``.

    Raises:
        ConfigError: the file cannot be read, is not UTF-8 text, or is not valid TOML.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}: "
                          f"{exc.object[exc.start:exc.start + 1]!r}); save it as UTF-8") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror or exc}") from None
    return parse_toml(text, str(path))


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"afbc.steps.1.k=5"`` -> (["afbc", "steps", "1", "k"], 5); the value is TOML."""
    if "=" not in text:
        raise ConfigError(f"an override must look like section.key=value, got {text!r}")
    key, raw = text.split("=", 1)
    path = key.strip().split(".")
    if not all(part.strip() for part in path):
        raise ConfigError(f"--set {text!r}: the key {key.strip()!r} has an empty part; write "
                          "section.key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is a string
    except RecursionError:
        raise ConfigError(_too_deep(f"--set {key.strip()}")) from None
    return path, value


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Return a copy of ``data`` with each ``path=value`` override set."""
    import copy

    data = copy.deepcopy(data)
    for text in overrides:
        path, value = parse_override(text)
        node: Any = data
        for i, part in enumerate(path):
            if not isinstance(node, list | dict):
                parent = ".".join(path[:i])
                raise ConfigError(
                    f"--set {'.'.join(path)}: {parent} is a value ({node!r}), not a table, so "
                    f"it has no key {part!r}; set {parent}=... itself"
                )
            last = i == len(path) - 1
            if isinstance(node, list):
                index = _index(part, node, path[: i + 1])
                if last:
                    node[index] = value
                else:
                    node = node[index]
            elif last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
    return data


def _index(part: str, node: list, path: list[str]) -> int:
    try:
        index = int(part)
    except ValueError:
        raise ConfigError(f"{'.'.join(path)}: {part!r} must be a list index") from None
    if not 0 <= index < len(node):
        raise ConfigError(f"{'.'.join(path)}: index {index} outside 0..{len(node) - 1}")
    return index

