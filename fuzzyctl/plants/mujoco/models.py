"""The one loader of the packaged MJCF models, and name-to-index helpers.

The XML files live in the repository's top-level ``models/`` folder. A wheel ships them as
the data-only package ``fuzzyctl._models`` (pyproject maps that package to ``models/``); a
source checkout or an editable install reads the folder directly. Models are named by file
stem: ``load_model("cartpole")`` reads ``cartpole.xml``. Anything else containing a path
separator or ending in ``.xml`` is read as a path.

A path may start with ``pkg://PACKAGE/``: the rest is read inside the installed package
``PACKAGE``, found with :func:`importlib.util.find_spec` (not imported), so that an
experiment file can name a model shipped by another package without a site-packages path:
``pkg://dm_control/suite/cartpole.xml`` is ``cartpole.xml`` in the folder of the installed
``dm_control/suite``. The XML's own ``<include file="./common/...">`` files then resolve
next to it, as MuJoCo always resolves them.

MuJoCo names are resolved here, once (``joint_id``, ``actuator_id``), so that no caller
writes ``qpos[1]``: a wrong name raises :class:`~fuzzyctl.errors.ModelError` listing the
names the model has. ``#k`` names the k-th joint or actuator (0-based, MuJoCo's id), so an
unnamed one can be chosen too: lists show it as ``#k`` (:func:`element_labels`).
"""

from __future__ import annotations

import importlib.util
import os
import re
from pathlib import Path

import mujoco

from fuzzyctl.core.resources import data_dir
from fuzzyctl.errors import ModelError

_RESOURCE_PACKAGE = "fuzzyctl._models"
PACKAGE_SCHEME = "pkg://"
"""Prefix of a model path inside an installed package: ``pkg://dm_control/suite/x.xml``."""


def _models_dir() -> Path:
    """The folder holding the packaged ``*.xml`` files (wheel first, then the checkout)."""
    found = data_dir(_RESOURCE_PACKAGE, "models", "*.xml")
    if found is None:
        raise ModelError(
            f"cannot find fuzzyctl's MJCF models: no package {_RESOURCE_PACKAGE!r} with XML "
            "files and no source checkout folder models/; reinstall fuzzyctl (the wheel must "
            "include models/*.xml) or pass a path to the XML file"
        )
    return found


def available_models() -> list[str]:
    """Names of the packaged models (file stems of ``models/*.xml``), sorted."""
    return sorted(path.stem for path in _models_dir().glob("*.xml"))


def model_path(name: str | os.PathLike[str]) -> Path:
    """Path of a packaged model given its name (``"cartpole"``), of an existing XML file, or
    of one inside an installed package (``"pkg://dm_control/suite/cartpole.xml"``).

    Raises:
        ModelError: the name is not a packaged model (the message lists those that are), the
            path does not exist, or the ``pkg://`` package is not installed.
    """
    text = os.fspath(name)
    if text.startswith(PACKAGE_SCHEME):
        return package_path(text)
    if is_model_path(name):
        path = Path(text).expanduser()
        if not path.is_file():
            raise ModelError(
                f"no MJCF file at {path}; give an existing path or one of the packaged "
                f"models {available_models()}"
            )
        return path
    path = _models_dir() / f"{text}.xml"
    if not path.is_file():
        raise ModelError(
            f"unknown model {text!r}: available models are {available_models()} "
            f"(looked for {path}); or pass a path to an MJCF file"
        )
    return path


def is_model_path(name: str | os.PathLike[str]) -> bool:
    """Whether ``name`` is read as a path (``pkg://...``, ``*.xml``, or with a separator)
    rather than as the name of a packaged model."""
    text = os.fspath(name)
    separators = {os.sep, os.altsep} - {None}
    return (isinstance(name, os.PathLike) or text.startswith(PACKAGE_SCHEME)
            or text.endswith(".xml") or bool(separators & set(text)))


def package_path(url: str) -> Path:
    """The file that ``pkg://PACKAGE/REST`` names: REST inside installed package PACKAGE.

    Raises:
        ModelError: not of that form, the package is not installed, or the file is missing.
    """
    rest = url[len(PACKAGE_SCHEME):] if url.startswith(PACKAGE_SCHEME) else ""
    package, _, inner = rest.partition("/")
    if not package or not inner or "." in package:
        raise ModelError(
            f"{url!r}: a package path looks like {PACKAGE_SCHEME}PACKAGE/path/in/it.xml "
            f"(PACKAGE a top-level import name, e.g. {PACKAGE_SCHEME}dm_control/suite/"
            "cartpole.xml)"
        )
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    locations = list(spec.submodule_search_locations or ()) if spec is not None else []
    if not locations:
        raise ModelError(
            f"{url!r}: no installed package {package!r} (importlib.util.find_spec found "
            "no package folder); install it, or give the model as a file path"
        )
    for location in locations:
        path = Path(location) / inner
        if path.is_file():
            return path
    raise ModelError(f"{url!r}: no MJCF file at {Path(locations[0]) / inner}")


def load_spec(name_or_path: str | os.PathLike[str]) -> mujoco.MjSpec:
    """Parse a packaged model (by name) or an MJCF file into an editable ``mujoco.MjSpec``.

    Use this to make variants (e.g. :func:`fuzzyctl.plants.motor.add_dcmotor`), then ``compile()``.
    Note that compiling raises while a Python ``mjcb_control`` callback is installed.
    """
    path = model_path(name_or_path)
    try:
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as error:
        raise ModelError(f"MuJoCo cannot parse {path}: {error}") from error


def load_model(name_or_path: str | os.PathLike[str]) -> mujoco.MjModel:
    """Compile a packaged model (by name) or an MJCF file into a ``mujoco.MjModel``."""
    path = model_path(name_or_path)
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as error:
        raise ModelError(f"MuJoCo cannot compile {path}: {error}") from error


_INDEX = re.compile(r"#(\d+)")


def element_labels(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    """How each of the ``count`` elements of type ``obj`` is addressed: its name, or
    ``#k`` (its index) when it has none."""
    return [element_label(model, obj, i) for i in range(count)]


def element_label(model: mujoco.MjModel, obj: mujoco.mjtObj, index: int) -> str:
    """The name of element ``index`` of type ``obj``, or ``#index`` when it has none."""
    return mujoco.mj_id2name(model, obj, index) or f"#{index}"


def _resolve(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int, kind: str, name: str) -> int:
    index = mujoco.mj_name2id(model, obj, name)
    if index >= 0:
        return index
    if count == 0:
        raise ModelError(f"model has no {kind}s at all, so none named {name!r}; add one")
    labels = element_labels(model, obj, count)
    by_index = _INDEX.fullmatch(name.strip())
    if by_index is not None:
        index = int(by_index.group(1))
        if index < count:
            return index
        raise ModelError(f"model has no {kind} {name!r}: it has {count} {kind}s, #0.."
                         f"#{count - 1} ({labels})")
    raise ModelError(
        f"model has no {kind} named {name!r}; its {kind}s are {labels} (name one, or give "
        f"'#k' for the k-th)"
    )


def joint_id(model: mujoco.MjModel, name: str) -> int:
    """Index of joint ``name`` (use ``model.jnt_qposadr`` / ``jnt_dofadr`` for qpos / qvel).

    Raises:
        ModelError: no such joint; the message lists the model's joints.
    """
    return _resolve(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt, "joint", name)


def actuator_id(model: mujoco.MjModel, name: str) -> int:
    """Index of actuator ``name``; its first ``data.ctrl`` slot is ``model.actuator_ctrladr[id]``
    (the same number when every actuator has one input, as in the packaged models).

    Raises:
        ModelError: no such actuator; the message lists the model's actuators.
    """
    return _resolve(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu, "actuator", name)
