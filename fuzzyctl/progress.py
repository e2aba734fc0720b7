"""Progress bars for long work: shown on a terminal, quiet otherwise."""

from __future__ import annotations

import sys

from tqdm.auto import tqdm


def progress_bar(*, total: int, desc: str, enabled: bool = True, unit: str = "it") -> tqdm:
    """A tqdm bar that disables itself when stderr is not a terminal or when not enabled."""
    show = enabled and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit=unit, disable=not show, leave=False,
                dynamic_ncols=True)
