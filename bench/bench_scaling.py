"""How the costs grow with the work: the cycle with the RBF neuron count, the offline tools
with the log's length.

    .venv/bin/python -m bench.bench_scaling [--quick]

Neurons: `controller.dtsmnac.neurons` m = 5 .. 50 (per net; DTSMNAC has three nets, F̂ and
Ĝ share one stacked layer). For each m: one controller step alone (the default ellipse's
references, as bench/bench_controller.py does) and the whole lockstep cycle with logging on
the real ControlLoop (bench_cycle.run_cycles), both median / p99 / p99.9.

Log length: the 1-minute log is a real lockstep `hil run --duration 60` (DTSMNAC, default
scenario). The 10- and 60-minute logs are SYNTHESISED from it: its records, raw frames and
weights are tiled (k, t and the monotonic stamps shifted per tile) and written through the
real CycleLogger (rings + writer process), so the file has the writer's real layout, chunking
and compression; a tile seam is a jump in the trajectory (harmless for timing). Each tool is
the real command, timed as a user would time it (process start to exit).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import configs  # noqa: E402
from bench.bench_cycle import bench_config, pct, run_cycles  # noqa: E402
from bench.bench_realtime import hil_cmd  # noqa: E402

NEURONS = (5, 10, 20, 30, 50)


def controller_step(m: int, n: int) -> dict:
    from controller.base import Samples
    from controller.factory import make_controller
    from controller.trajectory import JointReference

    cfg = bench_config(["controller.kind=dtsmnac", f"controller.dtsmnac={{neurons: {m}}}"])
    ctrl = make_controller(cfg)
    ref = JointReference.of(cfg)
    q, tau, now = np.zeros(2), np.zeros(2), np.zeros((3, 2))
    qr, qn = now[0], now[1]
    q[:] = cfg.plant.q0_rad
    ctrl.reset(q)
    ref.start(q)
    samples = Samples()
    dt = np.empty(n, np.int64)
    clock = time.perf_counter_ns
    for k in range(n):
        ref.fill(k, now)
        q[:] = qr
        t0 = clock()
        out = ctrl.step(q, qr, qn, tau, samples)
        dt[k] = clock() - t0
        tau[:] = out
    return pct(dt / 1e3)


def neurons(step_n: int, cycles: int, tmp: Path) -> dict:
    res = {}
    for m in NEURONS:
        whole = run_cycles(
            "dtsmnac", cycles, True, tmp, split=False, sets=[f"controller.dtsmnac={{neurons: {m}}}"]
        )
        res[m] = {
            "step_us": controller_step(m, step_n),
            "cycle_us": pct(whole["cycle_ns"] / 1e3),
            "trip": whole["trip"],
        }
    return res


# ---------------------------------------------------------------------------------------------
# logs of 1, 10, 60 minutes


def real_log(seconds: float, path: Path) -> float:
    args = hil_cmd() + ["run", "--no-progress", "--duration", str(seconds), "--log", str(path)]
    t0 = time.perf_counter()
    r = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise RuntimeError(f"hil run failed ({r.returncode}): {r.stderr.strip()[-400:]}")
    return time.perf_counter() - t0


def tiled_log(src: Path, dst: Path, seconds: float) -> float:
    """A `seconds` log: src's records/frames/weights tiled through the real CycleLogger."""
    from hil.log.logger import CycleLogger, RingSizes
    from hil.log.mcapio import read_log

    log = read_log(src)
    recs, frames, weights = log.records, log.frames, log.weights
    period = float(log.config.get("loop", {}).get("period_s", 0.001))
    n_src = len(recs)
    span_ns = int(recs["mono_ns"][-1] - recs["mono_ns"][0]) + round(period * 1e9)
    n_w = 0 if weights is None else weights.dtype["w"].shape[0]
    cfg = configs.from_mapping(log.config) if log.config else bench_config()
    t0 = time.perf_counter()
    lg = CycleLogger.start(
        dst,
        cfg,
        {"synthetic": f"tiled from {src.name}"},
        "",
        n_w,
        rings=RingSizes(records=65536, frames=524288),
        blocking=True,
    )
    # frames in cycle order: frame i belongs to the last record whose mono_ns <= its t_ns
    f_cycle = np.searchsorted(recs["mono_ns"], frames["t_ns"], side="right") - 1
    f_cycle = np.clip(f_cycle, 0, n_src - 1)
    f_start = np.searchsorted(f_cycle, np.arange(n_src + 1))
    fdata = [bytes(d[:n]) for d, n in zip(frames["data"], frames["dlc"], strict=False)]
    f_t, f_id, f_dir, f_fl = (frames[k].tolist() for k in ("t_ns", "can_id", "direction", "flags"))
    w_by_k = {} if weights is None else {int(w["k"]): w for w in weights}
    want = round(seconds / period)
    for e in log.events:  # start-up events (control_start: replay needs it), before the records
        if e["t"] <= float(recs["t"][0]):
            lg.event(e["t"], e["kind"], e["detail"])
    rec = np.zeros((), recs.dtype)
    tile = 0
    k = 0
    try:
        while k < want:
            dk, dt, dns = tile * n_src, tile * n_src * period, tile * span_ns
            for i in range(n_src):
                if k >= want:
                    break
                rec[...] = recs[i]
                rec["k"] = int(recs["k"][i]) + dk
                rec["t"] = float(recs["t"][i]) + dt
                rec["mono_ns"] = int(recs["mono_ns"][i]) + dns
                # frames are written before the record on the loop's path; keep file order
                for j in range(f_start[i], f_start[i + 1]):
                    lg.frame(f_t[j] + dns, f_id[j], fdata[j], f_dir[j], f_fl[j])
                lg.record(rec)
                w = w_by_k.get(int(recs["k"][i]))
                if w is not None:
                    lg.weights(int(rec["k"]), float(rec["t"]), w["w"])
                k += 1
            tile += 1
    finally:
        lg.close({"cycles": k, "exit_reason": "synthetic (tiled)"})
    return time.perf_counter() - t0


TOOLS = {
    "inspect": lambda log, out: ["inspect", str(log), "--json"],
    "replay": lambda log, out: ["replay", str(log), "--json"],
    "compare": lambda log, out: ["compare", str(log), str(log), "--json"],
    "export_csv": lambda log, out: ["export", str(log), "--format", "csv", "--out", str(out / "x.csv")],
    "export_candump": lambda log, out: [
        "export",
        str(log),
        "--format",
        "candump",
        "--out",
        str(out / "x.log"),
    ],
    "plot": lambda log, out: ["plot", str(log), "--out", str(out / "plots")],
}


def time_tool(name: str, log: Path, tmp: Path) -> dict:
    out = tmp / f"out-{name}"
    out.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    r = subprocess.run(hil_cmd() + TOOLS[name](log, out), capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    return {
        "s": wall,
        "exit_code": r.returncode,
        "error": r.stderr.strip().splitlines()[-1][:200]
        if r.returncode not in (0, 1) and r.stderr.strip()
        else None,
    }


def offline(
    minutes: tuple[float, ...], tmp: Path, tools_at: dict[float, tuple[str, ...]] | None = None
) -> dict:
    res: dict = {}
    src = tmp / "real.mcap"
    res["real_log_s"] = real_log(minutes[0] * 60, src)
    for mins in minutes:
        path = src if mins == minutes[0] else tmp / f"tiled-{mins:g}min.mcap"
        r: dict = {"synthetic": path != src}
        if path != src:
            r["write_s"] = tiled_log(src, path, mins * 60)
        r["bytes"] = path.stat().st_size
        names = (tools_at or {}).get(mins, tuple(TOOLS))
        r["tools"] = {n: time_tool(n, path, tmp) for n in names}
        res[f"{mins:g}"] = r
        if path != src:
            with contextlib.suppress(OSError):
                path.unlink()
    return res


def measure(quick: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        res = {"neurons": neurons(2_000 if quick else 20_000, 1_000 if quick else 10_000, tmp)}
        minutes = (0.1, 0.5) if quick else (1.0, 10.0, 60.0)
        # at 60 min the exports are left out (they are linear in the log's length, see 10 min) to
        # keep the whole suite within its time budget
        long_tools = ("inspect", "replay", "compare", "plot")
        res["offline"] = offline(minutes, tmp, {minutes[-1]: long_tools} if not quick else None)
        res["minutes"] = list(minutes)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    print(json.dumps(measure(args.quick), indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
