"""The local executor: N persistent worker processes, each importing and compiling once
(numba kernels, the logger's modules), fed one point at a time from a queue.

Workers are spawned (no forked state), write their stderr to a file (DIR/workers.log), and
sit in their own process group so a Ctrl-C at the terminal reaches only the sweep, which then
stops them; a worker whose sweep died (even
by SIGKILL) notices between points and exits. Only the sweep writes results.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
from collections.abc import Iterable, Iterator
from multiprocessing import resource_tracker
from pathlib import Path
from typing import Any

from hil.sweep.executor import ExecutorError, Task

POLL_S = 0.5  # how often a worker checks its sweep is alive, and the sweep its workers


def _redirect_stderr(path: str | None) -> None:
    """fd 2 to `path` (appending): what a run or its log writer says (a writer that loses its
    run to a stopped sweep complains) goes to a file, not over the sweep's progress line."""
    try:
        Path(path or os.devnull).parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path or os.devnull, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    except OSError:
        fd = os.open(os.devnull, os.O_WRONLY)
    os.dup2(fd, 2)
    os.close(fd)


def _start_resource_tracker(stderr: str | None) -> None:
    """Start multiprocessing's resource tracker, which the workers share, with its stderr on
    the workers' file: it frees the shared memory of a run killed mid-way, and says so."""
    saved = os.dup(2)
    try:
        _redirect_stderr(stderr)
        resource_tracker.ensure_running()
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _serve(tasks: Any, results: Any, sweep_pid: int, stderr: str | None) -> None:
    os.setpgrp()  # out of the terminal's process group: the sweep stops its workers itself
    _redirect_stderr(stderr)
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

    def __init__(self, workers: int, stderr: Path | None = None) -> None:
        where = None if stderr is None else str(stderr)
        _start_resource_tracker(where)  # before anything (the queues' locks) starts it
        ctx = mp.get_context("spawn")
        self._tasks = ctx.Queue()
        self._results = ctx.Queue()
        self._procs = [ctx.Process(target=_serve, args=(self._tasks, self._results, os.getpid(), where),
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
        if abort:
            self._tasks.cancel_join_thread()  # tasks nobody will read: do not wait to flush them
        self._tasks.close()
        self._results.close()
