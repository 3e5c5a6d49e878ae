"""The Dask executor: the same points on any `distributed` cluster (a scheduler address:
`dask scheduler` + `dask worker`, dask-jobqueue, Kubernetes, ...).

Each point is one task calling hil.sweep.point.run_point, so the workers need this package
installed; they are persistent processes like the local ones. Give them one thread each
(`dask worker --nthreads 1`): run_point runs one point at a time per process anyway.
With --keep-logs the log paths must be on a filesystem the workers share.

What `distributed` logs in the sweep's process goes to a file (DIR/workers.log for the
CLI), not to stderr: a scheduler that dies mid-sweep makes its client log some 35 lines of
tracebacks while it tries to reconnect, before the one line that says what happened. The
sweep says that line; the file keeps the rest. Given no file (from Python), logging is left
as it is.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from hil.sweep.executor import ExecutorError, Task
from hil.sweep.point import run_point

CONNECT_TIMEOUT_S = 10
# The loggers a Dask client writes to (with their children): its own, its event loop's.
LOGGERS = ("distributed", "tornado", "asyncio")


class _FileLog(logging.FileHandler):
    """Log lines into a file made, with its folder, at the first line: a sweep that never
    logs anything (or fails to connect) makes no DIR."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, delay=True)
        self.setFormatter(logging.Formatter("%(asctime)s - %(name)s - %(levelname)s - %(message)s"))

    def _open(self) -> Any:
        Path(self.baseFilename).parent.mkdir(parents=True, exist_ok=True)
        return super()._open()


def _loggers() -> list[logging.Logger]:
    """LOGGERS and their children that exist: distributed's config gives some children (its
    client's, tornado.application) their own stderr handler."""
    named = [n for n in list(logging.root.manager.loggerDict)
             if any(n == top or n.startswith(top + ".") for top in LOGGERS)]
    return [logging.getLogger(n) for n in sorted({*LOGGERS, *named})]


def _one_line(err: BaseException) -> str:
    """distributed's messages span lines ("... scheduler-connection-lost.\nClient lost ...")."""
    return " ".join(f"{type(err).__name__}: {err}".split())


class DaskExecutor:
    def __init__(self, address: str, log: Path | None = None) -> None:
        from distributed import Client

        self._handler = None if log is None else _FileLog(log)
        self._where = "" if log is None else f" (the client's log: {log})"
        for logger in _loggers() if self._handler is not None else ():
            for handler in list(logger.handlers):
                logger.removeHandler(handler)
            logger.addHandler(self._handler)
            logger.propagate = False
        try:
            self._client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as err:
            self._unhook()
            raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {_one_line(err)}") from None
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
                raise ExecutorError(f"Dask task failed: {_one_line(err)}{self._where}") from None
            yield keys[future.key], row

    def close(self, abort: bool = False) -> None:
        if abort and self._futures:
            self._client.cancel(self._futures)
        self._client.close()
        self._unhook()

    def _unhook(self) -> None:
        """The log file closed; distributed's later lines (at exit) go nowhere."""
        if self._handler is None:
            return
        for logger in _loggers():
            logger.removeHandler(self._handler)
            logger.addHandler(logging.NullHandler())
        self._handler.close()
        self._handler = None
