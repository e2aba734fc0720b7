"""Markdown table cells shared by the reports (IAE table, IAFC study, physics table)."""

from __future__ import annotations

import math
from typing import Any


def fmt(value: Any, digits: int = 4) -> str:
    """A number to ``digits`` significant figures; None, NaN and inf as an em dash."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def md_cell(text: Any) -> str:
    """A markdown table cell: pipes escaped, whitespace runs collapsed."""
    return " ".join(str(text).split()).replace("|", "\\|")
