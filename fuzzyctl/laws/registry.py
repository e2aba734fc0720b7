"""Control laws by name: one registry for the built-in laws and yours.

A law module registers its law once, at import: its name, how to build it from an
experiment (``build(config, **options) -> law``), which table of an experiment file holds
its settings, and when an experiment can run it. The law object it builds carries the
rest: its call (:class:`fuzzyctl.laws.protocol.ControlLaw`) and, for the compiled loops,
its kernel (:func:`fuzzyctl.laws.kernel.law_call`). The built-in laws register in their
own modules (:mod:`fuzzyctl.laws.afbc`, :mod:`~fuzzyctl.laws.iafc`,
:mod:`~fuzzyctl.laws.ideal`); a law of your own registers the same way from any file::

    import fuzzyctl

    def build(config, kp=100.0, kd=20.0):
        return PD(kp, kd, order=len(config.x0))

    fuzzyctl.register_law("pd", build, description="PD on the tracking error")

and an experiment file that lists that file (``laws = ["my_laws.py"]``, or an importable
module) runs it as ``controller = "pd"``, in every simulator, sweep and environment, each
process importing the file when it loads the experiment. Installed packages can register
laws through the ``fuzzyctl.laws`` entry-point group (each entry a module to import).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from fuzzyctl.errors import ConfigError


@dataclass(frozen=True)
class LawEntry:
    """A registered law.

    Attributes:
        name: what experiment files, ``--controller`` and sweeps call it.
        build: ``build(config, **options) -> law``: the law for an experiment (its
            ``[controller_options]`` table as keyword arguments for a law of your own).
        table: the experiment-file table that holds its settings (``"afbc"`` for
            ``[afbc]``), or None; a sweep's ``table.key`` axis then belongs to this law.
        available: ``available(config) -> reason or None``: why an experiment cannot
            run it (None: it can); None for always.
        description: one line for ``fuzzyctl list``.
        builtin: shipped with fuzzyctl.
    """

    name: str
    build: Callable[..., Any]
    table: str | None = None
    available: Callable[[Any], str | None] | None = None
    description: str = ""
    builtin: bool = False

    def reason_unavailable(self, config: Any) -> str | None:
        """Why ``config`` cannot run this law, or None."""
        return None if self.available is None else self.available(config)


_LOCK = threading.RLock()
_LAWS: dict[str, LawEntry] = {}
_PLUGINS_LOADED = False
_BUILTIN_NAMES: tuple[str, ...] = ()


def register_law(name: str, build: Callable[..., Any], *, table: str | None = None,
                 available: Callable[[Any], str | None] | None = None,
                 description: str = "", builtin: bool = False) -> LawEntry:
    """Register a law under ``name`` (module docstring); registering the same name again
    with the same build function (a module imported twice) is a no-op.

    Raises:
        ConfigError: a name that is not an identifier, that names another law already,
            or a build that is not callable.
    """
    if not (isinstance(name, str) and name.isidentifier()):
        raise ConfigError(f"a law's name is an identifier (letters, digits, _), got {name!r}")
    if not callable(build):
        raise ConfigError(f"register_law({name!r}): build must be callable, got "
                          f"{type(build).__name__}")
    entry = LawEntry(name, build, table, available, description, builtin)
    with _LOCK:
        known = _LAWS.get(name)
        if known is not None:
            same = (getattr(known.build, "__qualname__", None) == getattr(
                build, "__qualname__", None) and getattr(known.build, "__module__", None)
                == getattr(build, "__module__", None))
            if not same:
                raise ConfigError(f"a law named {name!r} is registered already (by "
                                  f"{known.build.__module__}); choose another name")
        _LAWS[name] = entry
    return entry


def _load_plugins() -> None:
    """Import the modules of the ``fuzzyctl.laws`` entry points (once)."""
    global _PLUGINS_LOADED
    with _LOCK:
        if _PLUGINS_LOADED:
            return
        _PLUGINS_LOADED = True
        for point in entry_points(group="fuzzyctl.laws"):
            try:
                point.load()
            except Exception as exc:  # noqa: BLE001  (a broken plugin names itself)
                raise ConfigError(f"the fuzzyctl.laws entry point {point.name!r} "
                                  f"({point.value}) failed to import: "
                                  f"{type(exc).__name__}: {exc}") from exc


def _builtins() -> None:
    import fuzzyctl.laws.afbc  # noqa: F401  (each registers its law)
    import fuzzyctl.laws.iafc  # noqa: F401
    import fuzzyctl.laws.ideal  # noqa: F401


def law_names() -> tuple[str, ...]:
    """Every registered law's name, the built-ins first."""
    _builtins()
    _load_plugins()
    with _LOCK:
        laws = list(_LAWS.values())
    return tuple(e.name for e in sorted(laws, key=lambda e: not e.builtin))


def builtin_names() -> tuple[str, ...]:
    """The built-in laws' names (one tuple object: ``fuzzyctl.CONTROLLERS``)."""
    global _BUILTIN_NAMES
    _builtins()
    with _LOCK:
        names = tuple(e.name for e in _LAWS.values() if e.builtin)
        if names != _BUILTIN_NAMES:
            _BUILTIN_NAMES = names
        return _BUILTIN_NAMES


def is_registered(name: object) -> bool:
    return isinstance(name, str) and name in law_names()


def law_entry(name: str) -> LawEntry:
    """The law registered as ``name``.

    Raises:
        ConfigError: no such law, listing the registered ones.
    """
    names = law_names()
    with _LOCK:
        entry = _LAWS.get(name)
    if entry is None:
        raise ConfigError(f"unknown controller {name!r}; available: {', '.join(names)}, or "
                          "a law of your own as 'package.module:factory' or "
                          "'path/to/file.py:factory' (or registered with "
                          "fuzzyctl.register_law in a file the experiment lists in laws)")
    return entry


def law_tables() -> dict[str, str]:
    """{settings table: law name} of the registered laws that have one."""
    names = law_names()
    with _LOCK:
        return {e.table: e.name for n in names if (e := _LAWS[n]).table is not None}
