"""A tune from spec to results: rounds of trials through the sweep engine, then the held-out runs.

Each round asks every controller's search for the same number of trials (the spec's batch,
fewer in the last round), runs each trial on every training scenario as a sweep point on the
executor, and tells each search its trials' scores in trial order. Runs go through the
sweep's journal (DIR/runs.jsonl), so a killed tune, run again, asks the same trials, finds
the runs already done and runs only the rest. After the last round each controller's best
parameters, and its defaults beside them, run on the held-out scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.sweep.engine import JOURNAL, run_missing, table_of
from hil.sweep.executor import Executor
from hil.sweep.journal import Journal
from hil.sweep.progress import Progress
from hil.sweep.spec import Point
from hil.sweep.table import write_tables
from hil.tune.objective import score
from hil.tune.report import DEFAULT, TUNED, write_report
from hil.tune.search import Search
from hil.tune.spec import TuneSpec, runs_of


@dataclass
class TuneResult:
    runs: int
    done_before: int
    best: dict[str, dict[str, Any]]
    summary: str = ""
    files: list[Path] = field(default_factory=list)


class _Runner:
    """The points of this tune so far, run through one executor and journal."""

    def __init__(self, out: Path, executor: Executor, total: int, progress: bool) -> None:
        self.out, self.executor = out, executor
        self.journal = Journal(out / JOURNAL)
        self.points: list[Point] = []
        self.before = 0
        self.bar = Progress(total, 0, enabled=progress)

    def point(self, labels: dict[str, Any], sets: tuple[str, ...]) -> Point:
        point = Point(len(self.points), labels, sets)
        self.points.append(point)
        return point

    def run(self, points: list[Point]) -> dict[str, dict[str, Any]]:
        done = self.journal.load()
        found = sum(p.id in done for p in points)
        self.before += found
        self.bar.skip(found)
        return run_missing(points, self.out, self.executor, self.journal, self.bar)


def _train(tune: TuneSpec, runner: _Runner) -> dict[str, Search]:
    searches = {s.name: Search(s, tune.seed) for s in tune.studies}
    for first in range(0, tune.trials, tune.batch):
        asked = []
        for search in searches.values():
            for _ in range(min(tune.batch, tune.trials - first)):
                trial, params = search.ask()
                labels = {"phase": "train", "study": search.study.name, "trial": trial.number}
                points = [runner.point({**labels, "scenario": name, **params},
                                       tune.sets(search.study, keys, params))
                          for name, keys in tune.train.items()]
                asked.append((search, trial, points))
        rows = runner.run([p for _, _, points in asked for p in points])
        for search, trial, points in asked:
            search.tell(trial, score((rows[p.id] for p in points), tune.metric, tune.penalty))
    return searches


def _heldout(tune: TuneSpec, runner: _Runner, best: dict[str, dict[str, Any]]) -> list[Point]:
    points = []
    for study in tune.studies:
        for gains, params in ((TUNED, best[study.name]["params"]), (DEFAULT, {})):
            for name, keys in tune.heldout.items():
                labels = {"phase": "heldout", "study": study.name, "gains": gains, "scenario": name}
                points.append(runner.point({**labels, **params}, tune.sets(study, keys, params)))
    runner.run(points)
    return points


def run_tune(tune: TuneSpec, out: Path, executor: Executor, *, progress: bool = True) -> TuneResult:
    """Tune every controller, evaluate on the held-out scenarios, write DIR's files. The
    tables of what is done are written also when interrupted (the exception goes on up)."""
    total = runs_of(tune)
    try:
        out.mkdir(parents=True, exist_ok=True)
        runner = _Runner(out, executor, total, progress)
        runner.journal.load()  # a torn last line cut off, a foreign journal refused, before any run
    except BaseException:
        executor.close(abort=True)
        raise
    aborted = True
    try:
        searches = _train(tune, runner)
        best = {name: search.best() for name, search in searches.items()}
        heldout = _heldout(tune, runner, best)
        aborted = False
    finally:
        runner.bar.close()
        executor.close(abort=aborted)
        done = runner.journal.load()
        everything = table_of(runner.points, done)
        files = write_tables(everything, out)
    train = [r for r in everything.to_pylist() if r.get("phase") == "train"]
    summary, more = write_report(tune, best, table_of(heldout, done), out, train)
    return TuneResult(len(runner.points), runner.before, best, summary, files + more)
