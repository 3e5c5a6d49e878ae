"""bench/run_all.py: smoke test of the benchmark suite: `python -m bench.run_all --quick` runs
every part and writes a report with every section. Behaviour only: no timing thresholds
(docs/design.md §10)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_run_all_quick_writes_every_section(tmp_path):
    sys.path.insert(0, str(ROOT))
    from bench.run_all import SECTIONS

    out = tmp_path / "BENCHMARKS.md"
    raw = tmp_path / "results.json"
    r = subprocess.run(
        [sys.executable, "-m", "bench.run_all", "--quick", "--out", str(out), "--json", str(raw)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    text = out.read_text()
    for section in SECTIONS:
        assert section in text, f"missing section {section!r}"
    assert "Parts that failed" not in text, text
    assert "_failed in this run_" not in text
    assert "`--quick`" in text  # the report names the command that made it
    for needle in (
        "| cpu |",
        "| kernel |",
        "| python |",
        "load average",
        "DTSMNAC",
        "PID",
        "canopen peer",
        "SCHED_FIFO",
        "synthetic",
    ):
        assert needle in text, needle
    assert raw.stat().st_size > 0


def test_emulator_replay_is_deterministic_and_replays_every_sync():
    """bench_instructions' emulator figure rests on this: the master's recorded frames, fed to a
    fresh emulator, make it send the same frames again (so its fingerprint shows a change of
    behaviour), one SYNC per recorded SYNC."""
    sys.path.insert(0, str(ROOT))
    from bench.bench_instructions import recorded_frames, replay

    frames = recorded_frames("pid", 200)
    syncs_sent = sum(1 for cob, _ in frames if cob == 0x80)
    first, syncs = replay(frames, 1)
    again, _ = replay(frames, 2)
    assert syncs == syncs_sent > 200  # the control cycles, and the bring-up's before them
    assert first == again
    assert replay(frames[: len(frames) // 2], 1)[0] != first
