"""The package's layers: every import inside ``fuzzyctl/`` points down (or sideways), never up.

Bottom to top (a module may import from its own layer or a lower one)::

    errors, core  ->  laws, plants  ->  sim  ->  analysis  ->  config  ->  outputs
                  ->  runner  ->  sweep  ->  studies  ->  envs  ->  cli

``fuzzyctl/__init__.py`` (the lazily imported API) and ``__main__`` may import anything.
Every import counts, at module level or inside a function; only imports under
``if TYPE_CHECKING:`` are left out (they never run: annotations only). ``from fuzzyctl
import __version__`` is allowed anywhere: the package's ``__init__`` is loaded before any
submodule in any case and imports nothing at import time.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "fuzzyctl"

#: Bottom to top; each entry a layer, each a tuple of module prefixes.
LAYERS = (
    ("fuzzyctl.errors", "fuzzyctl.core"),
    ("fuzzyctl.laws", "fuzzyctl.plants"),
    ("fuzzyctl.sim",),
    ("fuzzyctl.analysis",),
    ("fuzzyctl.config",),
    ("fuzzyctl.outputs",),
    ("fuzzyctl.runner",),
    ("fuzzyctl.sweep",),
    ("fuzzyctl.studies",),
    ("fuzzyctl.envs",),
    ("fuzzyctl.cli",),
)
#: May import anything (above every layer).
TOP = ("fuzzyctl", "fuzzyctl.__main__")
#: Names of the package itself that any module may import.
ROOT_CONSTANTS = {"__version__"}


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = list(path.relative_to(package.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer(module: str) -> int | None:
    """The layer index of ``module`` (``len(LAYERS)`` for the top), None if it has none."""
    if module in TOP:
        return len(LAYERS)
    for index, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return index
    return None


def _type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST):
    """Every Import / ImportFrom node, at any depth, except under ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def imported_modules(source: str, module: str, is_package: bool,
                     known: set[str]) -> list[tuple[str, int]]:
    """The fuzzyctl modules ``module`` imports, with their line numbers."""
    out = []
    here = module.split(".") if is_package else module.split(".")[:-1]
    for node in _imports(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names
                    if a.name == "fuzzyctl" or a.name.startswith("fuzzyctl.")]
            continue
        if node.level:
            base = ".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module
                                                                  else []))
        else:
            base = node.module or ""
        if base != "fuzzyctl" and not base.startswith("fuzzyctl."):
            continue
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            if sub in known:
                out.append((sub, node.lineno))  # from fuzzyctl.x import submodule
            elif not (base == "fuzzyctl" and alias.name in ROOT_CONSTANTS):
                out.append((base, node.lineno))
    return out


def upward_imports(package: Path = PACKAGE) -> list[str]:
    files = sorted(package.rglob("*.py"))
    known = {module_name(p, package) for p in files}
    problems = []
    for path in files:
        importer = module_name(path, package)
        mine = layer(importer)
        if mine is None:
            problems.append(f"{importer} is in no layer (add it to tests/test_layers.py LAYERS)")
            continue
        for imported, line in imported_modules(path.read_text(), importer,
                                               path.name == "__init__.py", known):
            theirs = layer(imported)
            if theirs is None or theirs > mine:
                where = f"{path.relative_to(package.parent)}:{line}"
                problems.append(f"{importer} imports {imported} ({where}): "
                                f"{_layer_name(theirs)} is above {_layer_name(mine)}")
    return problems


def _layer_name(index: int | None) -> str:
    if index is None:
        return "no layer"
    if index == len(LAYERS):
        return "the package itself"
    return "/".join(p.removeprefix("fuzzyctl.") for p in LAYERS[index])


def test_every_import_points_down():
    problems = upward_imports()
    assert not problems, "upward imports:\n" + "\n".join(problems)


#: fuzzyctl.sim.mujoco's modules, bottom to top: each imports only those before it.
MUJOCO_MODULES = ("stages", "native", "physics", "plan", "callback_engine", "compiled", "run")


def test_the_mujoco_simulator_s_modules_import_one_way():
    folder = PACKAGE / "sim" / "mujoco"
    on_disk = {p.stem for p in folder.glob("*.py")} - {"__init__"}
    assert on_disk == set(MUJOCO_MODULES), "add the module to MUJOCO_MODULES"
    known = {module_name(p) for p in PACKAGE.rglob("*.py")}
    problems = []
    for index, name in enumerate(MUJOCO_MODULES):
        below = {f"fuzzyctl.sim.mujoco.{m}" for m in MUJOCO_MODULES[:index]}
        module = f"fuzzyctl.sim.mujoco.{name}"
        for imported, line in imported_modules((folder / f"{name}.py").read_text(), module,
                                               False, known):
            if imported.startswith("fuzzyctl.sim.mujoco") and imported not in below:
                problems.append(f"{module} imports {imported} (line {line})")
    assert not problems, "\n".join(problems)


def test_every_layer_exists():
    known = {module_name(p) for p in PACKAGE.rglob("*.py")}
    for prefixes in LAYERS:
        for prefix in prefixes:
            assert prefix in known, f"layer {prefix} names no module"


@pytest.mark.parametrize("source", [
    "from fuzzyctl.runner import rollout\n",                                  # module level
    "def f():\n    from fuzzyctl.studies import figures\n",                   # in a function
    "import fuzzyctl.outputs.plots\n",
    "from fuzzyctl import load_experiment\n",                                 # the lazy API
    "from ..outputs import plots\n",                                          # relative
])
def test_an_upward_import_is_named(tmp_path, source):
    package = tmp_path / "fuzzyctl"
    for name in ("__init__.py", "runner.py", "studies/__init__.py", "studies/figures.py",
                 "outputs/__init__.py", "outputs/plots.py", "sim/__init__.py"):
        (package / name).parent.mkdir(parents=True, exist_ok=True)
        (package / name).write_text("")
    (package / "sim" / "trajectory.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
        "    from fuzzyctl.runner import RunRecord\nfrom fuzzyctl import __version__\n" + source)
    problems = upward_imports(package)
    assert len(problems) == 1 and problems[0].startswith("fuzzyctl.sim.trajectory imports "), \
        problems
    assert "fuzzyctl/sim/trajectory.py:" in problems[0]
