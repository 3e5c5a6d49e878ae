"""The local executor: N persistent worker processes, each importing and compiling once
(numba kernels, the logger's modules), given one point at a time over its own pipe.

Workers are spawned (no forked state), write their stderr to a file (DIR/workers.log), and
sit in their own process group so a Ctrl-C at the terminal reaches only the sweep, which then
stops them; a worker whose sweep died (even by SIGKILL) notices between points and exits.
Only the sweep writes results.

Why a pipe per worker and not multiprocessing queues: a queue is three named POSIX
semaphores (/dev/shm/sem.mp-*) that only the resource tracker unlinks, and the tracker dies
with the sweep's process group; a pipe is two file descriptors, which the kernel closes with
the processes. The runs' temporary logs go to the sweep's scratch directory
(hil.sweep.scratch), removed on every way out the sweep sees.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from multiprocessing import resource_tracker
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from hil.sweep.executor import ExecutorError, Task
from hil.sweep.scratch import Scratch, hold

POLL_S = 0.5  # how often a worker checks its sweep is alive, and the sweep its workers
MAIN_REENTERED = 86  # the exit code of a worker whose start re-ran a script that starts a sweep
GUARD_HINT = ("a worker starts by importing the main script again (multiprocessing's spawn), and this "
              "script starts a sweep when it is imported: put its top-level code under "
              "`if __name__ == \"__main__\":` (docs/sweep.md, \"From Python\")")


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
    """Start multiprocessing's resource tracker (spawn starts one anyway) with its stderr on
    the workers' file, so whatever it says stays off the sweep's terminal."""
    saved = os.dup(2)
    try:
        _redirect_stderr(stderr)
        resource_tracker.ensure_running()
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _serve(conn: Connection, sweep_pid: int, stderr: str | None, scratch: str) -> None:
    os.setpgrp()  # out of the terminal's process group: the sweep stops its workers itself
    _redirect_stderr(stderr)
    hold(Path(scratch))  # the scratch directory is not stale while this worker lives
    from hil.sweep.point import run_point  # imported (and compiled) once per worker

    while os.getppid() == sweep_pid:
        if not conn.poll(POLL_S):
            continue
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        key, sets, log = task
        row = run_point(sets, log, scratch)
        try:
            conn.send((key, row))
        except OSError:   # the sweep died during the point: nobody to tell
            return


@dataclass
class _Worker:
    proc: Any
    conn: Connection


class LocalExecutor:
    """`workers` processes on this machine; `run` yields (key, row) as points finish."""

    def __init__(self, workers: int, stderr: Path | None = None) -> None:
        if getattr(mp.current_process(), "_inheriting", False):
            # multiprocessing's own flag while a spawned process re-runs the parent's main
            # script: this is a worker being started, not a sweep. Its parent says why.
            os._exit(MAIN_REENTERED)
        where = None if stderr is None else str(stderr)
        self._workers: list[_Worker] = []
        self._scratch = Scratch()
        try:
            _start_resource_tracker(where)
            ctx = mp.get_context("spawn")
            for i in range(workers):
                mine, theirs = ctx.Pipe()
                proc = ctx.Process(target=_serve, args=(theirs, os.getpid(), where, str(self._scratch.path)),
                                   name=f"hil-sweep-{i}", daemon=True)
                proc.start()
                self._workers.append(_Worker(proc, mine))
                theirs.close()
        except BaseException:
            self.close(abort=True)
            raise

    def run(self, tasks: Iterable[Task]) -> Iterator[tuple[str, dict[str, Any]]]:
        todo = deque(tasks)
        idle = list(self._workers)
        busy: list[_Worker] = []
        while todo or busy:
            while idle and todo:
                worker = idle.pop()
                try:
                    worker.conn.send(todo.popleft())
                except OSError:
                    raise self._died(worker) from None
                busy.append(worker)
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=POLL_S)
            for worker in [w for w in busy if w.conn in ready or w.proc.sentinel in ready]:
                try:
                    key, row = worker.conn.recv()
                except (EOFError, OSError):
                    raise self._died(worker) from None
                busy.remove(worker)
                idle.append(worker)
                yield key, row

    @staticmethod
    def _died(worker: _Worker) -> ExecutorError:
        worker.proc.join(POLL_S)
        if worker.proc.exitcode == MAIN_REENTERED:
            return ExecutorError(f"worker {worker.proc.name} could not start: {GUARD_HINT}")
        return ExecutorError(f"worker {worker.proc.name} died (exit code {worker.proc.exitcode})")

    def close(self, abort: bool = False) -> None:
        """Stop the workers: after their current point, or at once (`abort`: SIGKILL), then
        remove the scratch directory with what a killed run left in it."""
        for worker in self._workers:
            if abort:
                worker.proc.kill()
            else:
                with contextlib.suppress(OSError):   # a worker already gone
                    worker.conn.send(None)
        for worker in self._workers:
            worker.proc.join(timeout=None if abort else 60)
            if worker.proc.is_alive():
                worker.proc.kill()
                worker.proc.join()
            worker.conn.close()
        self._scratch.remove()
