"""What the sweep engine asks of an executor (local cores or a Dask cluster), and `hil tune`
after it: take tasks, yield each finished point's row, stop. The executors import this
contract; it imports none of them (hil.sweep.executors chooses one)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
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

