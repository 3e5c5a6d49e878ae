"""The sweep's progress on stderr: points done of all, failures, elapsed time and an ETA
from this session's rate. Redrawn in place on a terminal; elsewhere (CI, a file) a line
every REPORT_EVERY_S at most, and the last one."""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR = 24
REPORT_EVERY_S = 10.0


def clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    def __init__(self, total: int, done: int, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.total, self.done, self.failed, self.ran = total, done, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and total > done
        self.tty = self.stream.isatty()
        self.started = time.monotonic()
        self.last_line = 0.0

    def line(self) -> str:
        elapsed = time.monotonic() - self.started
        left = self.total - self.done
        eta = clock(elapsed / self.ran * left) if self.ran else "?"
        share = self.done / self.total if self.total else 1.0
        bar = "#" * int(share * BAR)
        failed = f"  {self.failed} failed" if self.failed else ""
        return (f"[{bar:<{BAR}}] {self.done}/{self.total} points{failed}  "
                f"elapsed {clock(elapsed)}  ETA {eta}")

    def skip(self, points: int) -> None:
        """Count points found done (a resumed run) without a redraw or a share of the rate."""
        self.done += points

    def advance(self, failed: bool) -> None:
        self.done += 1
        self.ran += 1
        self.failed += failed
        if not self.enabled:
            return
        now = time.monotonic()
        if self.tty:
            self.stream.write("\r" + self.line())
        elif now - self.last_line >= REPORT_EVERY_S or self.done == self.total:
            self.stream.write(self.line() + "\n")
            self.last_line = now
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
