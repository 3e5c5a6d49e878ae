"""The Dask executor: the same points on any `distributed` cluster (a scheduler address:
`dask scheduler` + `dask worker`, dask-jobqueue, Kubernetes, ...).

Each point is one task calling hil.sweep.point.run_point, so the workers need this package
installed; they are persistent processes like the local ones. Give them one thread each
(`dask worker --nthreads 1`): run_point runs one point at a time per process anyway.
With --keep-logs the log paths must be on a filesystem the workers share.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

from hil.sweep.executor import ExecutorError, Task
from hil.sweep.point import run_point

CONNECT_TIMEOUT_S = 10


class DaskExecutor:
    def __init__(self, address: str) -> None:
        from distributed import Client

        try:
            self._client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as err:
            raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {err}") from None
        self._futures: list[Any] = []

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[str, dict[str, Any]]]:
        from distributed import as_completed

        keys = {}
        for key, sets, log in tasks:
            future = self._client.submit(run_point, sets, log, pure=False)
            keys[future.key] = key
            self._futures.append(future)
        for future in as_completed(list(self._futures), loop=self._client.loop):
            try:
                row = future.result()
            except Exception as err:  # the task never ran to its end: the cluster's failure
                raise ExecutorError(f"Dask task failed: {type(err).__name__}: {err}") from None
            yield keys[future.key], row

    def close(self, abort: bool = False) -> None:
        if abort and self._futures:
            self._client.cancel(self._futures)
        self._client.close()
