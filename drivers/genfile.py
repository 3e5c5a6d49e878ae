"""How the `python -m drivers.*gen` tools end: the file they generate written to --out (stdout
without one), and a bad config, flag or path one line naming the tool, exit 2."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from configs import ConfigError


def emit(tool: str, make: Callable[[], str], out: str | None) -> int:
    """Write `make()` to `out` (stdout if None); 0, or 2 after one line on stderr."""
    try:
        text = make()
        if out:
            Path(out).write_text(text)
        else:
            sys.stdout.write(text)
    except (ConfigError, OSError) as err:
        print(f"{tool}: {err}", file=sys.stderr)
        return 2
    return 0
