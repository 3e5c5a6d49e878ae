"""Real-time pacing on the embedded emulator: wake-up jitter, cycle time and overruns.

    .venv/bin/python -m bench.bench_realtime [--cycles N]

Each case is one `hil run --pacing realtime --duration N/1000` (the real command: its own
real-time setup, logging on), read back from its log: per cycle `wake_jitter_us` (wake-up
minus the absolute deadline), `cycle_us` (SYNC to SYNC), `compute_us` (decode .. encode),
`latency_us` (SYNC sent -> torque frames sent) and the overruns (periods skipped). Cases:
SCHED_FIFO 80 on / off (mlockall, pinning to CPU 1 and the GC freeze stay on), idle and
under a competing load of one busy process per core (`yes > /dev/null`, SCHED_OTHER).
`loop.overruns_trip` is raised so that a case with overruns keeps running and counts them
instead of ending in the (correct) safe stop after 10 consecutive ones.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_cycle import loadavg, pct  # noqa: E402

# Timing, not trips, is measured here (trips have their own tests): an overrun or a starved
# loop must not end the run early. Why each one would, against the embedded emulator whose
# clock advances one period per SYNC: after an overrun the pacer skips the reference ahead
# while the emulated arm did not move (a step in the error the controller answers with a
# burst of speed), and the drives' heartbeats arrive per emulated 100 ms, which a starved
# loop measures on the monotonic clock as too old. So: torque off (the controller still runs
# every cycle, its torque is not applied: the arm rests), and no overrun / heartbeat trips.
TIMING_SETS = ("loop.overruns_trip=1000000000", "protocol.heartbeat_timeout_ms=1000000")
CASES = (("idle", True), ("idle", False), ("load", True), ("load", False))


@contextlib.contextmanager
def competing_load(n: int | None = None):
    """One `yes > /dev/null` per core (SCHED_OTHER); stopped by pid on exit."""
    n = n or os.cpu_count() or 1
    procs = [
        subprocess.Popen(["yes"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(n)
    ]
    try:
        time.sleep(0.2)
        yield [pr.pid for pr in procs]
    finally:
        for pr in procs:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pr.pid, signal.SIGTERM)
        for pr in procs:
            pr.wait()


def hil_cmd() -> list[str]:
    hil = ROOT / ".venv" / "bin" / "hil"
    return [str(hil)] if hil.exists() else [sys.executable, "-m", "hil.cli"]


def run_case(cycles: int, fifo: bool, load: bool, tmp: Path, torque_off: bool = True) -> dict:
    from hil.log.mcapio import read_log

    path = tmp / f"rt-{'load' if load else 'idle'}-{'fifo' if fifo else 'other'}.mcap"
    args = hil_cmd() + [
        "run",
        "--no-progress",
        "--pacing",
        "realtime",
        "--duration",
        str(cycles / 1000),
        "--log",
        str(path),
        "--set",
        f"realtime.sched_fifo={'true' if fifo else 'false'}",
        *[a for kv in TIMING_SETS for a in ("--set", kv)],
    ]
    if torque_off:
        args.append("--torque-off")
    ctx = competing_load() if load else contextlib.nullcontext()
    with ctx:
        la_before = loadavg()
        t0 = time.perf_counter()
        r = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        la_after = loadavg()
    if r.returncode not in (0, 1) or not path.exists():
        raise RuntimeError(f"hil run exited {r.returncode}: {r.stderr.strip()[-300:]}")
    log = read_log(path)
    rec = log.records
    summary = log.summary or {}
    rt = log.metadata.get("realtime") or {}
    out = {
        "fifo": fifo,
        "load": load,
        "torque_off": torque_off,
        "exit_code": r.returncode,
        "wall_s": wall,
        "exit_reason": summary.get("exit_reason", "?"),
        "cycles": int(len(rec)),
        "wake_jitter_us": pct(rec["wake_jitter_us"]),
        "cycle_us": pct(rec["cycle_us"][1:]),
        "compute_us": pct(rec["compute_us"]),
        "latency_us": pct(rec["latency_us"]),
        "overruns": int(rec["overruns"].astype(np.int64).sum()),
        "overrun_cycles": int((rec["overruns"] > 0).sum()),
        "late_cycles_over_1100us": int((rec["cycle_us"][1:] > 1100).sum()),
        "rt": {k: v.get("detail", "") if isinstance(v, dict) else str(v) for k, v in rt.items()},
        "rt_ok": {k: bool(v.get("ok")) for k, v in rt.items() if isinstance(v, dict)},
        "loadavg_before": la_before,
        "loadavg_after": la_after,
    }
    with contextlib.suppress(OSError):
        path.unlink()
    return out


def measure(cycles: int = 100_000) -> dict:
    res: dict = {"cycles_wanted": cycles}
    with tempfile.TemporaryDirectory() as d:
        for load, fifo in ((c[0] == "load", c[1]) for c in CASES):
            res[f"{'load' if load else 'idle'}_{'fifo' if fifo else 'other'}"] = run_case(
                cycles, fifo, load, Path(d)
            )
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=100_000)
    args = ap.parse_args()
    print(json.dumps(measure(args.cycles), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
