"""hil/log/logger.py and hil/log/writer.py: CycleLogger end to end: a real writer process, a real
MCAP file, read back exactly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from configs import load as load_config
from configs import to_dict
from hil.log.logger import CycleLogger, RingSizes
from hil.log.mcapio import PartialLogWarning, read_log
from hil.log.record import CYCLE_DTYPE, new_record
from hil.offline.recover import recover_log
from hil.offline.summary import inspect_log

ROOT = Path(__file__).resolve().parent.parent


def _fill(rec: np.ndarray, k: int) -> None:
    rec["k"] = k
    rec["t"] = k * 1e-3
    rec["q"] = (np.sin(k * 1e-3), np.cos(k * 1e-3))
    rec["e"] = (1e-3, -2e-3)
    rec["mono_ns"] = 10_000_000 + k * 1_000_000
    rec["statusword"] = (0x27, 0x27)


def test_records_frames_weights_events_read_back_exactly(tmp_path):
    cfg = load_config()
    path = tmp_path / "run.mcap"
    log = CycleLogger.start(path, cfg, {"git_commit": "abc123", "realtime": {"sched_fifo": False}},
                            "loop:\n  period_s: 0.001\n", n_weights=6)
    n = 3000
    rec = new_record()
    sent = np.zeros(n, CYCLE_DTYPE)
    frames = []
    for k in range(n):
        _fill(rec, k)
        sent[k] = rec
        assert log.record(rec)
        for node in (1, 2):
            data = bytes([k & 0xFF, node, 3, 4, 5, 6, 7, 8])
            assert log.frame(int(rec["mono_ns"]) + node, 0x180 + node, data, 0)
            frames.append((int(rec["mono_ns"]) + node, 0x180 + node, data, 0, 0))
        assert log.frame(int(rec["mono_ns"]) + 9, 0x201, b"\x0f\x00", 1, 0)
        frames.append((int(rec["mono_ns"]) + 9, 0x201, b"\x0f\x00", 1, 0))
        if k % 10 == 0:
            assert log.weights(k, k * 1e-3, np.arange(6.0) * k)
        if k % 1000 == 0:
            log.event(k * 1e-3, "state", f"lap {k // 1000}")
    log.frame(1, 0x81, b"", 0, 1)  # an error frame with no data
    frames.append((1, 0x81, b"", 0, 1))
    stats = log.close({"cycles": n, "exit_reason": "duration reached"})
    assert log.close({"ignored": True}) == stats  # idempotent
    assert log.record(rec) is False and log.frame(0, 1, b"", 0) is False  # after close: refused
    assert stats["records"] == n and stats["dropped_records"] == 0 and stats["dropped_frames"] == 0

    d = read_log(path)
    assert d.complete
    assert d.records.tobytes() == sent.tobytes()
    assert len(d.frames) == len(frames)
    for got, (t_ns, cid, data, direction, flags) in zip(d.frames, frames, strict=True):
        assert (int(got["t_ns"]), int(got["can_id"]), int(got["direction"]), int(got["flags"])) == (
            t_ns, cid, direction, flags)
        assert bytes(got["data"][: got["dlc"]]) == data
    assert d.weights["k"].tolist() == list(range(0, n, 10))
    assert np.array_equal(d.weights["w"][5], np.arange(6.0) * 50)
    assert [(e["t"], e["kind"], e["detail"]) for e in d.events] == [(0.0, "state", "lap 0"),
                                                                    (1.0, "state", "lap 1"),
                                                                    (2.0, "state", "lap 2")]
    assert d.metadata["git_commit"] == "abc123" and d.metadata["realtime"] == {"sched_fifo": False}
    assert d.config == to_dict(cfg)
    assert d.summary["exit_reason"] == "duration reached" and d.summary["records"] == n
    assert [(a.name, a.data) for a in d.attachments] == [("config.yaml", b"loop:\n  period_s: 0.001\n")]
    assert d.message_counts["/joint_states"] == n // cfg.log.joint_states_every


def test_fast_producer_loses_nothing_with_a_ring_big_enough(tmp_path):
    """600k records (10 min at 1 kHz) pushed as fast as Python can, the writer draining."""
    n = 600_000
    log = CycleLogger.start(tmp_path / "big.mcap", load_config(), {}, "", n_weights=0,
                            rings=RingSizes(records=n))
    rec = new_record()
    ok = 0
    for k in range(n):
        rec["k"] = k
        rec["t"] = k * 1e-3
        ok += log.record(rec)
    stats = log.close({"cycles": n})
    assert ok == n and log.dropped_records == 0 and stats["records"] == n
    with warnings.catch_warnings():
        # a writer that fell behind (its ring far from empty) still closes every chunk at its
        # size: none beyond what the reader accepts of a chunk, nothing read as partial
        warnings.simplefilter("error", PartialLogWarning)
        d = read_log(tmp_path / "big.mcap")
    assert np.array_equal(d.records["k"], np.arange(n))


def test_small_ring_drops_are_counted_and_blocking_mode_waits(tmp_path):
    cfg = load_config()
    rec = new_record()
    lossy = CycleLogger.start(tmp_path / "lossy.mcap", cfg, {}, "", 0, rings=RingSizes(records=4))
    accepted = 0
    for k in range(20000):
        rec["k"] = k
        accepted += lossy.record(rec)
    stats = lossy.close({})
    assert stats["dropped_records"] == 20000 - accepted == lossy.dropped_records
    d = read_log(tmp_path / "lossy.mcap")
    assert len(d.records) == accepted and d.summary["dropped_records"] == 20000 - accepted

    blocking = CycleLogger.start(tmp_path / "lockstep.mcap", cfg, {}, "", 0,
                                 rings=RingSizes(records=4), blocking=True)
    for k in range(20000):
        rec["k"] = k
        assert blocking.record(rec)
    stats = blocking.close({})
    assert stats["dropped_records"] == 0 and stats["records"] == 20000


def test_bad_path_is_one_line_oserror(tmp_path):
    with pytest.raises(OSError, match="log .*missing"):
        CycleLogger.start(tmp_path / "missing" / "x.mcap", load_config(), {}, "", 0)


# A bridge stand-in: logs 1500 cycles, waits for the writer's time-based flush, says how
# far it got, then keeps the log open forever (until the test kills it).
_CHILD = """
import sys, time, json
from pathlib import Path
from configs import load as load_config
from hil.log.logger import CycleLogger
from hil.log.record import new_record
log = CycleLogger.start(Path(sys.argv[1]), load_config(), {}, "", 0)
rec = new_record()
for k in range(1500):
    rec["k"] = k; rec["t"] = k * 1e-3; rec["mono_ns"] = k * 1000000
    log.record(rec)
    log.frame(k * 1000000, 0x181, b"\\x01\\x02", 0)
log.event(1.4, "state", "running")
time.sleep(1.5)
print(json.dumps({"writer": log.writer_pid, "pushed": 1500}), flush=True)
time.sleep(600)
"""


def _start_child(path: Path) -> tuple[subprocess.Popen, dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, env=env)
    info = json.loads(child.stdout.readline())
    return child, info


def _wait_gone(pid: int, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    raise AssertionError(f"process {pid} still alive")


def test_sigkill_of_bridge_and_writer_leaves_a_readable_unfinished_log(tmp_path):
    path = tmp_path / "torn.mcap"
    child, info = _start_child(path)
    os.kill(info["writer"], signal.SIGKILL)
    child.kill()
    child.wait()
    d = inspect_log(path)
    assert d["complete"] is False
    assert 0 < d["cycles"] <= info["pushed"]
    assert d["missing_records"] == 0 and d["t_first_s"] == 0.0  # a clean prefix of the run
    assert d["drop_counts_known"] is False and d["exit_reason"].startswith("unknown")
    rep = recover_log(path, tmp_path / "fixed.mcap")
    fixed = inspect_log(tmp_path / "fixed.mcap")
    assert fixed["complete"] is True and fixed["cycles"] == rep["cycles"] == d["cycles"]


def test_sigkill_of_bridge_alone_lets_the_writer_finish_the_file(tmp_path):
    path = tmp_path / "orphan.mcap"
    child, info = _start_child(path)
    child.kill()
    child.wait()
    _wait_gone(info["writer"])
    d = read_log(path)
    assert d.complete
    assert len(d.records) == info["pushed"] and len(d.frames) == info["pushed"]
    assert d.summary["exit_reason"] == "bridge process died"
    assert [e["detail"] for e in d.events] == ["running"]
