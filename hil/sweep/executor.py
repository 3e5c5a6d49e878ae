"""What the sweep engine asks of an executor (local cores or a Dask cluster), and `hil tune`
after it: take tasks, yield each finished point's row, stop."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, Protocol

# (key, --set strings, log path or None): what a worker needs to run one point.
Task = tuple[str, list[str], "str | None"]


class ExecutorError(RuntimeError):
    """The executor itself failed (a worker died, the cluster went away): points in flight
    are lost, not failed; a rerun runs them."""


class Executor(Protocol):
    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[str, dict[str, Any]]]:
        """Run every task; yield (key, row) in the order they finish."""

    def close(self, abort: bool = False) -> None:
        """Release the workers; `abort` drops the points still running."""


def make_executor(workers: int | None = None, scheduler: str | None = None,
                  stderr: Path | None = None) -> Executor:
    """Dask on `scheduler` if given, its client's log into the file `stderr`, else `workers`
    local processes (default: the usable cores) whose stderr goes to that file (default:
    nowhere)."""
    if scheduler is not None:
        from hil.sweep.cluster import DaskExecutor

        return DaskExecutor(scheduler, stderr)
    from hil.sweep.local import LocalExecutor

    return LocalExecutor(workers or len(os.sched_getaffinity(0)), stderr)
