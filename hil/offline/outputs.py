"""What an offline tool may write: one check for every file a tool writes."""

from __future__ import annotations

import os
from pathlib import Path

from hil.log.logfile import special_file
from hil.log.mcapio import LogError


def check_output(out: str | Path, *inputs: str | Path) -> None:
    """LogError if `out` exists but is not a regular file (a FIFO would block the write, a
    device or directory take or refuse it), or is one of `inputs` by any name (the same path,
    a hard link, a symlink): compared by device and inode, so a second name is caught too."""
    what = special_file(out)
    if what is not None:
        raise LogError(f"--out {out}: is {what}, not a regular file (refusing to write it)")
    try:
        target = os.stat(out)
    except OSError:
        return  # nothing there (or unreachable, which the write reports): nothing to destroy
    for p in inputs:
        try:
            same = os.path.samestat(target, os.stat(p))
        except OSError:
            continue
        if same:
            raise LogError(f"--out {out}: must differ from the input log {p} (it is the same file; "
                           "writing it would destroy the log)")


def check_output_dir(out: str | Path) -> None:
    """LogError if `out` exists and is not a directory (the figures go inside it)."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise LogError(f"--out {out}: is {special_file(out) or 'a file'}, not a directory")
