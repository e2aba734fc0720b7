"""Table cells and files shared by the studies (IAE table, IAFC study, physics table)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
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


def md_row(cells: Iterable[Any]) -> str:
    """One markdown table line from its cells (each through :func:`md_cell`)."""
    return "| " + " | ".join(md_cell(c) for c in cells) + " |"


def md_head(columns: Sequence[str]) -> list[str]:
    """A markdown table's header line and rule (the column titles are written as given)."""
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def finite(value: Any) -> float | None:
    """``value`` as a float, or None when it is None, NaN or infinite (JSON-ready)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def csv_text(rows: Iterable[Mapping[str, Any]], fields: Sequence[str]) -> str:
    """``rows`` as CSV with the columns ``fields`` (other keys ignored, None empty)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fields), extrasaction="ignore",
                            lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return buffer.getvalue()
