"""Which executor a sweep or a study runs on: `make_executor` picks the local cores or a Dask
cluster. It lives apart from hil.sweep.executor so the imports run one way: the executors
import the contract they implement, the contract imports none of them."""

from __future__ import annotations

import os
from pathlib import Path

from hil.sweep.executor import Executor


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
