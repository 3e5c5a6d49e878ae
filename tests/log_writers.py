"""Finding a run's log writer processes: the children of a pid whose command line runs writer_main."""

from __future__ import annotations

from pathlib import Path


def log_writers(pid: int) -> list[int]:
    """Live log writer processes started by the main thread of process `pid`."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    found = []
    for child in children:
        try:
            if b"writer_main" in Path(f"/proc/{child}/cmdline").read_bytes():
                found.append(int(child))
        except OSError:
            continue  # ended meanwhile
    return found
