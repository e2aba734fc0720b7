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
    written atomically; returns the files written.

    With pyarrow the text is formatted by Arrow (C++, outside the GIL) and the Parquet
    table built from the same columns, never re-read from the CSV: the same bytes as
    :func:`csv_text` and :func:`csv_to_parquet` of it, several times faster."""
    columns = trajectory_columns(traj)
    meta = {"units": traj.meta.get("units"), "success": traj.success, "message": traj.message}
    if traj.joints is not None:
        meta["joints"] = traj.joints
    metadata = {"fuzzyctl": json.dumps(meta, default=str)}
    path = Path(path)
    if not parquet_available():
        return [write_text(path, csv_text(columns))]
    texts = _arrow_texts(columns)
    if texts is None:  # a column Arrow does not format as Python does: the slow path
        path = write_text(path, csv_text(columns))
        return [path, csv_to_parquet(path, metadata=metadata)]
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        fh.write(_header(columns))
        fh.flush()
        fh.buffer.write(_joined_rows(texts))
    table = _parquet_table(columns)
    if table is None:
        return [path, csv_to_parquet(path, metadata=metadata)]
    return [path, _write_parquet(table, path.with_suffix(".parquet"), metadata)]


def _header(columns: dict[str, np.ndarray]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(list(columns))
    return buffer.getvalue()


def csv_text(columns: dict[str, np.ndarray]) -> str:
    """The columns as CSV text: a header row, then one row per sample, each number in
    Python's shortest round-trip text (``repr``; integers and booleans as ``str``)."""
    names = list(columns)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(names)
    for row in zip(*(columns[n].tolist() for n in names), strict=True):
        writer.writerow([_text(v) for v in row])
    return buffer.getvalue()


def _arrow_texts(columns: dict[str, np.ndarray]) -> list | None:
    """Each column as an Arrow string array holding exactly the text :func:`csv_text`
    writes, or None when a column is of another kind (object, text, complex...).

    Arrow's float-to-text cast gives the same shortest round-trip digits as ``repr`` but
    writes some numbers its own way (``1`` for ``1.0``, ``0.00001`` for ``1e-05``,
    ``1.2e+13`` for ``12000000000000.5``): those (integer-valued, |x| < 1e-4 or >= 1e15,
    not finite, or written with an exponent) are written by ``repr`` instead."""
    import pyarrow as pa
    import pyarrow.compute as pc

    if len({len(v) for v in columns.values()}) > 1:
        return None
    texts = []
    for values in columns.values():
        values = np.asarray(values)
        if values.ndim != 1:
            return None
        if values.dtype.kind == "f":
            values = values.astype(np.float64, copy=False)
            text = pc.cast(pa.array(values), pa.large_string())
            exponent = pc.match_substring(text, "e").to_numpy(zero_copy_only=False)
            with np.errstate(invalid="ignore"):
                size = np.abs(values)
                whole = (values == np.trunc(values)) & (size < 1e15)
                own = exponent | (~whole & ((size < 1e-4) | (size >= 1e15)
                                            | ~np.isfinite(values)))
            whole &= ~exponent
            if whole.any():  # Arrow's "3" (and "-0") is repr's "3.0" ("-0.0")
                point = pc.binary_join_element_wise(text, _large(".0"), _large(""))
                text = pc.if_else(pa.array(whole), point, text)
            where = np.flatnonzero(own)
            if where.size:
                fixed = pa.array([repr(v) for v in values[where].tolist()], pa.large_string())
                text = pc.replace_with_mask(text, pa.array(own), fixed)
        elif values.dtype.kind in "iu":
            text = pc.cast(pa.array(values), pa.large_string())
        elif values.dtype.kind == "b":
            text = pa.array(np.where(values, "True", "False").tolist(), pa.large_string())
        else:
            return None
        texts.append(text)
    return texts


def _large(text: str):
    import pyarrow as pa

    return pa.scalar(text, pa.large_string())


def _joined_rows(texts: list) -> memoryview:
    """The rows' bytes: the columns' texts joined by commas, each row ended by a newline."""
    import pyarrow.compute as pc

    last = pc.binary_join_element_wise(texts[-1], _large("\n"), _large(""))
    rows = pc.binary_join_element_wise(*texts[:-1], last, _large(",")) if len(texts) > 1 \
        else last
    if len(rows) == 0:
        return memoryview(b"")
    offsets = np.frombuffer(rows.buffers()[1], dtype=np.int64)[rows.offset:
                                                                 rows.offset + len(rows) + 1]
    return memoryview(rows.buffers()[2])[int(offsets[0]):int(offsets[-1])]


def _parquet_table(columns: dict[str, np.ndarray]):
    """The Arrow table :func:`csv_to_parquet` reads back from the CSV of ``columns``
    (NaN read as null, integers as int64, an all-empty column as text), built from the
    numbers directly; None for a column whose type the CSV reader might infer otherwise."""
    import pyarrow as pa

    arrays = []
    for values in columns.values():
        values = np.asarray(values)
        kind = values.dtype.kind
        if kind == "f":
            array = pa.array(values.astype(np.float64, copy=False), from_pandas=True)
            if array.null_count == len(array):
                array = pa.nulls(len(array), pa.string())
        elif kind in "iu":
            if values.size and kind == "u" and values.max() > np.iinfo(np.int64).max:
                return None
            array = pa.array(values.astype(np.int64, copy=False))
            if len(array) == 0:
                array = pa.nulls(0, pa.string())
        elif kind == "b":
            array = pa.array(values) if len(values) else pa.nulls(0, pa.string())
        else:
            return None
        arrays.append(array)
    return pa.table(arrays, names=list(columns))


def _write_parquet(table, target: Path, metadata: dict[str, str] | None) -> Path:
    import pyarrow.parquet as pq

    if metadata:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **metadata})
    with atomic_path(target) as tmp:
        pq.write_table(table, tmp)
    return target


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
    return _write_parquet(table, path.with_suffix(".parquet"), metadata)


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
