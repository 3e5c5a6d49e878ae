"""Finding a run's log writer processes: the children of a pid whose command line runs writer_main."""

from __future__ import annotations

import time
from pathlib import Path


def log_writers(pid: int) -> list[int]:
    """Live log writer processes started by the main thread of process `pid`."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return [int(child) for child in children if b"writer_main" in _cmdline(child)]


def _cmdline(pid: str) -> bytes:
    """A process's command line. A child just spawned (vfork) lets its parent go on inside
    execve, before its new arguments are in place: its command line reads empty until then."""
    for _ in range(500):
        try:
            line = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return b""  # ended meanwhile
        if line or Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0] == "Z":
            return line
        time.sleep(0.002)
    return b""
