"""The results table: DIR/results.csv and DIR/results.parquet, one row per point.

Columns: `index` and `point` (the point's place in the spec and its id, the name of its
log with --keep-logs), its labels (scenario, a column per grid key under its dotted name,
draw and the random keys, seed), controller, exit_code, exit_reason, then every numeric
`hil inspect --json` metric under its JSON name in the order inspect gives them (`a.b`
inside objects, `a[i]` inside lists). A metric a row lacks (a run that never started, a
metric over no samples, a lap a shorter run did not reach) is null: empty in the CSV.

Floats are written by their shortest round-trip repr, so the CSV holds the exact values.
Lists and mappings given as labels (e.g. a swept plant.disturbance) are JSON text.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

FIRST = ("index", "point")
OUTCOME = ("controller", "exit_code", "exit_reason")
# Host timing, not outcome: it differs between two runs of the same point (docs/sweep.md).
HOST_TIMING = ("compute_us.", "latency_us.")


def columns_of(rows: list[dict[str, Any]], labels: list[str]) -> list[str]:
    """The table's columns: FIRST, the labels, OUTCOME, then metrics in first-seen order."""
    cols = [*FIRST, *labels, *OUTCOME]
    seen = set(cols)
    for row in rows:
        for key in row:
            if key not in seen:
                seen.add(key)
                cols.append(key)
    return cols


def outcome_columns(columns: list[str]) -> list[str]:
    """The columns two runs of the same points must agree on: all but host timing."""
    return [c for c in columns if not c.startswith(HOST_TIMING)]


def _kind(values: list[Any]) -> pa.DataType:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _as(kind: pa.DataType, value: Any) -> Any:
    if value is None:
        return None
    if kind == pa.float64():
        return float(value)
    if kind == pa.string() and not isinstance(value, str):
        return json.dumps(value)
    return value


def to_arrow(rows: list[dict[str, Any]], columns: list[str]) -> pa.Table:
    arrays, fields = [], []
    for col in columns:
        values = [row.get(col) for row in rows]
        kind = _kind(values)
        arrays.append(pa.array([_as(kind, v) for v in values], type=kind))
        fields.append(pa.field(col, kind))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _replace(path: Path, write) -> None:
    """Write to a sibling temporary file, then rename: a kill never leaves half a table."""
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def write_csv(table: pa.Table, path: Path) -> None:
    """`table` as CSV at `path` (replaced whole), floats by their shortest round-trip repr."""
    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(table.column_names)
            for row in zip(*(table.column(c).to_pylist() for c in table.column_names), strict=True):
                writer.writerow([_cell(v) for v in row])

    _replace(path, write)


def write_tables(table: pa.Table, out: Path) -> list[Path]:
    """results.csv and results.parquet in `out`; returns their paths."""
    csv_path, parquet_path = out / "results.csv", out / "results.parquet"
    write_csv(table, csv_path)
    _replace(parquet_path, lambda path: pq.write_table(table, path))
    return [csv_path, parquet_path]
