# ruff: noqa: E501  (the report is one long document of table rows and sentences)
"""Every benchmark, side by side in one run, written to BENCHMARKS.md.

    .venv/bin/python -m bench.run_all            # full (~25 min on a 2-core VM)
    .venv/bin/python -m bench.run_all --quick    # smoke version (~2 min), same sections
    .venv/bin/python -m bench.run_all --out PATH --json PATH

Sections: machine; the lockstep cycle split into its parts (DTSMNAC, PID); lockstep
throughput with and without logging; controller step; the canopen-package peer and this
bridge, SYNC-to-torque latency; the physical floor (bus time per cycle); scaling with the
neuron count and with the log's length; logging; real-time pacing (jitter, overruns; idle
and loaded; SCHED_FIFO on and off), each case beside cyclictest with the same settings in the
same run (the machine's floor), and the real-time knobs. Each figure is set against its goal
where it has one.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench import bench_cycle, bench_live, bench_peer_canopen, bench_realtime, bench_scaling, bench_startup  # noqa: E402
from bench.bench_cycle import PARTS, loadavg, machine  # noqa: E402

SECTIONS = (
    "## Machine",
    "## Goals at a glance",
    "## 1. One lockstep cycle, split into its parts",
    "## 2. Lockstep throughput",
    "## 3. One controller step",
    "## 4. Peer: the same loop on the `canopen` package",
    "## 5. The physical floor: bus time per cycle",
    "## 6. Scaling: RBF neurons",
    "## 7. Scaling: offline tools and the log's length",
    "## 8. Logging",
    "## 9. Real-time pacing: wake-up jitter and overruns, beside the machine's floor",
    "## 10. Sweeps: 2 local workers against 1",
    "## 11. Live view: loop-side cost with and without a client",
    "## 12. Start-up: the commands that print and exit",
    "## How it was measured",
)

PART_LABEL = {
    "emulator": "emulator (drives + plant, in-process)",
    "bus": "bus I/O (python-can sr800sim + DriveLink)",
    "decode": "decode (route, TPDO1, counts → rad)",
    "safety": "safety (frame/limit/drive checks, clamp + slew)",
    "reference": "reference (trajectory + IK)",
    "controller": "controller step",
    "encode": "encode (N·m → units → N·m)",
    "log": "log hand-off (record pack + ring, 5 frames, weights)",
    "inline": "loop body (inline)",
}


def f(x, nd=1) -> str:
    if x is None:
        return "–"
    try:
        if x != x:
            return "–"
    except TypeError:
        return str(x)
    return f"{x:,.{nd}f}"


def prow(label: str, d: dict, nd=1, extra: str = "") -> str:
    return (
        f"| {label} | {f(d['p50'], nd)} | {f(d['p99'], nd)} | {f(d['p999'], nd)} | {f(d['max'], nd)} |{extra}"
    )


def verdict(ok: bool | None) -> str:
    return "–" if ok is None else ("**met**" if ok else "**not met**")


WELL_UNDER = 0.8   # "well under" a limit: at most 80 % of it


def well_under(x: float, limit: float) -> str:
    """The verdict on a "well under `limit`" goal: met, merely under, or not met."""
    if x <= WELL_UNDER * limit:
        return "**met**"
    return f"**under {limit:g}, not well under**" if x < limit else "**not met**"


# ---------------------------------------------------------------------------------------------


def run(quick: bool) -> dict:
    res: dict = {
        "quick": quick,
        "started": dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "machine": machine(),
        "loadavg": {"start": loadavg()},
        "errors": {},
        "elapsed_s": {},
    }

    def step(name, fn):
        t0 = time.perf_counter()
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        try:
            res[name] = fn()
        except Exception:  # a failed part is reported, the others still run
            res["errors"][name] = traceback.format_exc(limit=4)
            print(res["errors"][name], file=sys.stderr)
        res["elapsed_s"][name] = time.perf_counter() - t0
        res["loadavg"][name] = loadavg()
        print(
            f"[bench] {name}: {res['elapsed_s'][name]:.0f} s, load {res['loadavg'][name]}",
            file=sys.stderr,
            flush=True,
        )

    step(
        "cycle", lambda: bench_cycle.measure(2_000 if quick else 20_000, 3.0 if quick else 30.0, quick=quick)
    )
    step("peer", lambda: bench_peer_canopen.measure(2.0 if quick else 20.0))
    step("floor", floor)
    step("scaling", lambda: bench_scaling.measure(quick))
    step("logging", lambda: logging_bench(quick))
    step("realtime", lambda: bench_realtime.measure(2_000 if quick else 100_000, 1_000 if quick else 30_000))
    step("sweep", lambda: sweep_speedup(quick))
    step("live", lambda: bench_live.measure(1 if quick else 3, 3.0 if quick else 5.0))  # > the 2 s approach
    step("startup", lambda: bench_startup.measure(3 if quick else 15))
    res["loadavg"]["end"] = loadavg()
    res["finished"] = dt.datetime.now().astimezone().isoformat(timespec="seconds")
    return res


def sweep_speedup(quick: bool) -> dict:
    """`hil sweep` of the same spec on 1 and on 2 local workers (bench/bench_sweep.py), alternating."""
    import tempfile

    from bench import bench_sweep

    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        return bench_sweep.speedup(Path(tmp), 8 if quick else 48, 4.0 if quick else 12.0, 1 if quick else 2)


def floor() -> dict:
    """Bus time per cycle from the emulator's frame-timing model (drivers/bustiming.py), checked
    against the emulator's own wire model over a short lockstep run."""
    from drivers.bustiming import frame_bits

    cfg = bench_cycle.bench_config()
    bitrate = float(cfg.bus.bitrate)
    period = cfg.loop.period_s
    proto = cfg.protocol
    hb_every = max(1, round(proto.master_heartbeat_ms * 1e-3 / period))
    sync_dlc = 1 if proto.sync_counter else 0
    frames = [("SYNC", sync_dlc, 1), ("TPDO1 × 2", 8, 2), ("RPDO1 × 2", 4, 2)]
    rows = [(name, dlc, n, n * frame_bits(dlc)) for name, dlc, n in frames]
    bits = sum(r[3] for r in rows)
    hb_bits = frame_bits(1) / hb_every
    nominal = {0: 47, 1: 55, 4: 79, 8: 111}  # no stuff bits: 44 + 8s + 3 IFS
    nominal_bits = sum(n * nominal[dlc] for _, dlc, n in frames)
    before_compute = frame_bits(sync_dlc) + 2 * frame_bits(8)
    # the emulator's own wire model: bus load it reports in a short run
    import can

    from drivers.sr800sim.emulator import Emulator

    emu = Emulator(cfg)
    loads = []
    sync = can.Message(
        arbitration_id=proto.sync_id, data=bytes([1]) if sync_dlc else b"", is_extended_id=False
    )
    rpdo = [
        can.Message(arbitration_id=0x200 + n, data=bytes(4), is_extended_id=False)
        for n in proto.nodes
    ]
    hb = can.Message(
        arbitration_id=0x700 + proto.master_node_id, data=b"\x05", is_extended_id=False
    )
    tpdo_end = []
    emu.receive(
        can.Message(arbitration_id=0x000, data=b"\x01\x00", is_extended_id=False)
    )
    emu.outbox.clear()
    for k in range(200):
        emu.receive(sync)
        t_sync = emu.time_s
        got = [m for m in emu.outbox if 0x180 < m.arbitration_id < 0x200]
        if len(got) == 2:
            tpdo_end.append(max(m.timestamp for m in got) - t_sync)
        emu.outbox.clear()
        if k % hb_every == 0:
            emu.receive(hb)
        for m in rpdo:
            emu.receive(m)
        if k > 2:
            loads.append(emu.bus_load)
    return {
        "bitrate": bitrate,
        "period_us": period * 1e6,
        "rows": rows,
        "bits": bits,
        "hb_bits": hb_bits,
        "bus_us": (bits + hb_bits) / bitrate * 1e6,
        "nominal_bits": nominal_bits,
        "left_us": period * 1e6 - (bits + hb_bits) / bitrate * 1e6,
        "before_compute_us": before_compute / bitrate * 1e6,
        "rpdo_us": 2 * frame_bits(4) / bitrate * 1e6,
        "emulator_bus_load_mean": sum(loads) / len(loads) if loads else float("nan"),
        "emulator_tpdo_end_us": (sum(tpdo_end) / len(tpdo_end) * 1e6) if tpdo_end else float("nan"),
    }


def logging_bench(quick: bool) -> dict:
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from bench.bench_logging import measure
    except ImportError:
        from bench_logging import measure  # type: ignore
    return measure(loop_cycles=5_000 if quick else 20_000, hour=not quick)


# ---------------------------------------------------------------------------------------------
# the report


def report(res: dict, command: str) -> str:  # noqa: C901 (one linear document)
    L: list[str] = []
    add = L.append
    m = res["machine"]
    quick = res["quick"]
    add("# Benchmarks")
    add("")
    add(
        f"Generated by `{command}` on {res['started']} (finished {res.get('finished', '?')})"
        + (" — **`--quick` smoke run: short runs, figures are indicative only**" if quick else "")
        + "."
    )
    add("Everything below was measured side by side in this one run, on this machine. These are shared,")
    add("noisy 2-core VMs: read medians and ratios first, tails (p99.9, max) as what this machine did")
    add("at the time, with the load average beside them.")
    add("")
    add("## Machine")
    add("")
    add("| | |")
    add("|---|---|")
    for k in ("cpu", "cores", "kernel", "python", "numpy", "numba", "python-can", "canopen", "git"):
        add(f"| {k} | {m.get(k)} |")
    la = res["loadavg"]
    add(f"| load average (1/5/15 min) | start {la.get('start')}; end {la.get('end')} |")
    add("")
    if res["errors"]:
        add("**Parts that failed in this run** (their sections say so):")
        add("")
        for name, err in res["errors"].items():
            add(f"- `{name}`: `{err.strip().splitlines()[-1]}`")
        add("")

    cyc, peer, fl, sc, lg, rt = (
        res.get(k) for k in ("cycle", "peer", "floor", "scaling", "logging", "realtime")
    )

    # goals
    add("## Goals at a glance")
    add("")
    add("| figure | goal | measured | |")
    add("|---|---|---|---|")
    if cyc:
        d = cyc["dtsmnac"]["cycle_log"]["p50"]
        add(
            f"| whole lockstep cycle with logging, DTSMNAC, median | well under 100 µs (≤ 80) | {f(d)} µs | {well_under(d, 100)} |"
        )
        p = cyc["pid"]["cycle_log"]["p50"]
        add(
            f"| whole lockstep cycle with logging, PID, median | well under 100 µs (≤ 80) | {f(p)} µs | {well_under(p, 100)} |"
        )
        t = cyc["throughput_dtsmnac_log"]["x_realtime"]
        add(
            f"| default run (30 s DTSMNAC, lockstep, logging): loop throughput | ≥ 20× real time | {f(t)}× | {verdict(t >= 20)} |"
        )
        c = cyc["command_dtsmnac"]["x_realtime"]
        add(
            f"| same, the whole `hil run` command (start-up, writer, summary included) | ≥ 15× real time | {f(c)}× | {verdict(c >= 15)} |"
        )
        sh = cyc.get("command_dtsmnac_short")
        if sh:
            add(
                f"| a {f(sh['duration_s'], 0)} s run, the whole `hil run` command | – | {f(sh['x_realtime'])}× ({f(sh['wall_s'], 2)} s) | – |"
            )
    if fl and cyc:
        b = cyc["dtsmnac"]["split"]["bridge_compute"]["p999"]
        add(
            f"| bridge compute per cycle (decode … log hand-off), DTSMNAC, p99.9 | < {f(fl['left_us'], 0)} µs left by the bus | {f(b)} µs | {verdict(b < fl['left_us'])} |"
        )
    if peer:
        br, pr = peer["bridge_rt"]["latency_us"]["p50"], peer["peer_rt"]["latency_us"]["p50"]
        add(
            f"| SYNC-to-torque latency, bridge vs canopen peer, median (RT setup) | bridge ≤ peer | {f(br)} vs {f(pr)} µs | {verdict(br <= pr)} |"
        )
        add(
            f"| missed cycles in {f(peer['seconds'], 0)} s, bridge vs canopen peer (RT setup) | 0 | {peer['bridge_rt']['missed']} vs {peer['peer_rt']['missed']} | {verdict(peer['bridge_rt']['missed'] == 0)} |"
        )
    if lg:
        v = lg.get("inspect_10min_s")
        add(
            f"| `hil inspect` on a 10-minute log | < 5 s | {f(v, 2)} s | {verdict(v is not None and v < 5)} |"
        )
    if rt:
        for key, label in (("idle_fifo", "idle, SCHED_FIFO"), ("load_fifo", "competing load, SCHED_FIFO")):
            r = rt.get(key)
            if r:
                add(
                    f"| real time, {label}: overruns in {r['cycles']:,} cycles | 0 | {r['overruns']} | {verdict(r['overruns'] == 0)} |"
                )
        r = rt.get("load_fifo")
        fl9 = r and r.get("floor")
        if fl9:
            x = fl9["ratio_p999"]
            add(
                f"| real time under load, SCHED_FIFO: loop wake-up jitter p99.9 / cyclictest latency p99.9 (same settings, same run) | ≤ 1.10 | {f(x, 2)} | {verdict(x == x and x <= 1.10)} |"
            )
    sw = res.get("sweep")
    if sw:
        add(
            f"| `hil sweep` of {sw['points']} points, 2 local workers against 1 | ≥ 1.7× | {f(sw['speedup'], 2)}× | {verdict(sw['speedup'] >= 1.7)} |"
        )
    add("")

    # 1. split
    add("## 1. One lockstep cycle, split into its parts")
    add("")
    if cyc:
        add(
            f"The real `ControlLoop.run()` against the embedded emulator, {cyc['cycles']:,} control cycles per controller, logging on "
            "(writer process draining). Exclusive time per part in µs, measured on the real code path by wrapping the "
            f"collaborators' methods (wrapper cost calibrated and subtracted: {f(cyc['wrapper_ns']['callee'], 0)} ns "
            f"callee + {f(cyc['wrapper_ns']['caller'], 0)} ns caller per call). "
            "`emulator` is the emulated drives and plant running inside `bus.send()`: on the robot that work is the "
            "servo amplifiers', so the bridge's own cost is the rest."
        )
        add("")
        for kind in ("dtsmnac", "pid"):
            s = cyc[kind]["split"]
            add(f"**{kind.upper()}**")
            add("")
            add("| part | median | p99 | p99.9 | max | mean | calls/cycle |")
            add("|---|---:|---:|---:|---:|---:|---:|")
            for part in PARTS:
                add(
                    prow(
                        PART_LABEL[part],
                        s[part],
                        2,
                        f" {f(s['mean_us'][part], 2)} | {f(cyc[kind]['calls_per_cycle'][part], 1)} |",
                    )
                )
            add(
                prow(
                    "**bridge compute** (decode + safety + reference + controller + encode + log)",
                    s["bridge_compute"],
                    1,
                    " | |",
                )
            )
            add(prow("**sum of parts, without the emulator**", s["total_without_emulator"], 1, " | |"))
            add(prow("**sum of parts (instrumented cycle)**", s["total"], 1, " | |"))
            add(
                prow(
                    "whole cycle, not instrumented, logging on",
                    cyc[kind]["cycle_log"],
                    1,
                    f" {f(cyc[kind]['cycle_log_mean_us'], 1)} | |",
                )
            )
            add(
                prow(
                    "whole cycle, not instrumented, no logging",
                    cyc[kind]["cycle_nolog"],
                    1,
                    f" {f(cyc[kind]['cycle_nolog_mean_us'], 1)} | |",
                )
            )
            add("")
    else:
        add("_failed in this run_")
        add("")

    # 2. throughput
    add("## 2. Lockstep throughput")
    add("")
    if cyc:
        ds = cyc["default_s"]
        add(
            f"The default run ({f(ds, 0)} s of robot time, lockstep, embedded emulator). *Loop* = `ControlLoop.run()` wall time "
            "in-process (first to last control cycle); *command* = the `hil run` process, start to exit "
            "(interpreter start, writer process, drive bring-up, log close and the summary it prints)."
        )
        add("")
        add("| | wall s | × real time | log close s | dropped records |")
        add("|---|---:|---:|---:|---:|")
        for kind in ("dtsmnac", "pid"):
            for log in ("log", "nolog"):
                t = cyc[f"throughput_{kind}_{log}"]
                add(
                    f"| {kind.upper()} loop, {'with' if log == 'log' else 'without'} logging | {f(t['wall_s'], 2)} | "
                    f"{f(t['x_realtime'])} | {f(t['close_s'], 2) if log == 'log' else '–'} | {t['dropped']} |"
                )
            c = cyc[f"command_{kind}"]
            add(
                f"| {kind.upper()} `hil run` command, logging | {f(c['wall_s'], 2)} | {f(c['x_realtime'])} | | |"
            )
        sh = cyc.get("command_dtsmnac_short")
        if sh:
            add(
                f"| DTSMNAC `hil run` command, a {f(sh['duration_s'], 0)} s run | {f(sh['wall_s'], 2)} | {f(sh['x_realtime'])} | | |"
            )
        add("")
        t, c = cyc["throughput_dtsmnac_log"], cyc["command_dtsmnac"]
        add(
            f"Start-up and shut-down of the command (its wall time minus the loop's, default run): "
            f"{f(c['wall_s'] - t['wall_s'], 2)} s"
            + (f"; a {f(sh['duration_s'], 0)} s run takes {f(sh['wall_s'], 2)} s in all." if sh else ".")
            + " Side by side with another commit: `.venv/bin/python -m bench.bench_ab REF` (interleaved runs of both trees)."
        )
        add("")

    # 3. controller step
    add("## 3. One controller step")
    add("")
    if cyc:
        cs = cyc.get("controller_step") or {}
        add(
            "Two measurements: `bench/bench_controller.py`'s `measure(n)` (the controller alone on the default ellipse's "
            "references) and the controller part of the real cycle in section 1."
        )
        add("")
        add(
            "| controller | alone: median µs | alone: p99.9 µs | alone: max µs | in the cycle: median µs | in the cycle: p99.9 µs |"
        )
        add("|---|---:|---:|---:|---:|---:|")
        for kind in ("dtsmnac", "pid"):
            a = cs.get(kind, {})
            s = cyc[kind]["split"]["controller"]
            add(
                f"| {kind.upper()} | {f(a.get('median_us'), 2)} | {f(a.get('p999_us'), 2)} | {f(a.get('max_us'), 1)} | "
                f"{f(s['p50'], 2)} | {f(s['p999'], 2)} |"
            )
        add("")

    # 4. peer
    add("## 4. Peer: the same loop on the `canopen` package")
    add("")
    if peer:
        add(
            f"Same emulator (`sr800sim`, in-process), same controller (DTSMNAC), same reference, clamp and slew, "
            f"{f(peer['seconds'], 0)} s each, one after the other. The peer is `canopen.Network` + SDO configuration + NMT "
            "+ `SyncProducer` at 1 ms + `network.subscribe` TPDO callbacks that run the controller and send the RPDOs "
            "(`bench/bench_peer_canopen.py`). The bridge is `hil.runtime.loop.ControlLoop` in real-time pacing, logging on. "
            "SYNC-to-torque latency = the second RPDO1 sent after a SYNC minus that SYNC, stamped identically for "
            "both by wrapping `bus.send`. *RT setup* = SCHED_FIFO 80, mlockall, pinned to CPU 1, GC frozen "
            "(the peer's SYNC and Notifier threads inherit it); *no RT* = SCHED_OTHER, no pinning."
        )
        add("")
        add(
            "| | SYNCs | missed cycles | latency median µs | p99 | p99.9 | max | SYNC period p50 µs | p99.9 | max | period std µs |"
        )
        add("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for key, label in (
            ("bridge_rt", "bridge, RT setup"),
            ("peer_rt", "canopen peer, RT setup"),
            ("bridge_nort", "bridge, no RT"),
            ("peer_nort", "canopen peer, no RT"),
        ):
            r = peer[key]
            lat, per = r["latency_us"], r["sync_period_us"]
            add(
                f"| {label} | {r['syncs']:,} | {r['missed']:,} | {f(lat['p50'])} | {f(lat['p99'])} | {f(lat['p999'])} | "
                f"{f(lat['max'])} | {f(per['p50'])} | {f(per['p999'])} | {f(per['max'])} | {f(r['sync_period_std_us'])} |"
            )
        add("")
        for rtk in ("rt", "nort"):
            b, pp = peer[f"bridge_{rtk}"], peer[f"peer_{rtk}"]
            ratio = (
                pp["latency_us"]["p50"] / b["latency_us"]["p50"] if b["latency_us"]["p50"] else float("nan")
            )
            ratio999 = (
                pp["latency_us"]["p999"] / b["latency_us"]["p999"]
                if b["latency_us"]["p999"]
                else float("nan")
            )
            add(
                f"- {'RT setup' if rtk == 'rt' else 'no RT'}: peer / bridge latency ratio {f(ratio, 2)} at the median, "
                f"{f(ratio999, 2)} at p99.9; missed cycles {pp['missed']:,} (peer) vs {b['missed']:,} (bridge); "
                f"bridge overruns {b.get('overruns')}, bridge trip {b.get('trip')}; "
                f"peer's drives ended with statusword {', '.join(hex(s) for s in pp['drive_statuswords_at_end'])} "
                f"and {pp['emcy']} EMCY."
            )
        add("")
        add(
            "C++ stacks (ros2_control + ros2_canopen) were not measured here: no ROS 2 on this machine. "
            "What their users report is in docs/design.md §11 (e.g. ros2_control#808: overruns and 6 ms periods "
            "at 500 Hz–1 kHz on PREEMPT_RT); the kernel-level reference points are in section 9."
        )
        add("")
    else:
        add("_failed in this run_")
        add("")

    # 5. floor
    add("## 5. The physical floor: bus time per cycle")
    add("")
    if fl:
        add(
            f"From the emulator's frame-timing model (`drivers/bustiming.py`: classic frames, 11-bit ids, worst-case bit "
            f"stuffing, 3-bit inter-frame space) at {f(fl['bitrate'] / 1e6, 0)} Mbit/s, period {f(fl['period_us'], 0)} µs."
        )
        add("")
        add("| frame | data bytes | frames/cycle | bits (µs) |")
        add("|---|---:|---:|---:|")
        for name, dlc, n, bits in fl["rows"]:
            add(f"| {name} | {dlc} | {n} | {bits} |")
        add(
            f"| master heartbeat (1 byte, every {round(65 / fl['hb_bits']) if fl['hb_bits'] else '–'} cycles) | 1 | – | {f(fl['hb_bits'], 2)} |"
        )
        add(
            f"| **per cycle** | | | **{f(fl['bits'] + fl['hb_bits'], 1)}** (nominal stuffing: {fl['nominal_bits']}) |"
        )
        add("")
        add(
            f"- Bus time per cycle: **{f(fl['bus_us'], 0)} µs** of {f(fl['period_us'], 0)} µs "
            f"({f(fl['bus_us'] / fl['period_us'] * 100, 1)} % bus load); the emulator's own wire model reports a mean "
            f"bus load of {f(fl['emulator_bus_load_mean'] * 100, 1)} % and the second TPDO1 ends "
            f"{f(fl['emulator_tpdo_end_us'], 0)} µs after the SYNC starts."
        )
        add(
            f"- Left for computation in a 1 ms cycle: **{f(fl['left_us'], 0)} µs** "
            f"({f(fl['left_us'] / fl['period_us'] * 100, 1)} %): SYNC + both encoder frames take "
            f"{f(fl['before_compute_us'], 0)} µs before the bridge can compute, both torque frames "
            f"{f(fl['rpdo_us'], 0)} µs after it."
        )
        if cyc:
            for kind in ("dtsmnac", "pid"):
                b = cyc[kind]["split"]["bridge_compute"]
                add(
                    f"- ControlLoop compute per cycle, {kind.upper()} (section 1): median {f(b['p50'])} µs = "
                    f"{f(b['p50'] / fl['left_us'] * 100, 1)} % of what is left, p99.9 {f(b['p999'])} µs = "
                    f"{f(b['p999'] / fl['left_us'] * 100, 1)} %."
                )
        add("")

    # 6. neurons
    add("## 6. Scaling: RBF neurons")
    add("")
    if sc:
        add(
            "`controller.dtsmnac.neurons` = m per net (the paper: 5). Controller step alone and the whole lockstep cycle "
            "with logging (real ControlLoop), µs."
        )
        add("")
        add("| m | step median | step p99 | step p99.9 | cycle median | cycle p99 | cycle p99.9 | run |")
        add("|---:|---:|---:|---:|---:|---:|---:|---|")
        for mm, r in sc["neurons"].items():
            s, c = r["step_us"], r["cycle_us"]
            add(
                f"| {mm} | {f(s['p50'], 2)} | {f(s['p99'], 2)} | {f(s['p999'], 2)} | {f(c['p50'])} | {f(c['p99'])} | "
                f"{f(c['p999'])} | {r['trip'] or 'done'} |"
            )
        add("")

        # 7. offline
        add("## 7. Scaling: offline tools and the log's length")
        add("")
        off = sc["offline"]
        mins = sc["minutes"]
        add(
            f"The {f(mins[0], 1)}-minute log is a real lockstep `hil run` (DTSMNAC, {f(off['real_log_s'], 1)} s to make); "
            "the longer ones are **synthesised**: that log's records, raw frames and weights tiled through the real "
            "CycleLogger (rings + writer process), so chunking and compression are the writer's own. Seconds of wall "
            "time per command, process start to exit."
        )
        add("")
        tools = list(bench_scaling.TOOLS)
        add(
            "| log | size MB | write s | "
            + " | ".join(f"`hil {t.replace('_', ' --format ')}`" for t in tools)
            + " |"
        )
        add("|---|---:|---:|" + "---:|" * len(tools))
        for mn in mins:
            r = off.get(f"{mn:g}")
            if not r:
                continue
            cells = []
            for t in tools:
                x = r["tools"].get(t)
                cells.append(
                    "–"
                    if x is None
                    else (f(x["s"], 2) + ("" if x["exit_code"] in (0, 1) else f" (exit {x['exit_code']})"))
                )
            add(
                f"| {f(mn, 1)} min{' (synthetic)' if r['synthetic'] else ''} | {f(r['bytes'] / 1e6, 1)} | "
                f"{f(r.get('write_s'), 1)} | " + " | ".join(cells) + " |"
            )
        add("")
        add(
            "A `–` in a tool's column: not run at that length (to keep the suite's time budget; those tools "
            "are linear in the log's length, the shorter logs give their rate)."
        )
        add("")
        errs = [
            (mn, t, x["error"])
            for mn in mins
            for t, x in off.get(f"{mn:g}", {}).get("tools", {}).items()
            if x.get("error")
        ]
        for mn, t, e in errs:
            add(f"- {f(mn, 1)} min, `{t}`: {e}")
        if errs:
            add("")
    else:
        add("_failed in this run_")
        add("")
        add("## 7. Scaling: offline tools and the log's length")
        add("")
        add("_failed in this run_")
        add("")

    # 8. logging
    add("## 8. Logging")
    add("")
    if lg:
        add(
            "`bench/bench_logging.py`'s `measure()` (the logging engineer's benchmark: synthetic records through the "
            "writer's own code), run here side by side with the rest."
        )
        add("")
        add("| figure | measured | goal |")
        add("|---|---:|---|")
        add(
            f"| loop-side cost of logging one cycle (record + 5 frames), median | {f(lg['record_frames_us_median'], 2)} µs | |"
        )
        add(
            f"| same, p99.9 / max | {f(lg['record_frames_us_p999'], 2)} / {f(lg['record_frames_us_max'], 1)} µs | |"
        )
        add(f"| record() alone, mean | {f(lg['record_us_mean'], 2)} µs | |")
        add(
            f"| writer throughput | {f(lg['writer_records_per_s'], 0)} records/s (each with 5 frames) | ≫ 1,000/s |"
        )
        add(f"| log size per minute at 1 kHz | {f(lg['log_bytes_per_minute'] / 1e6, 2)} MB | |")
        add(
            f"| `hil inspect`, 10-minute log | {f(lg['inspect_10min_s'], 2)} s | < 5 s {verdict(lg['inspect_10min_s'] < 5)} |"
        )
        if "inspect_1h_s" in lg:
            add(f"| `hil inspect`, 1-hour log | {f(lg['inspect_1h_s'], 2)} s | |")
        add(f"| drops in the loop-side run | {lg['dropped']} | 0 |")
        add("")
    else:
        add("_failed in this run_")
        add("")

    # 9. realtime
    add("## 9. Real-time pacing: wake-up jitter and overruns, beside the machine's floor")
    add("")
    if rt:
        add(
            f"`hil run --pacing realtime` on the embedded emulator, {rt['cycles_wanted']:,} cycles per case, logging on, "
            "read back from the log. Wake-up jitter = wake-up minus the absolute deadline (sleep to 200 µs before, then "
            "spin); cycle = SYNC to SYNC; compute = decode … encode; overruns = periods skipped. Competing load = one "
            "`yes > /dev/null` per core (SCHED_OTHER). mlockall, pinning to CPU 1 and the GC freeze are on in every case. "
            "Run with `--torque-off` and without the overrun/heartbeat trips (see `bench/bench_realtime.py` for why: "
            "against the per-SYNC emulator clock an overrun otherwise ends the run in a safe stop), so every case "
            "runs to the end and counts."
        )
        add("")
        add(
            "| case | cycles | overruns | wake jitter p50 µs | p99 | p99.9 | max | cycle p50 µs | p99 | p99.9 | max | compute p50 | p99.9 | latency p50 | p99.9 | load avg before |"
        )
        add("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
        for key, label in (
            ("idle_fifo", "idle, SCHED_FIFO"),
            ("idle_other", "idle, SCHED_OTHER"),
            ("load_fifo", "load, SCHED_FIFO"),
            ("load_other", "load, SCHED_OTHER"),
        ):
            r = rt.get(key)
            if not r:
                continue
            j, c, cp, lt = r["wake_jitter_us"], r["cycle_us"], r["compute_us"], r["latency_us"]
            add(
                f"| {label} | {r['cycles']:,} | {r['overruns']:,} | {f(j['p50'])} | {f(j['p99'])} | {f(j['p999'])} | "
                f"{f(j['max'])} | {f(c['p50'])} | {f(c['p99'])} | {f(c['p999'])} | {f(c['max'])} | {f(cp['p50'])} | "
                f"{f(cp['p999'])} | {f(lt['p50'])} | {f(lt['p999'])} | {r['loadavg_before']} |"
            )
        add("")
        for key in ("idle_fifo", "idle_other", "load_fifo", "load_other"):
            r = rt.get(key)
            if r:
                add(
                    f"- {key}: exit {r['exit_code']} ({r['exit_reason']}); real-time setup: "
                    + "; ".join(f"{k}: {v}" for k, v in r["rt"].items())
                )
        add("")
        floor_report(rt, add)
        add(
            "For scale (docs/design.md §11): PREEMPT_RT cyclictest max 30–40 µs at 1 ms; LinuxCNC calls under 20 µs max "
            "jitter very good, 100 µs poor, over 1 ms unusable. This kernel is PREEMPT_DYNAMIC on a shared VM."
        )
        add("")
    else:
        add("_failed in this run_")
        add("")

    _section(add, "## 10. Sweeps: 2 local workers against 1", res.get("sweep"), _sweep_section)
    _section(add, "## 11. Live view: loop-side cost with and without a client", res.get("live"), _live_section)
    _section(add, "## 12. Start-up: the commands that print and exit", res.get("startup"), _startup_section)

    add("## How it was measured")
    add("")
    add(
        f"- Command: `{command}` (from the repository root). Parts: `bench/bench_cycle.py`, "
        "`bench/bench_peer_canopen.py`, `bench/bench_scaling.py`, `bench/bench_realtime.py`, plus "
        "`bench/bench_controller.py` and `bench/bench_logging.py`; see `bench/README.md`."
    )
    add(
        "- Time per part of this run (s): "
        + ", ".join(f"{k} {f(v, 0)}" for k, v in res["elapsed_s"].items())
        + "; load average after each: "
        + ", ".join(f"{k} {v}" for k, v in res["loadavg"].items())
        + "."
    )
    add("- Percentiles: numpy linear interpolation; p99.9 of n samples is resolved only when n ≥ 1000.")
    add("- Raw figures: add `--json PATH` to the command to keep every number of the run.")
    add("")
    text = "\n".join(L)
    missing = [s for s in SECTIONS if s not in text]
    assert not missing, f"report lacks sections {missing}"
    return text


RT_CASES = (
    ("idle_fifo", "idle, SCHED_FIFO"),
    ("idle_other", "idle, SCHED_OTHER"),
    ("load_fifo", "load, SCHED_FIFO"),
    ("load_other", "load, SCHED_OTHER"),
)


def _floor_row(label: str, r: dict) -> str:
    fl, j = r["floor"], r["wake_jitter_us"]
    c = fl["latency_us"]
    return (
        f"| {label} | {r['cycles']:,} | {f(j['p50'])} | {f(j['p99'])} | {f(j['p999'])} | {f(j['max'])} | "
        f"{f(c['p50'])} | {f(c['p99'])} | {f(c['p999'])} | {f(c['max'])} | {f(fl['ratio_p99'], 2)} | "
        f"{f(fl['ratio_p999'], 2)} | {r['overruns']:,} | {fl['over_period']:,} | {r['loadavg_before']} |"
    )


def floor_report(rt: dict, add) -> None:
    """Section 9's second half: each case beside cyclictest with its settings, then the knobs."""
    if not rt.get("cyclictest"):
        add("**The machine's floor was not measured: `cyclictest` is not installed (`apt-get install rt-tests`).**")
        add("")
        return
    add("**The machine's own floor, side by side.** Right after each case and under the same load, `cyclictest` "
        "(rt-tests) ran with the loop's period, priority (SCHED_FIFO) or SCHED_OTHER, CPU, mlockall and as many "
        "cycles (`bench/cyclictest.py`; it does not touch /dev/cpu_dma_latency, as the loop does not). Loop = its "
        "wake-up jitter (after the 200 µs spin, so never below 0), cyclictest = its wake-up latency (no spin). The "
        "ratios are the loop's over cyclictest's: below 1, the loop adds nothing to what the machine does to any "
        "sleeping thread; overruns (periods the loop skipped) beside cyclictest's wake-ups later than a period.")
    add("")
    head = ("| case | cycles | loop jitter p50 µs | p99 | p99.9 | max | cyclictest latency p50 µs | p99 | p99.9 | max | "
            "p99 ratio | p99.9 ratio | loop overruns | cyclictest over the period | load avg before |")
    add(head)
    add("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for key, label in RT_CASES:
        r = rt.get(key)
        if r and r.get("floor"):
            add(_floor_row(label, r))
    add("")
    knobs = rt.get("knobs") or {}
    if knobs:
        add(f"**The knobs**, each under the same competing load, {rt.get('knob_cycles', 0):,} cycles, beside its own "
            "cyclictest run with the same change (compare with the *load* rows above):")
        add("")
        add(head.replace("| case |", "| knob |"))
        add("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
        for name, r in knobs.items():
            if r.get("floor"):
                add(_floor_row(f"{name}: {r['knob_note']}", r))
        add("")
        for name, r in knobs.items():
            cmd = r["floor"]["command"] if r.get("floor") else "–"
            add(f"- {name}: exit {r['exit_code']} ({r['exit_reason']}); cyclictest: `{cmd}`")
        add("")


def _clean(o):
    import numpy as np

    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return None
    if isinstance(o, np.generic):
        return o.item()
    return o


def _section(add: Callable[[str], None], title: str, data: Any, body: Callable[[Callable[[str], None], Any], None]) -> None:
    """A report section: its title, then `body(add, data)`, or a note that its part failed."""
    add(title)
    add("")
    if data:
        body(add, data)
    else:
        add("_failed in this run_")
    add("")


def _sweep_section(add: Callable[[str], None], sw: dict) -> None:
    add(f"The real `hil sweep SPEC --out DIR --workers N` command, timed from start to exit, 1 and 2 workers "
        f"alternating {sw['repeats']}× on the same spec ({sw['points']} points of {sw['duration_s']:g} s: "
        "pid and dtsmnac × fault seeds; `bench/bench_sweep.py`). Each point runs with the log written by the "
        "run's own thread (`log.writer=inline`, docs/sweep.md \"Throughput\"), so a run takes one core.")
    add("")
    add("| workers | wall s (each repeat) | median s |")
    add("|---|---|---:|")
    add(f"| 1 | {', '.join(f(t, 1) for t in sw['t1_s'])} | {f(sw['median_t1_s'], 1)} |")
    add(f"| 2 | {', '.join(f(t, 1) for t in sw['t2_s'])} | {f(sw['median_t2_s'], 1)} |")
    add("")
    add(f"**Speed-up {f(sw['speedup'], 2)}×** (goal ≥ 1.7×). A sweep also pays a fixed start (the parent's "
        "imports and each worker's, and the workers' start), which two workers cannot share: the more points, "
        "the closer the ratio gets to the per-run one.")


def _live_section(add: Callable[[str], None], lv: dict) -> None:
    n = len(next(iter(lv.values())))
    add(f"`bench/bench_live.py`: realtime runs of the default config with `--live 0`, {n} of each case, the "
        "cases interleaved (run 1 of each, then run 2, …): no client; a client reading every channel; a client "
        "subscribed to everything that never reads. Per case the median over the runs of each run's p50 / p99 "
        "of the loop's own work per cycle (`compute_us`: decode + safety + controller + encode; `latency_us`: "
        "SYNC sent → torque frames sent), and run by run the overruns, records dropped, and what the live "
        "server sent and dropped. The server is a thread of the writer process: the loop's per-cycle code is "
        "the same in all three cases.")
    add("")
    for line in bench_live.table(lv):
        add(line)


def _startup_section(add: Callable[[str], None], st: dict) -> None:
    add(f"`bench/bench_startup.py`: each command as a real process, {st['repeats']} times, interleaved, wall time "
        "from start to exit (median, min); beside it what `python -X importtime` says it imports (modules, and "
        "the cumulative time of `hil.cli`). `hil --version` and `hil --help` import only the standard library "
        "and the CLI's own modules (hil.cli, hil.extras); `hil run --help` also reads configs/default.yaml for its defaults. Side by side with "
        "another commit: `.venv/bin/python -m bench.bench_startup --ref COMMIT --md`.")
    add("")
    for line in bench_startup.table(st):
        add(line)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short smoke run (same sections)")
    ap.add_argument("--out", default=str(ROOT / "BENCHMARKS.md"))
    ap.add_argument("--json", default=None, help="also write the raw results here")
    ap.add_argument("--from-json", default=None, metavar="PATH", help="only render the report from a saved --json")
    args = ap.parse_args(argv)
    command = ".venv/bin/python -m bench.run_all" + (" --quick" if args.quick else "")
    if args.from_json:  # re-render a saved run (e.g. after a change to the report's layout)
        res = json.loads(Path(args.from_json).read_text())
        command = ".venv/bin/python -m bench.run_all" + (" --quick" if res.get("quick") else "")
    else:
        res = run(args.quick)
    if args.json and not args.from_json:  # first: a report that fails to render keeps the figures
        Path(args.json).write_text(json.dumps(_clean(res), indent=1, default=str))
    text = report(res, command)
    Path(args.out).write_text(text)
    print(f"wrote {args.out}" + (f" and {args.json}" if args.json else ""), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
