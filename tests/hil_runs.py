"""`hil` as real processes: a command run to its end, `hil inspect --json` read back, a run
started in its own session and finished, its last error line, what a safe stop says the log
keeps, and a 2 MB tmpfs to fill. Shared by the end-to-end tests of `hil run`, of what is never
lost at run time and of the inline writer."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

HIL = [sys.executable, "-m", "hil.cli"]


def hil(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout)


def inspect(log: Path) -> dict:
    out = hil("inspect", str(log), "--json")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


KEPT = re.compile(r"the log keeps at least the first (\d+) cycle records")


def start_run(log: Path, *args: str, cwd: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen([*HIL, "run", "--no-progress", "--log", str(log), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, cwd=cwd)


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=120)  # a hang guard, not a threshold
    return proc.returncode, out, err


def last_line(err: str) -> str:
    return err.strip().splitlines()[-1]


@pytest.fixture
def tiny_disk(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2M", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("needs root to mount a tmpfs")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=True)
