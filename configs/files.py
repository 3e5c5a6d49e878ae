"""Reading a file named on the command line (a config, a sweep or tune spec, an EDS): only a
regular file, and only so many bytes of it. A FIFO would block the command forever, a
device such as /dev/zero never ends, and a huge file fills the memory before any parser
could refuse it; each is one `ConfigError` line here instead, in bounded time and memory."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from configs.build import ConfigError

MAX_BYTES = 1 << 20   # a config or a spec: default.yaml, every key commented, is 13 KB


def read_regular(path: str | Path, where: str, max_bytes: int = MAX_BYTES) -> bytes:
    """The bytes of the regular file `path`; ConfigError (naming `where`) for anything else
    or for more than `max_bytes`. Opened without blocking and checked on the open file, so a
    FIFO put in a file's place between a check and the open cannot hang the read."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as err:
        raise ConfigError(f"{where}: cannot read ({err.strerror})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ConfigError(f"{where}: not a regular file")
        chunks, size = [], 0
        while size <= max_bytes and (chunk := os.read(fd, max_bytes + 1 - size)):
            chunks.append(chunk)
            size += len(chunk)
    except OSError as err:
        raise ConfigError(f"{where}: cannot read ({err.strerror})") from None
    finally:
        os.close(fd)
    if size > max_bytes:
        raise ConfigError(f"{where}: larger than {max_bytes} bytes")
    return b"".join(chunks)
