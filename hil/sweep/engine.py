"""A sweep from points to tables: skip what DIR/runs.jsonl already holds, run the rest on an
executor, journal each row as it arrives, then write the tables and the summary.

The table is built from the spec's points in their order and the journal's rows, never
from the order runs finished in: the same points give the same table on any executor.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from hil.sweep.executor import Executor, Task
from hil.sweep.journal import Journal
from hil.sweep.progress import Progress
from hil.sweep.report import write_report
from hil.sweep.spec import Point
from hil.sweep.table import columns_of, to_arrow, write_tables

JOURNAL = "runs.jsonl"
WORKER_STDERR = "workers.log"
LOGS = "logs"


@dataclass
class SweepResult:
    points: int
    done_before: int
    ran: int
    table: pa.Table
    summary: str = ""
    files: list[Path] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return self.table.num_rows == self.points


def labels_of(points: list[Point]) -> list[str]:
    return list(dict.fromkeys(k for p in points for k in p.labels))


def table_of(points: list[Point], done: dict[str, dict[str, Any]]) -> pa.Table:
    """One row per point done, in the spec's order: index, id, labels, then its outcome."""
    rows = [{"index": p.index, "point": p.id, **p.labels, **done[p.id]} for p in points if p.id in done]
    return to_arrow(rows, columns_of(rows, labels_of(points)))


def grid_of(points: list[Point]) -> list[str]:
    """The grid's keys among the labels: hil.sweep.spec.expand puts them after `scenario` and
    before `draw` (then the random keys) and `seed`."""
    keys = []
    for key in labels_of(points):
        if key in ("draw", "seed"):
            break
        if key != "scenario":
            keys.append(key)
    return keys


def tasks_of(points: list[Point], out: Path, keep_logs: bool) -> list[Task]:
    return [(p.id, list(p.sets), str(out / LOGS / f"{p.id}.mcap") if keep_logs else None) for p in points]


def run_missing(points: list[Point], out: Path, executor: Executor, journal: Journal, bar: Progress,
                keep_logs: bool = False) -> dict[str, dict[str, Any]]:
    """Run those of `points` the journal lacks on `executor`, which stays open, journalling
    each row as it arrives; return the journal's rows (id -> row)."""
    done = journal.load()
    todo = [p for p in points if p.id not in done]
    by_id = {p.id: p for p in todo}
    for key, row in executor.run(tasks_of(todo, out, keep_logs)):
        journal.append(key, list(by_id[key].sets), row)
        done[key] = row
        bar.advance(failed=row.get("exit_code") != 0)
    return done


def run_sweep(points: list[Point], out: Path, executor: Executor, *, keep_logs: bool = False,
              progress: bool = True) -> SweepResult:
    """Run the points DIR lacks. Ends with the tables written, also when interrupted (the
    exception then goes on up, and the result is lost but the tables are not)."""
    journal = Journal(out / JOURNAL)
    try:
        out.mkdir(parents=True, exist_ok=True)
        done = journal.load()
    except BaseException:
        executor.close(abort=True)
        raise
    todo = [p for p in points if p.id not in done]
    before = len(points) - len(todo)
    bar = Progress(len(points), before, enabled=progress)
    aborted = True
    try:
        run_missing(points, out, executor, journal, bar, keep_logs)
        aborted = False
    finally:
        bar.close()
        executor.close(abort=aborted)
        table = table_of(points, journal.load())  # the journal is the truth, also mid-append
        files = write_tables(table, out)
    summary, figures = write_report(table.to_pylist(), out, grid_of(points))
    return SweepResult(len(points), before, len(todo), table, summary, files + figures)
