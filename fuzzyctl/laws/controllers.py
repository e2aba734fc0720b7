"""Controllers by name: the built-in laws, or a law of your own.

Wherever a controller is named (``controller = ...`` in an experiment file, ``--controller``,
a sweep's ``controllers = [...]``, ``rollout(config, controller=...)``) it is one of

* a registered law's name (:mod:`fuzzyctl.laws.registry`): the built-in ``"afbc"``,
  ``"iafc"``, ``"ideal"``, or one a file registers (``fuzzyctl.register_law``);
* ``"package.module:factory"``: ``factory`` imported from an importable module;
* ``"path/to/file.py:factory"``: ``factory`` from a Python file (a relative path is read
  relative to the experiment or sweep file that names it, or to the working directory on
  the command line).

The factory is called as ``factory(config, **config.controller_options)`` (the
experiment file's ``[controller_options]`` table, which ``--set controller_options.kp=40``
and sweep axes change) and returns a law with the protocol of
:class:`fuzzyctl.laws.protocol.ControlLaw`; through the API a law object may be passed
instead of a name.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.registry import is_registered, law_entry, law_names

#: What a controller may be given as through the API: a name (above) or a law object.
Controller = Any


def is_spec(name: str) -> bool:
    """Is ``name`` a ``module:factory`` or ``file.py:factory`` spec (not a built-in)?"""
    return isinstance(name, str) and ":" in name and not is_registered(name)


def check_name(name: str, where: str = "") -> None:
    """Refuse a name that is neither a built-in controller nor a spec.

    Raises:
        ConfigError: naming the built-ins and the spec forms (``where``: a prefix).
    """
    prefix = f"{where}: " if where else ""
    if not isinstance(name, str):
        raise ConfigError(f"{prefix}a controller is a name (a string), got "
                          f"{type(name).__name__}")
    if is_registered(name):
        return
    module, _, factory = name.rpartition(":")
    if not (module and factory.isidentifier()):
        raise ConfigError(
            f"{prefix}unknown controller {name!r}; available: {', '.join(law_names())}, or "
            "a law of your own as 'package.module:factory' or 'path/to/file.py:factory'")


def label(controller: Controller) -> str:
    """A short name for folders, titles and tables: the built-in's name, the factory's
    name of a spec, the class name of a law object."""
    if isinstance(controller, str):
        return controller.rpartition(":")[2] if is_spec(controller) else controller
    return type(controller).__name__


def absolute(spec: str, base: Path) -> str:
    """A ``file.py:factory`` spec with its relative path made relative to ``base``."""
    if not is_spec(spec):
        return spec
    module, _, factory = spec.rpartition(":")
    if not module.endswith(".py"):
        return spec
    path = Path(module).expanduser()
    return spec if path.is_absolute() else f"{(base / path).resolve()}:{factory}"


_MODULES: dict[tuple[str, int], Any] = {}
_LOCK = threading.Lock()


def _module_from_file(path: Path) -> Any:
    """The module of a Python file, loaded once per process for each version of the file
    (so its numba functions, and the loops compiled for them, are reused)."""
    if not path.is_file():
        raise ConfigError(f"controller file {path} does not exist; give an existing .py file")
    key = (str(path.resolve()), path.stat().st_mtime_ns)
    with _LOCK:
        if key in _MODULES:
            return _MODULES[key]
        # Under its own name when that is free or is this file (already imported: the
        # same module, and numba's on-disk cache of its functions names that module).
        name = path.stem
        known = sys.modules.get(name)
        if known is not None:
            if getattr(known, "__file__", None) and Path(known.__file__).resolve() == \
                    Path(key[0]):
                _MODULES[key] = known
                return known
            name = f"{name}_{hashlib.sha256(key[0].encode()).hexdigest()[:12]}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # numba and pickle find functions by their module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[name]
            raise ConfigError(f"controller file {path} failed to import: "
                              f"{type(exc).__name__}: {exc}") from exc
        _MODULES[key] = module
        return module


def factory(spec: str) -> Callable[..., Any]:
    """The factory a spec names.

    Raises:
        ConfigError: the module or file cannot be imported, or has no such callable (the
            message lists its callables).
    """
    check_name(spec)
    where, _, name = spec.rpartition(":")
    if where.endswith(".py"):
        module = _module_from_file(Path(where).expanduser())
    else:
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise ConfigError(
                f"controller {spec!r}: cannot import module {where!r} ({exc}); install it, "
                "put its folder on PYTHONPATH, or give a file as 'path/to/file.py:factory'"
            ) from exc
    found = getattr(module, name, None)
    if not callable(found):
        names = sorted(n for n, v in vars(module).items()
                       if callable(v) and not n.startswith("_")
                       and getattr(v, "__module__", None) == module.__name__)
        raise ConfigError(f"controller {spec!r}: {where} has no callable {name!r}; it has: "
                          f"{', '.join(names) or 'none'}")
    return found


def build(spec: str, config: Any) -> Any:
    """``factory(config, **config.controller_options)``, checked against the protocol.

    Raises:
        ConfigError: the factory failed or did not return a law (the message says what
            is missing).
    """
    make = factory(spec)
    options = dict(config.controller_options)
    try:
        law = make(config, **options)
    except (ConfigError, TypeError) as exc:
        raise ConfigError(f"controller {spec!r}: {spec.rpartition(':')[2]}(config"
                          f"{''.join(f', {k}=...' for k in options)}) failed: {exc}") from exc
    check_law(law, f"controller {spec!r}")
    return law


def check_law(law: Any, where: str = "the law") -> None:
    """Refuse an object without the protocol of :class:`~fuzzyctl.laws.protocol.ControlLaw`
    (order, n_adapted, initial_adaptive_state(), a call).

    Raises:
        ConfigError: naming what is missing or of the wrong shape.
    """
    missing = [n for n in ("order", "n_adapted", "initial_adaptive_state")
               if not hasattr(law, n)] + ([] if callable(law) else ["__call__"])
    if missing:
        raise ConfigError(
            f"{where} gave a {type(law).__name__}, which lacks {', '.join(missing)}: a law "
            "has order, n_adapted, initial_adaptive_state() and is called as law(t, x, "
            "adaptive, ref) -> LawOutput(u, adaptive_rate, z) (fuzzyctl.laws.protocol)")
    if not (isinstance(law.order, (int, np.integer)) and law.order >= 1):
        raise ConfigError(f"{where}: order must be an integer >= 1, got {law.order!r}")
    a0 = np.asarray(law.initial_adaptive_state(), dtype=float)
    if a0.ndim != 1:
        raise ConfigError(f"{where}: initial_adaptive_state() must be a 1-D array (empty "
                          f"for a law that adapts nothing), got shape {a0.shape}")


def load_laws(modules: Sequence[str]) -> None:
    """Import each of ``modules`` (an importable module, or a ``.py`` file) so that the
    laws it registers (:func:`fuzzyctl.laws.registry.register_law`) are known; each file
    once per version.

    Raises:
        ConfigError: one cannot be imported.
    """
    for name in modules:
        if not isinstance(name, str) or not name:
            raise ConfigError(f"laws lists modules or .py files, got {name!r}")
        if name.endswith(".py"):
            _module_from_file(Path(name).expanduser())
            continue
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ConfigError(f"laws: cannot import module {name!r} ({exc}); install it, put "
                              "its folder on PYTHONPATH, or give its file as "
                              "'path/to/file.py'") from exc


def build_registered(name: str, config: Any) -> Any:
    """The registered law ``name`` for ``config``: a built-in from its table, a law of your
    own as ``build(config, **config.controller_options)``, checked against the protocol.

    Raises:
        ConfigError: no such law, the experiment cannot run it (saying why), or its build
            failed.
    """
    entry = law_entry(name)
    reason = entry.reason_unavailable(config)
    if reason is not None:
        raise ConfigError(reason)
    if entry.builtin:
        return entry.build(config)
    options = dict(config.controller_options)
    try:
        law = entry.build(config, **options)
    except (ConfigError, TypeError) as exc:
        raise ConfigError(f"controller {name!r}: its build(config"
                          f"{''.join(f', {k}=...' for k in options)}) failed: {exc}") from exc
    if not getattr(config, "multi", False):
        check_law(law, f"controller {name!r}")
    return law
