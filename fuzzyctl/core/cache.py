"""numba's on-disk cache, invalidated when ANY compiled source of fuzzyctl changes.

numba checks only the file that defines a cached function: a kernel compiled into a loop
(the law inside :mod:`fuzzyctl.sim.mujoco`'s loop, say) would otherwise be loaded from the
cache after its own file changed, and a broken formula would go unseen. Here the stamp of
every function defined in the compiled subpackages (core, laws, plants, sim) is the
content hash of all their sources together, so one change recompiles them all.

A law of your own (:class:`fuzzyctl.laws.kernel.CompiledLaw`) is compiled into an entry
of its own (:func:`fuzzyctl.laws.abi.user_entry`) whose name carries a hash of the law's
source, so it is saved too and an edited law compiles anew (numba does not see an edit in
a function the law calls from another file: change the law's own source, or clear the
cache). What is never saved is a function taking a compiled function as an argument:
numba knows that function by its address in this process only.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

from numba.core import caching, types

PACKAGE = Path(__file__).resolve().parents[1]
#: the subpackages whose functions numba compiles (and may inline into one another)
COMPILED = ("core", "laws", "plants", "sim")


@cache
def sources_stamp() -> str:
    """sha256 of every .py file under :data:`COMPILED` (paths and contents)."""
    digest = hashlib.sha256()
    for sub in COMPILED:
        for path in sorted((PACKAGE / sub).rglob("*.py")):
            digest.update(str(path.relative_to(PACKAGE)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _compiled_source(py_file: str) -> bool:
    try:
        relative = Path(py_file).resolve().relative_to(PACKAGE)
    except ValueError:
        return False
    return relative.parts[0] in COMPILED


class _PackageStamp:
    """Mixin: the numba locator's own stamp plus :func:`sources_stamp`, for our files."""

    def get_source_stamp(self):
        return super().get_source_stamp(), sources_stamp()

    @classmethod
    def from_function(cls, py_func, py_file):
        if not _compiled_source(py_file):
            return None
        return super().from_function(py_func, py_file)


class UserProvidedLocator(_PackageStamp, caching.UserProvidedCacheLocator):
    """NUMBA_CACHE_DIR, when set."""


class InTreeLocator(_PackageStamp, caching.InTreeCacheLocator):
    """__pycache__ beside the source (a writable checkout or install)."""


class UserWideLocator(_PackageStamp, caching.UserWideCacheLocator):
    """The user's cache folder (a read-only install)."""


def names_a_function(typ) -> bool:
    """Does a numba type hold a compiled function (a Dispatcher), inside tuples too?"""
    if isinstance(typ, types.Dispatcher):
        return True
    return isinstance(typ, types.BaseTuple) and any(names_a_function(t) for t in typ.types)


def _check_cachable(self, cres) -> bool:
    if any(names_a_function(t) for t in cres.signature.args):
        return False
    return _check_cachable.numba(self, cres)


def install() -> None:
    """Put the package-stamped locators first in numba's list, and keep the loops of a law
    of your own off the disk (once)."""
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # numba < 0.62
    classes = impl._locator_classes
    if InTreeLocator not in classes:
        classes[:0] = [UserProvidedLocator, InTreeLocator, UserWideLocator]
    results = caching.CompileResultCacheImpl
    if results.check_cachable is not _check_cachable:
        _check_cachable.numba = results.check_cachable
        results.check_cachable = _check_cachable
