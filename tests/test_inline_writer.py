"""`log.writer: inline` (the sweep's writer): the loop drains the rings into the file itself.
Same log content as the writer process, the same safe stop when the disk fills, refused where
the loop has a deadline."""

from __future__ import annotations

import hil_runs
import numpy as np
from hil_runs import KEPT, finish, hil, last_line, start_run

from configs import load as load_config
from hil.log.mcapio import read_log
from hil.runtime.run import run
from tools.logdiff import differences

tiny_disk = hil_runs.tiny_disk  # the fixture: a 2 MB tmpfs

SETS = ["loop.duration_s=4", "loop.progress=false", "faults.drop_rate=0.01", "plant.encoder_noise_counts=1"]


def test_an_inline_log_holds_what_the_writer_process_writes(tmp_path):
    logs = {}
    for writer in ("process", "inline"):
        path = tmp_path / f"{writer}.mcap"
        summary = run(load_config(None, [*SETS, f"log.writer={writer}", f"log.path={path}"]))
        assert summary["exit_code"] == 0
        logs[writer] = read_log(path)
    a, b = logs["process"], logs["inline"]
    assert len(a.records) > 4000  # the approach and the laps, then the stop ramp
    assert differences(str(tmp_path / "process.mcap"), str(tmp_path / "inline.mcap")) == []
    assert np.array_equal(a.weights["w"], b.weights["w"])
    assert [(e["t"], e["kind"], e["detail"]) for e in a.events] \
        == [(e["t"], e["kind"], e["detail"]) for e in b.events]
    assert a.complete and b.complete
    counts = ("records", "frames", "events", "weights", "joint_states", "dropped_records", "exit_reason")
    assert {k: a.summary[k] for k in counts} == {k: b.summary[k] for k in counts}


def test_a_full_disk_under_an_inline_writer_is_a_safe_stop_that_says_what_the_log_keeps(tiny_disk):
    log = tiny_disk / "x.mcap"
    code, _, err = finish(start_run(log, "--duration", "30", "--set", "log.writer=inline"))
    assert code == 1 and "Traceback" not in err
    line = last_line(err)
    assert line.startswith("stopped: log_lost: log writer failed: OSError: [Errno 28] No space left on "
                           "device; the log keeps at least the first")
    kept = int(KEPT.search(line).group(1))
    records = read_log(log, frames=False).records
    assert len(records) >= kept > 0 and np.array_equal(records["k"], np.arange(len(records)))


def test_an_inline_writer_is_refused_with_a_deadline():
    out = hil("run", "--pacing", "realtime", "--set", "log.writer=inline")
    assert out.returncode == 2
    assert out.stderr.strip() == ("hil run: config key 'log.writer': inline needs loop.pacing lockstep: "
                                  "with a deadline the writer must not run on the loop's thread")
