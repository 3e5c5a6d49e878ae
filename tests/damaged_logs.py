"""Real logs from `hil run` in chunks of a chosen size, bytes damaged in them (a hypothesis
strategy of damage and its application), and the one-line error an offline tool must give.
Shared by the tests of damaged logs and of what a log may claim."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from hypothesis import strategies as st

HIL = [sys.executable, "-m", "hil.cli"]


def hil(*args: str, stdin=None) -> subprocess.CompletedProcess:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=120, stdin=stdin)


def chunked_log(path: Path, duration_s: float, chunk_size: int) -> Path:
    """A real lockstep log from `hil run` at `path`, in chunks of chunk_size bytes."""
    r = hil("run", "--no-progress", "--duration", str(duration_s), "--set", f"log.chunk_size={chunk_size}",
            "--log", str(path))
    assert r.returncode == 0, r.stderr
    return path


def one_line_error(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    return r.stderr





damage = st.lists(
    st.tuples(st.sampled_from(["flip", "zero", "random", "cut", "drop"]), st.floats(0, 1),
              st.integers(1, 64), st.binary(min_size=64, max_size=64)),
    min_size=1, max_size=3)


def damaged(src: Path, damage: list, dst: Path) -> Path:
    """`src` with each (kind, where, n, noise) of `damage` done to its bytes, written to dst."""
    b = bytearray(src.read_bytes())
    for kind, where, n, noise in damage:
        at = int(where * (len(b) - 1))
        if kind == "flip":
            b[at:at + n] = bytes(x ^ 0xFF for x in b[at:at + n])
        elif kind == "zero":
            b[at:at + n] = bytes(len(b[at:at + n]))
        elif kind == "random":
            b[at:at + n] = noise[:len(b[at:at + n])]
        elif kind == "cut":
            del b[at:]
        else:
            del b[at:at + n]
    dst.write_bytes(bytes(b))
    return dst
