"""Where shipped data folders are: in a wheel, or in the source checkout.

``models/`` (MJCF) and ``experiments/`` (TOML) live at the repository's top level. A wheel
ships them as the data-only packages ``fuzzyctl._models`` and ``fuzzyctl._experiments``
(pyproject maps them); a source checkout or an editable install reads the folders directly.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

CHECKOUT_ROOT = Path(__file__).resolve().parents[2]


def data_dir(package: str, folder: str, pattern: str) -> Path | None:
    """The folder holding ``pattern`` files: package ``package`` first, then ``folder``.

    Returns None when neither exists. A real folder is returned (MuJoCo reads by path).
    """
    spec = importlib.util.find_spec(package)
    locations = spec.submodule_search_locations if spec is not None else None
    for location in locations or ():
        packaged = Path(location)
        if packaged.is_dir() and any(packaged.glob(pattern)):
            return packaged
    checkout = CHECKOUT_ROOT / folder
    # Only trust a folder next to a source tree, never a stray site-packages/<folder>.
    if (CHECKOUT_ROOT / "pyproject.toml").is_file() and checkout.is_dir():
        return checkout
    return None
