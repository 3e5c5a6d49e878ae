"""`hil run`: one run, one log file (issue 27): a log is claimed exclusively before the bus is
touched, an existing one is refused (exit 2, one line) unless --overwrite, a replacing run
never shares a file with another, and default names of runs started in the same second differ."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil.log import logfile
from hil.log.mcapio import read_log

HIL = [sys.executable, "-m", "hil.cli"]
QUIET = ["run", "--no-progress"]


def start(*args: str, cwd: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen([*HIL, *QUIET, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=cwd)


def finish(proc: subprocess.Popen) -> tuple[int, str]:
    _, err = proc.communicate(timeout=300)
    return proc.returncode, err


def assert_whole(path: Path) -> None:
    """A log written by one run alone: complete, nothing skipped, every record its summary counts."""
    log = read_log(path, frames=False)
    assert log.complete and log.skipped == [] and log.bytes_after_footer == 0
    k = log.records["k"]
    assert len(k) == log.summary["records"] and k[0] == 0 and (np.diff(k) == 1).all()


def test_two_runs_on_one_log_at_once_one_is_refused_and_the_log_is_whole(tmp_path):
    log = tmp_path / "same.mcap"
    runs = [start("--duration", "1", "--log", str(log)) for _ in range(2)]
    results = sorted(finish(p) for p in runs)
    assert [code for code, _ in results] == [0, 2]
    assert results[1][1] == (f"hil run: log {log}: exists already (--overwrite replaces it, "
                             "or give another --log PATH)\n")
    assert_whole(log)


def test_an_existing_log_is_refused_before_the_bus_and_left_as_it_was(tmp_path):
    """Refused before the bus is opened: a bus with nobody on it and a 600 s start-up would hang."""
    log = tmp_path / "old.mcap"
    log.write_bytes(b"a log from before")
    r = subprocess.run([*HIL, *QUIET, "--duration", "0.1", "--log", str(log), "--set",
                        "bus.interface=virtual", "--set", "loop.startup_timeout_s=600"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and "--overwrite" in r.stderr
    assert log.read_bytes() == b"a log from before"


def test_overwrite_replaces_a_log_but_never_one_being_written(tmp_path):
    log = tmp_path / "x.mcap"
    writing = start("--duration", "60", "--pacing", "realtime", "--log", str(log))
    try:
        while log.stat().st_size == 0 if log.exists() else True:
            assert writing.poll() is None, writing.stderr.read()
            time.sleep(0.05)
        r = subprocess.run([*HIL, *QUIET, "--duration", "0.1", "--log", str(log), "--overwrite"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2
        assert r.stderr == (f"hil run: log {log}: another run is writing it (refusing to replace a log "
                            "being written)\n")
    finally:
        writing.send_signal(signal.SIGINT)
    assert finish(writing)[0] == 128 + signal.SIGINT
    first = read_log(log, frames=False)
    assert first.complete and first.summary["exit_code"] == 130
    r = subprocess.run([*HIL, *QUIET, "--duration", "0.2", "--log", str(log), "--overwrite"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert_whole(log)
    second = read_log(log, frames=False).summary
    assert (second["exit_code"], second["cycles"]) == (0, 200)


def test_two_overwriting_runs_at_once_never_share_the_file(tmp_path):
    log = tmp_path / "o.mcap"
    log.write_bytes(b"old")
    runs = [start("--duration", "1", "--log", str(log), "--overwrite") for _ in range(2)]
    codes = sorted(finish(p)[0] for p in runs)
    assert codes in ([0, 0], [0, 2])  # one after the other, or one refused while the other wrote
    assert_whole(log)


def test_default_names_of_runs_in_the_same_second_differ(tmp_path):
    path = tmp_path / "20260101-000000-pid.mcap"
    first = logfile.claim(path, False, numbered=True)
    second = logfile.claim(path, False, numbered=True)
    try:
        assert (first.path, second.path) == (path, tmp_path / "20260101-000000-pid-2.mcap")
    finally:
        first.discard()
        second.discard()
    assert list(tmp_path.iterdir()) == []


def test_two_runs_at_once_without_a_log_path_write_two_logs(tmp_path):
    runs = [start("--duration", "0.3", cwd=tmp_path) for _ in range(2)]
    assert [finish(p)[0] for p in runs] == [0, 0]
    logs = sorted((tmp_path / "logs").iterdir())
    assert len(logs) == 2
    for path in logs:
        assert_whole(path)


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_log_file_a_run_made_goes_with_a_run_that_never_starts(tmp_path, overwrite):
    """A file this run made is removed when it never logs; one it was to replace is kept."""
    path = tmp_path / "x.mcap"
    if overwrite:
        path.write_bytes(b"kept")
    claimed = logfile.claim(path, overwrite)
    assert claimed.created is not overwrite
    claimed.discard()
    assert path.exists() is overwrite and (not overwrite or path.read_bytes() == b"kept")
    assert os.listdir(tmp_path) == ([path.name] if overwrite else [])
