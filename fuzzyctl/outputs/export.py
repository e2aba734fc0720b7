"""Data out: a trajectory, and any results table, as CSV and (with pyarrow) Parquet.

A trajectory's columns (one row per sample k): ``t``, ``x1 .. xn`` (the plant state),
``y`` (measured output), ``y_m``, ``u``, ``z1 .. zn``, ``adaptive1 .. adaptivep``, and
for MuJoCo runs ``qpos0 ..`` (the full generalised position), ``contacts``, ``limits``,
``actuator_force``. Units are those of the run (``traj.meta["units"]``, see
:mod:`fuzzyctl.analysis.units`; written into the Parquet file's metadata too). A multi-joint run
(``traj.joints``) has one column per joint of each of y, y_m, u and actuator_force, named
``y.<joint>``, ``y_m.<joint>``, ...; its x, z and adaptive columns are the joints' side by
side (``x1, x2`` the first joint's q, q', and so on: the metadata's ``joints`` says where).

CSV is written with Python's shortest round-trip float text (``repr``), so reading it
back gives the same numbers bit for bit. Parquet mirrors a CSV file: pyarrow reads the
CSV (inferring each column's type) and writes it, so the two hold the same table. pyarrow
is the optional extra ``parquet`` (``pip install "fuzzyctl[parquet]"``); without it only
the CSV is written.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import numpy as np

from fuzzyctl.core.io import atomic_path, write_text
from fuzzyctl.sim.trajectory import Trajectory


def parquet_available() -> bool:
    """True when pyarrow (the ``parquet`` extra) is installed."""
    import importlib.util

    return importlib.util.find_spec("pyarrow") is not None


def trajectory_columns(traj: Trajectory) -> dict[str, np.ndarray]:
    """The trajectory as named 1-D columns (the module docstring lists them)."""
    columns: dict[str, np.ndarray] = {"t": np.asarray(traj.t, dtype=float)}

    def matrix(prefix: str, values: np.ndarray | None, start: int = 1) -> None:
        if values is None:
            return
        values = np.asarray(values)
        values = values.reshape(len(traj.t), -1)
        for i in range(values.shape[1]):
            columns[f"{prefix}{i + start}"] = values[:, i]

    names = [j["joint"] for j in traj.joints] if traj.joints is not None else None

    def per_joint(name: str, values: np.ndarray) -> None:
        values = np.asarray(values)
        if names is None:
            columns[name] = values
            return
        values = values.reshape(len(traj.t), len(names))
        for i, joint in enumerate(names):
            columns[f"{name}.{joint}"] = values[:, i]

    matrix("x", traj.x)
    for name in ("y", "y_m", "u"):
        per_joint(name, getattr(traj, name))
    matrix("z", traj.z)
    matrix("adaptive", traj.adaptive)
    matrix("qpos", traj.qpos, start=0)
    for name in ("contacts", "limits"):
        value = getattr(traj, name)
        if value is not None:
            columns[name] = np.asarray(value)
    if traj.actuator_force is not None:
        per_joint("actuator_force", traj.actuator_force)
    return columns


def _text(value: object) -> str:
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, np.integer):
        return str(int(value))
    return "" if value is None else str(value)


def write_trajectory(traj: Trajectory, path: str | os.PathLike) -> list[Path]:
    """``path`` (.csv) and, with pyarrow, the same table beside it as ``.parquet``, each
    written atomically; returns the files written."""
    columns = trajectory_columns(traj)
    names = list(columns)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(names)
    for row in zip(*(columns[n].tolist() for n in names), strict=True):
        writer.writerow([_text(v) for v in row])
    path = write_text(Path(path), buffer.getvalue())
    meta = {"units": traj.meta.get("units"), "success": traj.success, "message": traj.message}
    if traj.joints is not None:
        meta["joints"] = traj.joints
    parquet = csv_to_parquet(path, metadata={"fuzzyctl": json.dumps(meta, default=str)})
    return [path] + ([parquet] if parquet is not None else [])


def write_csv(path: str | os.PathLike, text: str) -> list[Path]:
    """Write the CSV ``text`` to ``path`` and, with pyarrow, its Parquet twin beside it;
    returns the files written (each atomically)."""
    path = write_text(Path(path), text)
    parquet = csv_to_parquet(path)
    return [path] + ([parquet] if parquet is not None else [])


def csv_to_parquet(path: str | os.PathLike, *, metadata: dict[str, str] | None = None
                   ) -> Path | None:
    """The CSV table at ``path`` as Parquet beside it (``.parquet``), atomically; None
    when pyarrow is not installed. Empty cells are nulls; each column's type is inferred
    from the whole column (numbers, booleans, text)."""
    if not parquet_available():
        return None
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    path = Path(path)
    # Every column read whole before its type is chosen: a column that is empty in its
    # first rows (e.g. an error message) stays one type.
    options = pacsv.ConvertOptions(strings_can_be_null=True)
    read = pacsv.ReadOptions(block_size=max(1 << 20, 2 * path.stat().st_size))
    table = pacsv.read_csv(path, read_options=read, convert_options=options)
    columns = []
    for name in table.column_names:
        column = table[name]
        if pa.types.is_null(column.type):  # an all-empty column: text, so it can be unified
            column = column.cast(pa.string())
        columns.append(column)
    table = pa.table(columns, names=table.column_names)
    if metadata:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **metadata})
    target = path.with_suffix(".parquet")
    with atomic_path(target) as tmp:
        pq.write_table(table, tmp)
    return target


def read_table(path: str | os.PathLike) -> dict[str, list]:
    """A CSV or Parquet table written here, as columns of Python values (for tests and
    scripts; pandas users read them with ``pandas.read_csv`` / ``read_parquet``)."""
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pydict()
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    return {name: [row[i] for row in body] for i, name in enumerate(head)}
