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

The machine's floor, side by side: right after each case, under the same load, `cyclictest`
runs with the loop's period, priority (or SCHED_OTHER), CPU, mlockall and cycle count
(bench/cyclictest.py). The loop's wake-up jitter p99 / p99.9 are then given as ratios to
cyclictest's latency p99 / p99.9, and its overruns next to cyclictest's wake-ups later than
a period. The knobs (`KNOBS`, under load with SCHED_FIFO, each again beside its own
cyclictest): /dev/cpu_dma_latency held at 0, no pinning, the log writer at SCHED_FIFO below
the loop, a 1 ns timer slack (which only SCHED_OTHER threads have; the SCHED_OTHER case), and
SCHED_OTHER without the spin before the deadline.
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

from bench import cyclictest  # noqa: E402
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
# name -> (SCHED_FIFO, config keys it sets, what it changes); each runs under load, beside
# its own cyclictest
KNOBS = {
    "dma_latency": (True, (), "/dev/cpu_dma_latency held at 0 (no deep idle states)"),
    "unpinned": (True, ("realtime.cpu=null",), "realtime.cpu: null (no pinning, cyclictest without -a)"),
    "writer_fifo": (True, (), "the log writer at SCHED_FIFO 70 (the loop: 80)"),
    "timer_slack": (False, (), "SCHED_OTHER with a 1 ns timer slack (prctl PR_SET_TIMERSLACK)"),
    "no_spin": (False, ("loop.spin_us=0",), "SCHED_OTHER, loop.spin_us: 0 (sleep to the deadline, no spin)"),
}
WRITER_PRIORITY = 70
PR_SET_TIMERSLACK = 29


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


def _timer_slack_1ns() -> None:
    """preexec_fn: the child (and what it execs) gets a 1 ns timer slack (inherited)."""
    import ctypes

    ctypes.CDLL(None).prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)


def _children(pid: int) -> list[int]:
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return []
    kids = []
    for t in tasks:
        with contextlib.suppress(OSError, ValueError):
            kids += [int(c) for c in Path(f"/proc/{pid}/task/{t}/children").read_text().split()]
    return kids


def _writer_to_fifo(proc: subprocess.Popen, priority: int) -> str:
    """Give the run's writer process (its one child) SCHED_FIFO `priority` once it exists."""
    deadline = time.monotonic() + 20.0
    while proc.poll() is None and time.monotonic() < deadline:
        kids = _children(proc.pid)
        if kids:
            try:
                os.sched_setscheduler(kids[0], os.SCHED_FIFO, os.sched_param(priority))
            except OSError as err:
                return f"writer {kids[0]}: {err.strerror}"
            return f"writer {kids[0]} at SCHED_FIFO {priority}"
        time.sleep(0.01)
    return "no writer process seen"


def run_case(cycles: int, fifo: bool, load: bool, tmp: Path, torque_off: bool = True,
             knob: str | None = None) -> dict:
    """One real-time `hil run` case, then cyclictest with its settings under the same load."""
    from configs import load as load_config
    from hil.log.mcapio import read_log

    name = f"{'load' if load else 'idle'}-{'fifo' if fifo else 'other'}{'-' + knob if knob else ''}"
    path = tmp / f"rt-{name}.mcap"
    sets = [f"realtime.sched_fifo={'true' if fifo else 'false'}", *TIMING_SETS]
    if knob:
        sets += KNOBS[knob][1]
    cfg = load_config(None, sets)
    args = hil_cmd() + [
        "run", "--no-progress", "--pacing", "realtime", "--duration", str(cycles / 1000),
        "--log", str(path), *[a for kv in sets for a in ("--set", kv)],
    ]
    if torque_off:
        args.append("--torque-off")
    preexec = _timer_slack_1ns if knob == "timer_slack" else None
    ctx = contextlib.ExitStack()
    if load:
        ctx.enter_context(competing_load())
    if knob == "dma_latency" and not ctx.enter_context(cyclictest.cpu_dma_latency(0)):
        raise RuntimeError("cannot hold /dev/cpu_dma_latency (needs root)")
    knob_note = ""
    with ctx:
        la_before = loadavg()
        t0 = time.perf_counter()
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                                preexec_fn=preexec)
        if knob == "writer_fifo":
            knob_note = _writer_to_fifo(proc, WRITER_PRIORITY)
        _, stderr = proc.communicate()
        wall = time.perf_counter() - t0
        la_after = loadavg()
        floor = None
        if cyclictest.available():
            rt = cfg.realtime
            floor = cyclictest.run(cycles, round(cfg.loop.period_s * 1e6), rt.priority if fifo else None,
                                   rt.cpu, rt.mlockall, preexec_fn=preexec)
    if proc.returncode not in (0, 1) or not path.exists():
        raise RuntimeError(f"hil run exited {proc.returncode}: {stderr.strip()[-300:]}")
    log = read_log(path)
    rec = log.records
    summary = log.summary or {}
    rt = log.metadata.get("realtime") or {}
    out = {
        "fifo": fifo,
        "load": load,
        "knob": knob,
        "knob_note": knob_note or (KNOBS[knob][2] if knob else ""),
        "torque_off": torque_off,
        "exit_code": proc.returncode,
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
        "floor": None if floor is None else floor_figures(out_jitter=pct(rec["wake_jitter_us"]),
                                                          overruns=int(rec["overruns"].astype(np.int64).sum()),
                                                          floor=floor, period_us=cfg.loop.period_s * 1e6),
    }
    with contextlib.suppress(OSError):
        path.unlink()
    return out


def floor_figures(out_jitter: dict, overruns: int, floor: dict, period_us: float) -> dict:
    """cyclictest's distribution, and the loop's figures as ratios to it."""
    lat = floor["latency_us"]
    c = pct(lat)

    def ratio(a: float, b: float) -> float:
        return a / b if b > 0 else float("nan")

    over = int((lat > period_us).sum())
    return {
        "command": floor["command"],
        "latency_us": c,
        "over_period": over,
        "ratio_p99": ratio(out_jitter["p99"], c["p99"]),
        "ratio_p999": ratio(out_jitter["p999"], c["p999"]),
        "ratio_overruns": ratio(overruns, over),
    }


def measure(cycles: int = 100_000, knob_cycles: int | None = None) -> dict:
    """The four cases, then the knobs (under load, `knob_cycles` each: default cycles // 3)."""
    res: dict = {"cycles_wanted": cycles, "cyclictest": cyclictest.available(),
                 "knob_cycles": knob_cycles or max(1, cycles // 3)}
    with tempfile.TemporaryDirectory() as d:
        for load, fifo in ((c[0] == "load", c[1]) for c in CASES):
            res[f"{'load' if load else 'idle'}_{'fifo' if fifo else 'other'}"] = run_case(
                cycles, fifo, load, Path(d)
            )
        res["knobs"] = {name: run_case(res["knob_cycles"], fifo, True, Path(d), knob=name)
                        for name, (fifo, _, _) in KNOBS.items()}
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=100_000)
    ap.add_argument("--knob-cycles", type=int, default=None)
    args = ap.parse_args()
    print(json.dumps(measure(args.cycles, args.knob_cycles), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
