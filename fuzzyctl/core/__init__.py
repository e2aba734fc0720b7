"""The maths every law and plant is built from: jets, fuzzy bases, reference signals.

Importing it installs the cache locators of :mod:`fuzzyctl.core.cache` before any
function here or in laws/, plants/, sim/ is compiled (each of those imports core first).
"""

from fuzzyctl.core import cache as _cache

_cache.install()
