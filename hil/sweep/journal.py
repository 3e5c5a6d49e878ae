"""DIR/runs.jsonl: one JSON line per finished point, appended and flushed to the disk as
each point ends. It is what makes a sweep resumable: a rerun reads it and runs only the
points it lacks. A line torn by a kill is cut off before anything is appended."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


class JournalError(ValueError):
    """A journal this sweep cannot read: one line for the user (exit 2)."""


class Journal:
    def __init__(self, path: Path) -> None:
        self.path = path

    def load(self) -> dict[str, dict[str, Any]]:
        """Point id -> row of every point done; truncates a torn last line."""
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        whole = data[:data.rfind(b"\n") + 1]
        if len(whole) != len(data):
            with self.path.open("r+b") as f:
                f.truncate(len(whole))
        done: dict[str, dict[str, Any]] = {}
        for number, line in enumerate(whole.splitlines(), 1):
            try:
                entry = json.loads(line)
                done[entry["point"]] = entry["row"]
            except (ValueError, KeyError, TypeError):
                raise JournalError(f"{self.path}: line {number} is not a sweep record") from None
        return done

    def append(self, point: str, sets: list[str], row: dict[str, Any]) -> None:
        line = json.dumps({"point": point, "sets": sets, "row": row}, allow_nan=True) + "\n"
        with self.path.open("a") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
