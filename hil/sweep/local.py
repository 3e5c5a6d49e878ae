"""The local executor: N persistent worker processes, each importing and compiling once
(numba kernels, the logger's modules), fed one point at a time from a queue.

Workers are spawned (no forked state), sit in their own process group so a Ctrl-C at the
terminal reaches only the sweep, which then stops them; a worker whose sweep died (even
by SIGKILL) notices between points and exits. Only the sweep writes results.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
from collections.abc import Iterable, Iterator
from typing import Any

from hil.sweep.executor import ExecutorError, Task

POLL_S = 0.5  # how often a worker checks its sweep is alive, and the sweep its workers


def _serve(tasks: Any, results: Any, sweep_pid: int) -> None:
    os.setpgrp()  # out of the terminal's process group: the sweep stops its workers itself
    from hil.sweep.point import run_point  # imported (and compiled) once per worker

    while os.getppid() == sweep_pid:
        try:
            task = tasks.get(timeout=POLL_S)
        except queue.Empty:
            continue
        if task is None:
            return
        key, sets, log = task
        results.put((key, run_point(sets, log)))


class LocalExecutor:
    """`workers` processes on this machine; `run` yields (key, row) as points finish."""

    def __init__(self, workers: int) -> None:
        ctx = mp.get_context("spawn")
        self._tasks = ctx.Queue()
        self._results = ctx.Queue()
        self._procs = [ctx.Process(target=_serve, args=(self._tasks, self._results, os.getpid()),
                                   name=f"hil-sweep-{i}", daemon=True) for i in range(workers)]
        for proc in self._procs:
            proc.start()

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[str, dict[str, Any]]]:
        pending = 0
        for task in tasks:
            self._tasks.put(task)
            pending += 1
        while pending:
            try:
                key, row = self._results.get(timeout=POLL_S)
            except queue.Empty:
                dead = next((p for p in self._procs if not p.is_alive()), None)
                if dead is not None:
                    raise ExecutorError(f"worker {dead.name} died (exit code {dead.exitcode})") from None
                continue
            pending -= 1
            yield key, row

    def close(self, abort: bool = False) -> None:
        """Stop the workers: after their current point, or at once (`abort`: SIGKILL; a
        run's log writer then finishes that log on its own)."""
        for proc in self._procs:
            if abort:
                proc.kill()
            else:
                self._tasks.put(None)
        for proc in self._procs:
            proc.join(timeout=None if abort else 60)
            if proc.is_alive():
                proc.kill()
                proc.join()
        self._tasks.close()
        self._results.close()
