"""A local sweep's scratch directory: where its workers' runs write the logs that are read
once and deleted (without --keep-logs).

One directory per sweep, `hil-sweep-scratch-*` in the system's temporary directory, holding a
lock file that the sweep and each of its workers keep locked (flock, shared) while they live.
The sweep removes the directory on every way out it sees (the end, Ctrl-C, SIGTERM, an
exception), with whatever a worker it stopped mid-point left there. A sweep killed outright
(SIGKILL of its process group, power loss) cannot; its directory then has no holder left
(the kernel drops a dead process's locks), which is how the next sweep knows it for a stale
one of its kind and removes it, and never a living sweep's.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
from pathlib import Path

PREFIX = "hil-sweep-scratch-"
LOCK = ".lock"


def hold(path: Path) -> int:
    """Lock `path`'s lock file shared for as long as this process lives (the fd is the lock)."""
    fd = os.open(path / LOCK, os.O_RDONLY | os.O_CREAT | os.O_CLOEXEC, 0o600)
    fcntl.flock(fd, fcntl.LOCK_SH)
    return fd


def remove_stale(parent: Path | None = None) -> list[Path]:
    """Remove the scratch directories under `parent` (the temporary directory) that no living
    process holds; returns them. One without a lock file is left alone: not made here."""
    removed = []
    for path in Path(parent or tempfile.gettempdir()).glob(PREFIX + "*"):
        try:
            fd = os.open(path / LOCK, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:   # held: a living sweep's
            os.close(fd)
            continue
        shutil.rmtree(path, ignore_errors=True)
        os.close(fd)
        removed.append(path)
    return removed


class Scratch:
    """This sweep's directory, locked from before it has its findable name (a directory made
    under a private name, locked, then renamed), so no other sweep ever takes it for stale."""

    def __init__(self) -> None:
        remove_stale()
        fresh = Path(tempfile.mkdtemp(prefix=".hil-sweep-new-"))
        self._fd = hold(fresh)
        self.path = fresh.with_name(PREFIX + fresh.name.removeprefix(".hil-sweep-new-"))
        fresh.rename(self.path)

    def remove(self) -> None:
        """The directory and everything in it; the lock goes with it (once)."""
        shutil.rmtree(self.path, ignore_errors=True)
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
