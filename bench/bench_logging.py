"""Logging benchmark: what logging costs the loop, how fast the writer is, how big and how fast
to read the logs are.

    .venv/bin/python bench/bench_logging.py            # full: includes a synthetic 1-hour log
    .venv/bin/python bench/bench_logging.py --quick    # 10-minute log only

Figures: loop-side cost of one cycle's logging (record() + 5 × frame()) in µs, median and
p99.9, with the writer process draining concurrently; writer throughput in records/s (each
record with 5 frames, joint states every 10th; the writer's own code path, in-process);
log size per minute of a 1 kHz run; `hil inspect` wall time on synthetic 10-minute and
1-hour logs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from configs import load as load_config  # noqa: E402
from configs import to_dict  # noqa: E402
from hil.log import channels as ch  # noqa: E402
from hil.log import mcapio  # noqa: E402
from hil.log.logger import CycleLogger, RingSizes  # noqa: E402
from hil.log.record import CYCLE_DTYPE, new_record  # noqa: E402
from hil.offline.summary import inspect_log  # noqa: E402

FRAMES_PER_CYCLE = 5  # SYNC + 2 TPDO + 2 RPDO
N_WEIGHTS = 20


def synthetic_records(k0: int, n: int, period_s: float = 0.001, seed: int = 0) -> np.ndarray:
    """Plausible cycle records (a tracked ellipse with small noisy errors): compress like real ones."""
    rng = np.random.default_rng(seed + k0)
    k = np.arange(k0, k0 + n)
    t = k * period_s
    r = np.zeros(n, CYCLE_DTYPE)
    r["k"], r["t"] = k, t
    w = 2 * np.pi * t / 10.0
    r["xy_ref"] = np.stack([0.3 * np.cos(w), 0.55 + 0.2 * np.sin(w)], axis=1)
    r["xy"] = r["xy_ref"] + rng.normal(0, 2e-4, (n, 2))
    r["q_ref"] = np.stack([np.sin(w), 1.0 + 0.5 * np.cos(w)], axis=1)
    r["e"] = rng.normal(0, 1e-4, (n, 2))
    r["q"] = r["q_ref"] + r["e"]
    r["s"] = r["e"] * 3
    r["tau_cmd"] = np.stack([20 * np.sin(w), 8 * np.cos(w)], axis=1) + rng.normal(0, 0.1, (n, 2))
    r["tau_ctrl"] = r["tau_act"] = r["tau_cmd"]
    r["internals"] = rng.normal(0, 1, (n, 8))
    r["mono_ns"] = 1_000_000_000 + k * 1_000_000
    r["compute_us"] = rng.gamma(9, 5, n)
    r["latency_us"] = 300 + rng.gamma(4, 10, n)
    r["cycle_us"] = 1000 + rng.normal(0, 5, n)
    r["bus_load"] = 0.52
    r["statusword"] = 0x27
    return r


def synthetic_frames(recs: np.ndarray) -> np.ndarray:
    f = np.zeros(len(recs) * FRAMES_PER_CYCLE, ch.FRAME_DTYPE)
    base = np.repeat(recs["mono_ns"], FRAMES_PER_CYCLE)
    f["t_ns"] = base + np.tile(np.arange(FRAMES_PER_CYCLE) * 100_000, len(recs))
    f["can_id"] = np.tile([0x080, 0x181, 0x182, 0x201, 0x202], len(recs))
    f["dlc"] = np.tile([1, 8, 8, 4, 4], len(recs))
    f["direction"] = np.tile([1, 0, 0, 1, 1], len(recs))
    f["data"][:, 0] = np.repeat(recs["k"] % 240 + 1, FRAMES_PER_CYCLE)
    return f


def write_synthetic_log(path: Path, seconds: float, batch: int = 1000) -> dict:
    """A log of `seconds` at 1 kHz through the writer's own code (LogWriter), in-process."""
    cfg = load_config()
    out = mcapio.LogWriter(path, cfg.log.compression, cfg.log.chunk_size)
    out.add_standard_channels(ch.LogShape(N_WEIGHTS, joint_states=True))
    out.metadata(ch.METADATA_NAME, {"format": ch.LOG_FORMAT, "config": to_dict(cfg), "n_weights": N_WEIGHTS})
    out.attachment(*ch.CONFIG_ATTACHMENT, b"# synthetic\n")
    n = int(round(seconds * 1000))
    wd = ch.weights_dtype(N_WEIGHTS)
    t0 = time.perf_counter()
    for k0 in range(0, n, batch):
        recs = synthetic_records(k0, min(batch, n - k0))
        out.write(ch.CYCLE, recs)
        out.write(ch.JOINT_STATES, recs[recs["k"] % 10 == 0], ["j1", "j2"])
        out.write(ch.FRAMES, synthetic_frames(recs), ch.robot_ns(float(recs["t"][0])))
        w = np.zeros(len(recs) // 10, wd)
        w["k"], w["t"] = recs["k"][::10], recs["t"][::10]
        w["w"] = np.sin(recs["t"][::10, None] + np.arange(N_WEIGHTS))
        out.write(ch.WEIGHTS, w)
    out.finish({"cycles": n, "exit_reason": "synthetic", "dropped_records": 0})
    dt = time.perf_counter() - t0
    return {"records": n, "seconds": dt, "bytes": path.stat().st_size}


def loop_side_cost(cycles: int, tmp: Path) -> dict:
    """µs per cycle of record() + 5 × frame(), the writer process draining meanwhile."""
    log = CycleLogger.start(tmp / "loop.mcap", load_config(), {}, "", 0, rings=RingSizes(records=cycles + 1))
    rec = new_record()
    data = b"\x01\x02\x03\x04\x05\x06\x07\x08"
    cost = np.zeros(cycles, np.int64)
    empty = np.zeros(cycles, np.int64)
    clock = time.perf_counter_ns
    for k in range(cycles):
        rec["k"] = k
        rec["t"] = k * 1e-3
        t0 = clock()
        log.record(rec)
        for i in range(FRAMES_PER_CYCLE):
            log.frame(t0, 0x180 + i, data, 0)
        t1 = clock()
        cost[k] = t1 - t0
        empty[k] = clock() - t1  # same conditions, nothing measured: the machine's own tail
        while clock() - t0 < 20_000:  # ~50 kHz: leaves the writer room, like a loop waiting on I/O
            pass
    t_close = time.perf_counter()
    stats = log.close({})
    close_s = time.perf_counter() - t_close
    us = cost / 1e3
    return {
        "record_frames_us_median": float(np.median(us)),
        "record_frames_us_p999": float(np.percentile(us, 99.9)),
        "record_frames_us_max": float(us.max()),
        "empty_interval_us_p999": float(np.percentile(empty / 1e3, 99.9)),
        "empty_interval_us_max": float(empty.max() / 1e3),
        "dropped": stats["dropped_records"] + stats["dropped_frames"],
        "close_s": close_s,
    }


def record_only_cost(cycles: int, tmp: Path) -> dict:
    log = CycleLogger.start(tmp / "rec.mcap", load_config(), {}, "", 0, rings=RingSizes(records=cycles + 1))
    rec = new_record()
    t0 = time.perf_counter_ns()
    for k in range(cycles):
        rec["k"] = k
        log.record(rec)
    per = (time.perf_counter_ns() - t0) / cycles / 1e3
    log.close({})
    return {"record_us_mean": per}


def measure(loop_cycles: int = 20000, hour: bool = True) -> dict:
    """Every figure of this benchmark, as a dict (see the module docstring)."""
    res: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        res.update(loop_side_cost(loop_cycles, tmp))
        res.update(record_only_cost(200_000, tmp))
        minute = write_synthetic_log(tmp / "minute.mcap", 60.0)
        res["writer_records_per_s"] = minute["records"] / minute["seconds"]
        res["log_bytes_per_minute"] = minute["bytes"]
        for label, seconds in (("10min", 600.0), ("1h", 3600.0)) if hour else (("10min", 600.0),):
            p = tmp / f"{label}.mcap"
            write_synthetic_log(p, seconds)
            t0 = time.perf_counter()
            info = inspect_log(p)
            res[f"inspect_{label}_s"] = time.perf_counter() - t0
            res[f"inspect_{label}_cycles"] = info["cycles"]
            res[f"log_{label}_bytes"] = p.stat().st_size
            p.unlink()
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 1-hour log")
    args = ap.parse_args()
    r = measure(hour=not args.quick)
    rows = [
        ("record() + 5 frame() per cycle, median", f"{r['record_frames_us_median']:.2f} µs"),
        ("record() + 5 frame() per cycle, p99.9", f"{r['record_frames_us_p999']:.2f} µs"),
        ("record() + 5 frame() per cycle, max", f"{r['record_frames_us_max']:.1f} µs"),
        ("same loop, empty interval, p99.9 / max", f"{r['empty_interval_us_p999']:.2f} / "
                                                   f"{r['empty_interval_us_max']:.1f} µs"),
        ("record() alone, mean (tight loop)", f"{r['record_us_mean']:.2f} µs"),
        ("drops in the loop-side run", str(r["dropped"])),
        ("writer throughput (records + 5 frames each)", f"{r['writer_records_per_s']:,.0f} records/s"),
        ("log size per minute at 1 kHz", f"{r['log_bytes_per_minute'] / 1e6:.2f} MB"),
        ("hil inspect, 10-minute log", f"{r['inspect_10min_s']:.2f} s ({r['log_10min_bytes'] / 1e6:.0f} MB)"),
    ]
    if "inspect_1h_s" in r:
        hour = f"{r['inspect_1h_s']:.2f} s ({r['log_1h_bytes'] / 1e6:.0f} MB)"
        rows.append(("hil inspect, 1-hour log", hour))
    w = max(len(k) for k, _ in rows)
    print("\n".join(f"{k:<{w}}  {v}" for k, v in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
