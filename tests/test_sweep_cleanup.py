"""`hil sweep` (hil/sweep/engine.py, hil/sweep/scratch.py): what a sweep leaves behind, with real
processes and real signals: SIGINT or SIGTERM mid-point ends it with 128 + signal and no
run.mcap in the temporary directory; a worker killed mid-point (an exception in the sweep) too;
a SIGKILL of the sweep's process group leaves a scratch directory that the next sweep removes;
and no process of a sweep holds a named semaphore (/dev/shm/sem.*), so none can outlive it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml

from hil.sweep.engine import JOURNAL
from hil.sweep.scratch import PREFIX, Scratch, remove_stale

ROOT = Path(__file__).resolve().parent.parent
# Points long enough (about a second each on a fast machine) that the window the test waits
# for, a point journalled while another's log is open, lasts rounds rather than milliseconds.
SPEC = {"base": {"loop.duration_s": 12}, "seeds": 6}


def start(tmp_path: Path, workers: int = 2, **popen) -> tuple[subprocess.Popen, Path]:
    """`hil sweep` with its own temporary directory; returns it once a run is mid-point (a
    point done and a run's log being written)."""
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(SPEC))
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    cmd = [sys.executable, "-m", "hil.cli", "sweep", str(spec), "--out", str(tmp_path / "out"),
           "--workers", str(workers), "--no-progress"]
    sweep = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "TMPDIR": str(tmp)}, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, **popen)
    journal = tmp_path / "out" / JOURNAL
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not (journal.exists() and journal.read_text().count("\n") >= 1
                                               and list(tmp.rglob("run.mcap"))):
        if sweep.poll() is not None:
            out, err = sweep.communicate()
            pytest.fail(f"the sweep ended (exit {sweep.returncode}) before a run was mid-point:\n{err}")
        time.sleep(0.02)
    assert list(tmp.rglob("run.mcap")), "no run was ever mid-point"
    return sweep, tmp


def semaphores(pid: int) -> list[str]:
    """The named POSIX semaphores the sweep `pid` and its workers have mapped (a child that
    ended meanwhile has none)."""
    found = []
    for proc in [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]:
        try:
            maps = Path(f"/proc/{proc.pid}/maps").read_text()
        except FileNotFoundError:
            continue
        found += [line.split()[-1] for line in maps.splitlines() if "/dev/shm/sem." in line]
    return found


def left(tmp: Path) -> list[Path]:
    return sorted(tmp.rglob("*"))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_point_ends_the_sweep_and_leaves_nothing(sig, tmp_path):
    sweep, tmp = start(tmp_path)
    assert semaphores(sweep.pid) == []
    sweep.send_signal(sig)
    _, err = sweep.communicate(timeout=120)
    assert sweep.returncode == 128 + sig, err
    assert err.strip().splitlines()[-1].startswith("hil sweep: interrupted"), err
    assert left(tmp) == []


def test_a_worker_killed_mid_point_is_exit_1_and_leaves_nothing(tmp_path):
    sweep, tmp = start(tmp_path, workers=1)
    (worker,) = [p for p in psutil.Process(sweep.pid).children() if "spawn_main" in " ".join(p.cmdline())]
    os.kill(worker.pid, signal.SIGKILL)
    _, err = sweep.communicate(timeout=120)
    assert sweep.returncode == 1 and "died (exit code -9)" in err, err
    assert left(tmp) == []


def test_a_killed_process_group_leaves_a_scratch_directory_the_next_sweep_removes(tmp_path):
    sweep, tmp = start(tmp_path, start_new_session=True)
    workers = psutil.Process(sweep.pid).children(recursive=True)
    os.killpg(sweep.pid, signal.SIGKILL)
    sweep.communicate(timeout=60)
    psutil.wait_procs(workers, timeout=120)  # a worker has its own group: it ends its point, then exits
    (stale,) = tmp.glob(PREFIX + "*")
    cmd = [sys.executable, "-m", "hil.cli", "sweep", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "out"),
           "--workers", "1", "--no-progress"]
    again = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "TMPDIR": str(tmp)}, capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert not stale.exists() and left(tmp) == []


def test_a_living_sweeps_scratch_directory_is_never_stale(tmp_path):
    mine = Scratch()
    try:
        assert mine.path not in remove_stale(mine.path.parent) and mine.path.is_dir()
    finally:
        mine.remove()
    assert not mine.path.exists()
