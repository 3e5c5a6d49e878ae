"""A run's log file, claimed before the bus is touched: one run per file, whatever runs at once.

Why: two runs given the same `--log` used to open it both, each truncating and writing from
byte 0; the file then held one run's log with the other's bytes after it, and both exited
`done`. Here the run that claims a path creates it with O_EXCL and holds an exclusive
`flock` on it for as long as any process has it open (the writer process inherits the open
file, so the lock outlives a bridge killed by SIGKILL and goes with the last descriptor, a
crash included). An existing file is refused unless `log.overwrite` says to replace it; a
replacing run takes the same lock (refused while another run writes the file) and empties
the file only when its logger starts, so a run that never starts leaves the old log as it
was. The default path (logs/<time>-<controller>.mcap) takes a suffix (-2, -3, ...) rather
than collide with a run started in the same second.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import stat
from pathlib import Path

_OPEN = os.O_WRONLY | os.O_NONBLOCK | os.O_CLOEXEC  # non-blocking: a FIFO must not hold the open
MAX_SUFFIX = 1000  # default paths tried in one second before giving up (a runaway loop of runs)


_SPECIAL = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
            (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))


def special_file(path: str | Path) -> str | None:
    """What `path` is when it exists but is not a regular file ("a FIFO", "a directory", ...),
    else None: where a file is to be written, opening a FIFO blocks until a reader comes, a
    device takes the bytes somewhere else, a directory fails only once the work is done."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None  # nothing there (or unreachable, which the write reports)
    if stat.S_ISREG(mode):
        return None
    return next((what for test, what in _SPECIAL if test(mode)), "not a regular file")


class LogFile:
    """An open, locked log file that this run owns; `fd` is its descriptor."""

    def __init__(self, path: Path, fd: int, created: bool) -> None:
        self.path = path
        self.fd = fd
        self.created = created  # made by this run: removed if the run never logs to it

    def writer_fd(self) -> int:
        """The logger starts: the file emptied (a log being replaced) and a descriptor of it for
        the writer, which owns that one (the lock goes with it)."""
        os.ftruncate(self.fd, 0)
        return os.dup(self.fd)

    def discard(self) -> None:
        """The run never logged: a file it made goes (if the name is still its file), a file
        it was to replace stays as it was."""
        if self.fd < 0:
            return
        if self.created:
            with contextlib.suppress(OSError):
                if os.path.samestat(os.stat(self.path), os.fstat(self.fd)):
                    os.unlink(self.path)
        self.close()

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def claim(path: Path, overwrite: bool, *, numbered: bool = False) -> LogFile:
    """The log at `path`, created and locked for this run; OSError (one line naming the path)
    if it exists (unless `overwrite`), another run is writing it, or it cannot be made.
    `numbered`: on a clash try `path` with -2, -3, ... before the suffix instead."""
    for n in range(1, MAX_SUFFIX + 1):
        candidate = path if n == 1 else path.with_name(f"{path.stem}-{n}{path.suffix}")
        try:
            return _claim(candidate, overwrite and not numbered)
        except FileExistsError:
            if not numbered:
                raise OSError(f"log {path}: exists already (--overwrite replaces it, "
                              "or give another --log PATH)") from None
    raise OSError(f"log {path}: it and {MAX_SUFFIX - 1} numbered names beside it exist already")


def _claim(path: Path, overwrite: bool) -> LogFile:
    created = True
    try:
        fd = os.open(path, _OPEN | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        if not overwrite:
            raise
        created = False
        fd = _open_existing(path)
    except OSError as err:
        raise OSError(f"log {path}: cannot create it ({err.strerror})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"log {path}: is not a regular file")
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise OSError(f"log {path}: another run is writing it (refusing to replace a log being "
                      "written)") from None
    except BaseException:
        os.close(fd)
        raise
    return LogFile(path, fd, created)


def _open_existing(path: Path) -> int:
    """An existing file to replace, opened without emptying it (that waits for the logger)."""
    try:
        return os.open(path, _OPEN)
    except OSError as err:
        raise OSError(f"log {path}: cannot open it to replace it ({err.strerror})") from None
