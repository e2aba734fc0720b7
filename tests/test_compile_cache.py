"""numba's disk cache is invalidated by a change in any compiled source, not only the
function's own file (fuzzyctl.core.cache)."""

from __future__ import annotations

import shutil

from fuzzyctl.core import cache
from fuzzyctl.sim.mujoco import compiled


def test_compiled_loops_use_the_package_stamp():
    locator = compiled._COMPILED._cache._impl.locator
    assert isinstance(locator, (cache.InTreeLocator, cache.UserWideLocator,
                                cache.UserProvidedLocator))
    assert locator.get_source_stamp()[1] == cache.sources_stamp()


def test_the_stamp_changes_with_a_callee_in_another_file(tmp_path, monkeypatch):
    copy = tmp_path / "fuzzyctl"
    shutil.copytree(cache.PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(cache, "PACKAGE", copy)
    cache.sources_stamp.cache_clear()
    try:
        before = cache.sources_stamp()
        loop = copy / "sim" / "loop.py"
        text = loop.read_text()
        swapped = text.replace("U, TORQUE, TORQUE_NEXT, FORCE = 0, 1, 2, 3",
                               "U, TORQUE, TORQUE_NEXT, FORCE = 0, 2, 1, 3")
        assert swapped != text  # the held slots' numbering, swapped (a real change)
        loop.write_text(swapped)
        cache.sources_stamp.cache_clear()
        assert cache.sources_stamp() != before
        cli = copy / "cli.py"  # not compiled: no recompile for it
        cache.sources_stamp.cache_clear()
        stamp = cache.sources_stamp()
        cli.write_text(cli.read_text() + "\n# comment\n")
        cache.sources_stamp.cache_clear()
        assert cache.sources_stamp() == stamp
    finally:
        cache.sources_stamp.cache_clear()
