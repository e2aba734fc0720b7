"""Packaging: the wheel holds every module and data file of the checkout and builds without
a warning; pyproject states ranges that the locks satisfy; a plain install pulls only the
runtime lock.

The wheel is built offline from a copy of the checkout (no index, no build isolation: the
locked setuptools), so the test neither needs the network nor writes into the checkout.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

import fuzzyctl

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
#: Not part of the build: the venv, results, caches, earlier builds.
IGNORED = shutil.ignore_patterns(".git", ".venv", "results", "build", "dist", "*.egg-info",
                                 "__pycache__", ".pytest_cache", ".ruff_cache")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> tuple[Path, str]:
    """The wheel built from a copy of the checkout, and the build's verbose log."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "src"
    shutil.copytree(ROOT, source, ignore=IGNORED)
    # PYTHONDONTWRITEBYTECODE makes distutils print "byte-compiling is disabled" warnings.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "--no-index", "-v", "-w", str(tmp / "dist"), str(source)],
        capture_output=True, text=True, env=env, timeout=300)
    log = done.stdout + done.stderr
    assert done.returncode == 0, log[-3000:]
    (built,) = (tmp / "dist").glob("fuzzyctl-*.whl")
    return built, log


def test_wheel_has_every_module_and_data_file(wheel):
    built, _ = wheel
    names = set(zipfile.ZipFile(built).namelist())
    expected = {p.relative_to(ROOT).as_posix() for p in (ROOT / "fuzzyctl").rglob("*.py")
                if "__pycache__" not in p.parts}
    expected |= {f"fuzzyctl/_models/{p.name}" for p in (ROOT / "models").glob("*.xml")}
    expected |= {"fuzzyctl/_experiments/" + p.relative_to(ROOT / "experiments").as_posix()
                 for p in (ROOT / "experiments").rglob("*.toml")}
    assert {"fuzzyctl/core/taylor.py", "fuzzyctl/_models/cartpole.xml",
            "fuzzyctl/_experiments/robots/dmc_cartpole.toml"} <= expected  # the globs found
    assert sorted(expected - names) == []
    assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".nbi", ".nbc"))]
    version = fuzzyctl.__version__
    assert built.name.startswith(f"fuzzyctl-{version}-")
    assert f"fuzzyctl-{version}.dist-info/licenses/LICENSE" in names


def test_wheel_builds_without_warnings(wheel):
    _, log = wheel
    assert "copying experiments/robots/dmc_cartpole.toml" in log  # the log is the build's
    built_files = ("copying ", "adding '")  # lines naming files, whatever their names
    warnings = [line for line in log.splitlines() if not any(w in line for w in built_files)
                and re.search(r"warn|absent from", line, re.I)]
    assert warnings == []


def test_wheel_metadata_states_ranges_and_license(wheel):
    built, _ = wheel
    with zipfile.ZipFile(built) as archive:
        text = archive.read(f"fuzzyctl-{fuzzyctl.__version__}.dist-info/METADATA").decode()
    requires = [line.split(":", 1)[1].strip() for line in text.splitlines()
                if line.startswith("Requires-Dist:")]
    assert any(r.startswith("mujoco") for r in requires)
    pinned = [r for r in requires if any(s.operator in ("==", "===")
                                         for s in Requirement(r).specifier)]
    assert pinned == []  # ranges, so it installs beside other tools
    assert "License-Expression: MIT" in text
    assert "Copyright (c) 2026 the fuzzyctl developers" in (ROOT / "LICENSE").read_text()


def _lock(name: str) -> dict[str, str]:
    pins = {}
    for line in (ROOT / name).read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            package, version = line.split("==")  # exact pins only
            pins[canonicalize_name(package)] = version.strip()
    return pins


RUNTIME, DEV = _lock("requirements.lock"), _lock("requirements-dev.lock")


def _requirements(extra: str | None = None) -> list[Requirement]:
    listed = PYPROJECT["project"]["optional-dependencies"][extra] if extra else \
        PYPROJECT["project"]["dependencies"]
    out = []
    for text in listed:
        req = Requirement(text)
        if canonicalize_name(req.name) == "fuzzyctl":  # fuzzyctl[dask,bench] in dev
            out += [r for e in sorted(req.extras) for r in _requirements(e)]
        else:
            out.append(req)
    return out


def test_locks_are_disjoint_and_satisfy_the_ranges():
    assert set(RUNTIME) & set(DEV) == set()
    for req in _requirements():
        name = canonicalize_name(req.name)
        assert name in RUNTIME, f"{req} is not in requirements.lock"
        assert req.specifier.contains(RUNTIME[name], prereleases=True), (req, RUNTIME[name])
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert {"dask", "bench", "gym", "control", "dev"} <= set(extras)
    for extra in extras:
        for req in _requirements(extra):
            name = canonicalize_name(req.name)
            version = RUNTIME.get(name) or DEV.get(name)
            assert version is not None, f"{req} ([{extra}]) is in neither lock"
            assert req.specifier.contains(version, prereleases=True), (req, version)


def _closure(requirements: list[Requirement]) -> set[str]:
    """Every distribution that ``requirements`` pull in, read from the installed metadata
    (markers evaluated here, no extras): pip's resolution done again another way."""
    environment = default_environment() | {"extra": ""}
    names: set[str] = set()
    expanded: set[tuple[str, frozenset]] = set()
    todo = [(r, ()) for r in requirements]  # (requirement, extras asked of its parent)
    while todo:
        req, extras = todo.pop()
        name = canonicalize_name(req.name)
        if req.marker is not None and not any(
                req.marker.evaluate(environment | {"extra": e}) for e in (*extras, "")):
            continue
        names.add(name)
        if (name, frozenset(req.extras)) in expanded:
            continue
        expanded.add((name, frozenset(req.extras)))
        for text in metadata.requires(req.name) or ():
            todo.append((Requirement(text), tuple(req.extras)))
    return names


def test_runtime_lock_is_what_a_plain_install_pulls():
    pulled = _closure(_requirements())
    assert {"mujoco", "numba", "scipy", "setuptools"} <= pulled  # scipy, setuptools: dm_control
    assert sorted(pulled - set(RUNTIME)) == []  # nothing a plain install needs is missing
    assert sorted(set(RUNTIME) - pulled) == []  # and nothing it does not need is installed
    assert {"pytest", "ruff", "dask", "distributed", "control", "gymnasium"} <= set(DEV)


def test_dev_lock_is_what_the_dev_extra_adds():
    pulled = _closure(_requirements("dev")) - set(RUNTIME)
    assert sorted(pulled - set(DEV)) == []  # every extra's dependency is locked
    assert sorted(set(DEV) - pulled) == []  # and nothing else


def test_makefile_installs_the_runtime_lock_for_reproduce_and_both_for_test():
    make = subprocess.run(["make", "-n", "-B", "reproduce", "test"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert make.returncode == 0, make.stderr
    lines = make.stdout.splitlines()
    reproduce = next(i for i, line in enumerate(lines) if "fuzzyctl reproduce" in line)
    before = "\n".join(lines[:reproduce])
    assert "-r requirements.lock" in before and "requirements-dev.lock" not in before
    assert "-r requirements-dev.lock" in "\n".join(lines[reproduce:])
