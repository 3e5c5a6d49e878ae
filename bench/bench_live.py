"""Loop-side cost of `hil run --live`, with and without a connected client, side by side.

    .venv/bin/python -m bench.bench_live [--runs 3] [--duration 5]

Realtime runs of the default config with `--live 0`, interleaved in one process run (these
VMs drift too much for anything else): no client; a client subscribed to every channel and
reading everything; a client subscribed to everything that never reads. Per case: the median
and p99 of the loop's own per-cycle work from the log (`compute_us`: decode + safety +
controller + encode; `latency_us`: SYNC sent to torque frames sent), the overruns, the
records dropped, and what the live server sent and dropped.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

from hil.log.mcapio import read_log

ROOT = Path(__file__).resolve().parent.parent
CASES = ("no client", "client reading", "client stalled")


def one_run(case: str, duration: float, log: Path) -> dict:
    cmd = [sys.executable, "-m", "hil.cli", "run", "--no-progress", "--pacing", "realtime", "--duration",
           str(duration), "--live", "0", "--log", str(log)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    url = None
    for line in proc.stderr:
        found = re.search(r"live: (ws://[\d.]+:\d+)", line)
        if found:
            url = found[1]
            break
    threading.Thread(target=proc.stderr.read, daemon=True).start()
    ws = None
    if case != "no client":
        ws = connect(url, subprotocols=["foxglove.websocket.v1"],
                     max_queue=1 if case == "client stalled" else 64)
        ws.recv()
        adverts = json.loads(ws.recv())["channels"]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": c["id"], "channelId": c["id"]}
                                                                 for c in adverts]}))
        if case == "client reading":
            threading.Thread(target=lambda: [None for _ in ws], daemon=True).start()
    proc.communicate(timeout=120)
    if ws is not None:
        ws.close()
    d = read_log(log, frames=False)
    r = d.records[d.records["flags"] == 0]
    s = d.summary
    c, lat = r["compute_us"], r["latency_us"]
    return {"compute_p50": float(np.median(c)), "compute_p99": float(np.percentile(c, 99)),
            "latency_p50": float(np.median(lat)), "latency_p99": float(np.percentile(lat, 99)),
            "overruns": int(s.get("overruns", 0)), "dropped_records": int(s["dropped_records"]),
            "live_sent": int(s.get("live_sent", 0)), "live_dropped": int(s.get("live_dropped", 0))}


def measure(runs: int = 3, duration: float = 5.0) -> dict[str, list[dict]]:
    """Every case `runs` times, interleaved (run 1 of each case, then run 2, ...)."""
    results: dict[str, list[dict]] = {c: [] for c in CASES}
    with tempfile.TemporaryDirectory(prefix="hil-live-") as tmp:
        for i in range(runs):
            for case in CASES:
                results[case].append(one_run(case, duration, Path(tmp) / f"{i}-{case[:8]}.mcap"))
    return results


def table(results: dict[str, list[dict]]) -> list[str]:
    """Markdown rows: per case the median over the runs of p50 / p99, the counts run by run."""
    keys = list(results[CASES[0]][0])
    lines = ["| case | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for case, runs in results.items():
        cells = [f"{statistics.median(r[k] for r in runs):.1f}" if k.endswith(("p50", "p99"))
                 else "/".join(str(r[k]) for r in runs) for k in keys]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=5.0)
    args = ap.parse_args()
    print("\n".join(table(measure(args.runs, args.duration))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
