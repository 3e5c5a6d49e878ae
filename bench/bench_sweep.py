"""`hil sweep` on this machine: the speed-up of 2 local workers over 1, and the same ≥ 200-run
sweep on the local cores and on a Dask cluster giving the same table.

    .venv/bin/python -m bench.bench_sweep                 # speed-up, 16 points of 12 s
    .venv/bin/python -m bench.bench_sweep --cluster       # + 200 points local vs Dask (~10 min)

Speed-up: the same spec run by the real command, `hil sweep SPEC --out DIR --workers N`,
timed from process start to exit, alternating 1 and 2 workers `--repeats` times; the figure
is the ratio of the medians. Cluster: a `dask scheduler` and two `dask worker --nthreads 1`
processes on 127.0.0.1, then `hil sweep --scheduler`; the two results.parquet must agree on
every column but host timing (hil.sweep.table.outcome_columns), value for value.
Prints JSON (and --md, the BENCHMARKS.md lines).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import pyarrow.parquet as pq  # noqa: E402
import yaml  # noqa: E402

from bench.bench_cycle import loadavg  # noqa: E402
from hil.sweep.table import outcome_columns  # noqa: E402

BIN = Path(sys.executable).parent


def speed_spec(points: int, duration_s: float) -> dict:
    return {"base": {"loop.duration_s": duration_s}, "grid": {"controller.kind": ["pid", "dtsmnac"]},
            "seeds": points // 2}


def cluster_spec(duration_s: float) -> dict:
    """2 controllers × 5 payloads × 20 fault seeds with frame drops: 200 runs."""
    return {"base": {"loop.duration_s": duration_s, "faults.drop_rate": 0.01},
            "grid": {"controller.kind": ["pid", "dtsmnac"], "plant.payload_kg": [0.0, 1.0, 2.0, 3.0, 4.0]},
            "seeds": 20}


def sweep(spec: Path, out: Path, *extra: str) -> float:
    """Wall time of one `hil sweep` command; raises if it fails."""
    started = time.perf_counter()
    subprocess.run([str(BIN / "hil"), "sweep", str(spec), "--out", str(out), "--no-progress", *extra],
                   check=True, capture_output=True, text=True)
    return time.perf_counter() - started


def speedup(tmp: Path, points: int, duration_s: float, repeats: int) -> dict:
    spec = tmp / "speed.yaml"
    spec.write_text(yaml.safe_dump(speed_spec(points, duration_s), sort_keys=False))
    times: dict[int, list[float]] = {1: [], 2: []}
    for r in range(repeats):
        for workers in (1, 2):
            times[workers].append(sweep(spec, tmp / f"speed-{workers}-{r}", "--workers", str(workers)))
    t1, t2 = statistics.median(times[1]), statistics.median(times[2])
    return {"points": points, "duration_s": duration_s, "repeats": repeats, "t1_s": times[1],
            "t2_s": times[2], "median_t1_s": t1, "median_t2_s": t2, "speedup": t1 / t2}


@contextlib.contextmanager
def dask_cluster(tmp: Path, workers: int = 2) -> Iterator[str]:
    """A scheduler and `workers` one-thread workers on 127.0.0.1; yields the address."""
    file = tmp / "scheduler.json"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(file.read_text())["address"]
        procs.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nworkers", str(workers),
                                       "--nthreads", "1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
            proc.wait(timeout=60)


def same_tables(a: Path, b: Path) -> tuple[bool, int]:
    ta, tb = pq.read_table(a / "results.parquet"), pq.read_table(b / "results.parquet")
    cols = outcome_columns(ta.column_names)
    return ta.column_names == tb.column_names and ta.select(cols).equals(tb.select(cols)), ta.num_rows


def cluster(tmp: Path, duration_s: float) -> dict:
    spec = tmp / "cluster.yaml"
    spec.write_text(yaml.safe_dump(cluster_spec(duration_s), sort_keys=False))
    local_s = sweep(spec, tmp / "local")
    with dask_cluster(tmp) as address:
        dask_s = sweep(spec, tmp / "dask", "--scheduler", address)
    identical, rows = same_tables(tmp / "local", tmp / "dask")
    return {"runs": rows, "duration_s": duration_s, "local_s": local_s, "dask_s": dask_s,
            "identical": identical}


def markdown(res: dict) -> str:
    s = res["speedup"]
    lines = [f"| `hil sweep`, {s['points']} points of {s['duration_s']:g} s, 1 → 2 local workers | "
             f"{s['median_t1_s']:.1f} s → {s['median_t2_s']:.1f} s | **{s['speedup']:.2f}×** (≥ 1.7×); "
             f"load average {res['loadavg_before']} before, {res['loadavg_after_speedup']} after |"]
    if "cluster" in res:
        c = res["cluster"]
        lines.append(f"| `hil sweep`, {c['runs']} runs of {c['duration_s']:g} s, local vs Dask (2 workers) | "
                     f"{c['local_s']:.0f} s / {c['dask_s']:.0f} s | tables identical: {c['identical']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--duration", type=float, default=12.0, help="loop.duration_s of each point")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--cluster", action="store_true", help="also the 200-run local vs Dask check")
    ap.add_argument("--cluster-duration", type=float, default=4.0)
    ap.add_argument("--md", action="store_true", help="print the BENCHMARKS.md rows too")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        res = {"loadavg_before": loadavg(),
               "speedup": speedup(Path(tmp), args.points, args.duration, args.repeats)}
        res["loadavg_after_speedup"] = loadavg()
        if args.cluster:
            res["cluster"] = cluster(Path(tmp), args.cluster_duration)
    print(json.dumps(res, indent=2))
    if args.md:
        print(markdown(res))
    return 0 if res.get("cluster", {}).get("identical", True) else 1


if __name__ == "__main__":
    sys.exit(main())
