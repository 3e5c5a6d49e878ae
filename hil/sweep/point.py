"""One point of a sweep, where it runs (a local worker process or a Dask worker): the code
path of `hil run` (`hil.runtime.run.run`), then the numbers of `hil inspect --json`."""

from __future__ import annotations

import tempfile
import threading
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from configs import load as load_config
from hil.offline.summary import inspect_log
from hil.runtime.run import run
from hil.sweep.spec import set_text

EXIT_INTERNAL = 1
# Quiet, no CPU kept free for a real-time loop (a lockstep run has none), and the log written
# by the run's own thread: a writer process beside each run would take a third of a core from
# the other workers' runs (docs/sweep.md, "Throughput").
# log.overwrite: a point run again (a sweep resumed) replaces the log its first attempt left.
FIXED_SETS = ("loop.progress=false", "realtime.cpu=null", "log.writer=inline", "log.overwrite=true")
# A log read once and removed is not compressed: compressing and decompressing it cost each
# run a third of a core beside the loop. Its records, and so the metrics, are the same.
TEMPORARY_LOG_SETS = ("log.compression=none",)
# One run at a time per process, however many threads its executor gives it: a run owns
# the process's CPU (lockstep runs as fast as it can) and its signal handlers.
_ONE_AT_A_TIME = threading.Lock()


PARTIAL = "last_lap_partial"  # 1: the run was shorter than a lap, its "last lap" is the whole run


def flatten(inspect: dict[str, Any], prefix: str = "") -> dict[str, int | float]:
    """The numeric metrics of an inspect object under their JSON names: `a.b` inside
    objects, `a[i]` inside lists of numbers. Null metrics are left out (null in the table)."""
    out: dict[str, int | float] = {}
    for key, value in inspect.items():
        name = f"{prefix}{key}"
        if isinstance(value, bool):
            if name == PARTIAL:  # a figure's caveat the tables must carry
                out[name] = int(value)
            continue
        if isinstance(value, (int, float)):
            out[name] = value
        elif isinstance(value, dict):
            out.update(flatten(value, name + "."))
        elif isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                             for v in value):
            out.update((f"{name}[{i}]", v) for i, v in enumerate(value))
    return out


def _where(err: BaseException) -> str:
    """file:line where `err` was raised, for the row that reports it."""
    frame = traceback.extract_tb(err.__traceback__)[-1]
    return f"{Path(frame.filename).name}:{frame.lineno}"


def _inspect(path: Path) -> dict[str, Any]:
    """inspect_log, read a second time if closing the file's mapping failed: mcapio.walk closes
    its mmap while a view of it may still be referenced (a Dask worker's sampling profiler
    holds the frames of running tasks for a moment), which raises BufferError; the file is
    fine and the next read succeeds."""
    try:
        return inspect_log(path)
    except BufferError:
        return inspect_log(path)


def run_point(sets: Sequence[str], log: str | None = None, scratch: str | None = None) -> dict[str, Any]:
    """Run one point with its `--set` strings; the log is kept at `log`, or written to a
    temporary file (in the directory `scratch`, else the system's) and removed once read.
    Returns exit_code, exit_reason, controller and every numeric metric; a run that cannot
    even start is a row too (exit 1, its error)."""
    with _ONE_AT_A_TIME, tempfile.TemporaryDirectory(prefix="hil-sweep-", dir=scratch) as tmp:
        path = Path(log) if log else Path(tmp) / "run.mcap"
        try:
            kept = () if log else TEMPORARY_LOG_SETS
            config = load_config(None, [*sets, *FIXED_SETS, *kept, set_text("log.path", str(path))])
            summary = run(config, "".join(f"# hil sweep: --set {s}\n" for s in sets))
            if summary["log"] is None:
                return {"exit_code": summary["exit_code"], "exit_reason": summary["exit_reason"]}
            inspect = _inspect(path)
        except Exception as err:  # a bug in one run is that run's row, not the sweep's end
            return {"exit_code": EXIT_INTERNAL,
                    "exit_reason": f"internal_error: {type(err).__name__}: {err} ({_where(err)})"}
    return {"exit_code": summary["exit_code"], "exit_reason": summary["exit_reason"],
            "controller": inspect["controller"], **flatten(inspect)}

