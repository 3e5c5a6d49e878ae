"""No offline tool writes over its input: one check for every file a tool writes."""

from __future__ import annotations

import os
from pathlib import Path

from hil.log.mcapio import LogError


def refuse_overwrite(out: str | Path, *inputs: str | Path) -> None:
    """LogError if `out` is one of `inputs` by any name (the same path, a hard link, a symlink).

    Compared by device and inode, so a second name for the file is caught too."""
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
