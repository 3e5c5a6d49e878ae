"""The lockstep cycle split into its parts, on the real code path, and lockstep throughput.

    .venv/bin/python -m bench.bench_cycle [--cycles N]

How the split is measured: the real `hil.runtime.loop.ControlLoop.run()` runs against the embedded
emulator (sr800sim) with the real JointHardware (and its DriveLink, JointScaling and
EncoderGate), SafetyMonitor, TorqueShaper, controller, JointReference and CycleLogger.
Nothing is re-implemented: the collaborators' methods are wrapped, on the instances, by a
timer that attributes *exclusive* time to a part (a nested call's time goes to the nested
part, like a profiler restricted to a few functions). A cycle is pacer.wait() to the next pacer.wait(). Parts:

  emulator    Emulator.receive(): the emulated drives + plant (in-process; on a real bus
              this work is done by the servo amplifiers, so it is not the bridge's cost)
  bus         python-can send/recv of sr800sim + DriveLink's send_sync/collect/send_*
              bookkeeping (drain, bit counting), excluding the nested parts
  decode      JointHardware.read's own work (sample kinds, CiA 402 state, speeds, heartbeat
              ages) + DriveLink.handle (route + TPDO1/heartbeat decode) + counts -> rad
  safety      the glitch gate, joint limits, drive state/heartbeat/EMCY/bus-off trips, torque
              NaN check, control trips (tracking, saturation, oscillation), clamp + slew
              (TorqueShaper), overrun check
  reference   JointReference.fill (trajectory + inverse kinematics)
  controller  Controller.step
  encode      JointHardware.write: N·m -> drive units -> N·m of what was sent
  log         record pack, CycleLogger.record, .frame x5 (raw frames, called from
              DriveLink), .weights (every 10th)
  inline      what is left in the loop body itself (loop overhead, inline arithmetic, the
              record's forward kinematics)

The wrapper's own cost is calibrated (a wrapped no-op) and subtracted per call; the sum of
the parts is checked against an unwrapped run of the same cycles (reported side by side).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import configs  # noqa: E402
from configs import load as load_config  # noqa: E402
from hil.runtime import loop as hloop  # noqa: E402
from hil.runtime.loop import ControlLoop  # noqa: E402

PARTS = ("emulator", "bus", "decode", "safety", "reference", "controller", "encode", "log", "inline")
SHORT_RUN_S = 2.0  # the short `hil run` whose whole-command time is reported beside the default's
BRIDGE_PARTS = ("decode", "safety", "reference", "controller", "encode", "log")

# ------------------------------------------------------------------------------------------
# small shared helpers (other bench modules import these)


def pct(values, qs=(50, 99, 99.9)) -> dict:
    """{'p50', 'p99', 'p999', 'max', 'n'} of a 1-d array (any unit)."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "p999": float("nan"), "max": float("nan"), "n": 0}
    p = np.percentile(a, qs)
    return {
        "p50": float(p[0]),
        "p99": float(p[1]),
        "p999": float(p[2]),
        "max": float(a.max()),
        "n": int(a.size),
    }


def loadavg() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def machine() -> dict:
    cpu = "unknown"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    mhz = ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("cpu MHz"):
                mhz = line.split(":", 1)[1].strip()
                break
    commit = "unknown"
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        commit = (
            subprocess.run(
                ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                capture_output=True,
                text=True,
                timeout=5,
            ).stdout.strip()
            or "unknown"
        )
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        if dirty:
            commit += " (+ uncommitted changes in the work tree)"
    import can
    import numba
    import numpy

    try:
        import canopen

        canopen_v = canopen.__version__
    except ImportError:
        canopen_v = "not installed"
    return {
        "cpu": cpu + (f" @ {float(mhz):.0f} MHz" if mhz else ""),
        "cores": os.cpu_count(),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "python-can": can.__version__,
        "canopen": canopen_v,
        "git": commit,
    }


def bench_config(sets=(), **over) -> configs.Config:
    """The default config with --set style overrides; no progress bar, no log dir noise."""
    base = ["loop.progress=false"]
    return load_config(None, base + list(sets) + [f"{k}={v}" for k, v in over.items()])


class NullLogger:
    """A hil.log.interface.Logger that keeps nothing: the loop 'without logging'."""

    dropped_records = 0
    dropped_frames = 0
    lost = None

    def record(self, rec) -> bool:
        return True

    def frame(self, t_ns, can_id, data, direction, flags=0) -> bool:
        return True

    def frame_sink(self, t_ns, can_id, dlc, direction, flags, data) -> bool:
        return True

    def weights(self, k, t, w) -> bool:
        return True

    def event(self, t, kind, detail) -> None:
        pass

    def close(self, summary=None) -> dict:
        return {}


@contextlib.contextmanager
def assembled(config: configs.Config, log_path: Path | None, bus=None):
    """The run `hil run` builds (hil.runtime.run.assemble), not yet brought up; yields
    (loop, logger, bus) and closes the logger and the bus on the way out.

    log_path None = no logging (NullLogger). `bus` may be given (e.g. a wrapped bus)."""
    from hil.runtime.run import assemble

    if log_path is not None:
        config = configs.override(config, {"log.path": str(log_path)})
    with assemble(config, metadata={"bench": True}, bus=bus,
                  logger=None if log_path is not None else NullLogger()) as run:
        yield run.loop, run.logger, run.bus


# ------------------------------------------------------------------------------------------
# exclusive-time instrumentation


class PartTimer:
    """Exclusive time per part; `wrap(part, f)` times f's calls as `part`."""

    def __init__(self, max_cycles: int) -> None:
        self.clock = time.perf_counter_ns
        self.idx = {p: i for i, p in enumerate(PARTS)}
        self.base = self.idx["inline"]
        self.acc = [0] * len(PARTS)
        self.calls = [0] * len(PARTS)  # calls made to this part this cycle
        self.child_calls = [0] * len(PARTS)  # wrapped calls made from inside this part
        self.cur = self.base
        self.stack: list[int] = []
        self.last = self.clock()
        self.rows = np.zeros((max_cycles, len(PARTS)), np.int64)
        self.ncalls = np.zeros((max_cycles, len(PARTS)), np.int32)
        self.nchild = np.zeros((max_cycles, len(PARTS)), np.int32)
        self.k = -1  # cycle index; -1 = not started (start-up cycles are ignored)

    def wrap(self, part: str, f):
        i = self.idx[part]
        clock = self.clock
        acc, stack, calls, child = self.acc, self.stack, self.calls, self.child_calls

        def timed(*a, **kw):
            now = clock()
            cur = self.cur
            acc[cur] += now - self.last
            child[cur] += 1
            calls[i] += 1
            stack.append(cur)
            self.cur = i
            self.last = now
            try:
                return f(*a, **kw)
            finally:
                now = clock()
                acc[i] += now - self.last
                self.cur = stack.pop()
                self.last = now

        return timed

    def cycle_boundary(self) -> None:
        """Called at pacer.wait(): closes the previous cycle's row."""
        now = self.clock()
        self.acc[self.cur] += now - self.last
        self.last = now
        if 0 <= self.k < len(self.rows):
            self.rows[self.k] = self.acc
            self.ncalls[self.k] = self.calls
            self.nchild[self.k] = self.child_calls
        elif self.k < 0:
            self.t_first = now
        self.k += 1
        for arr in (self.acc, self.calls, self.child_calls):
            for j in range(len(arr)):
                arr[j] = 0


def _calibrate(n: int = 100_000) -> tuple[float, float]:
    """(ns added to the callee, ns added to the caller) per wrapped call, min of 5 runs."""
    res_in, res_out = [], []
    for _ in range(5):
        t = PartTimer(2)
        noop = t.wrap("controller", lambda: None)
        bare = lambda: None  # noqa: E731
        t.cycle_boundary()  # k = 0 starts
        for _ in range(n):
            noop()
        t.cycle_boundary()  # row 0: wrapped
        for _ in range(n):
            bare()
        t.cycle_boundary()  # row 1: bare calls only
        c = t.idx["controller"]
        res_in.append(t.rows[0][c] / n)
        res_out.append((t.rows[0][t.base] - t.rows[1][t.base]) / n)
    return float(min(res_in)), float(max(0.0, min(res_out)))


def instrument(bridge: ControlLoop, bus, logger, timer: PartTimer) -> None:
    """Wrap the bridge's collaborators (instances and the loop module's globals) with `timer`."""
    w = timer.wrap
    hardware = bridge.hardware
    link = hardware.link
    emulator = getattr(bus, "emulator", None)
    if emulator is not None:
        emulator.receive = w("emulator", emulator.receive)
    bus.send = w("bus", bus.send)
    bus.recv = w("bus", bus.recv)
    for name in ("send_sync", "send_heartbeat", "collect", "drain"):
        setattr(link, name, w("bus", getattr(link, name)))
    link.send_torques = w("encode", link.send_torques)
    link.handle = w("decode", link.handle)
    if link.on_frame is not None:
        link.on_frame = w("log", link.on_frame)
    hardware.read = w("decode", hardware.read)
    hardware.write = w("encode", hardware.write)
    for sc in hardware.scaling:
        # JointScaling is a frozen dataclass: set the instance attributes under it
        object.__setattr__(sc, "counts_to_rad", w("decode", sc.counts_to_rad))
        object.__setattr__(sc, "nm_to_units", w("encode", sc.nm_to_units))
        object.__setattr__(sc, "units_to_nm", w("encode", sc.units_to_nm))
    safety = bridge.safety
    for name in (
        "check_sensed",
        "check_joint",
        "check_drives",
        "check_output",
        "check_torque",
        "check_control",
        "check_heartbeat",
        "check_overruns",
    ):
        setattr(safety, name, w("safety", getattr(safety, name)))
    hardware.gate.plausible = w("safety", hardware.gate.plausible)
    bridge.shaper.shape = w("safety", bridge.shaper.shape)
    bridge.reference.fill = w("reference", bridge.reference.fill)
    bridge.controller.step = w("controller", bridge.controller.step)
    logger.record = w("log", logger.record)
    logger.weights = w("log", logger.weights)
    wait = bridge.pacer.wait

    def boundary():
        timer.cycle_boundary()
        return wait()

    bridge.pacer.wait = boundary


@contextlib.contextmanager
def _loop_globals(timer: PartTimer, bridge: ControlLoop):
    """Time the record's pack inside hil.runtime.loop (a module global; the loop's recorder,
    which binds the struct when it is made, is made again under it). The record's forward
    kinematics is inline in the recorder, so its time falls in the loop's body."""
    rs = hloop.RECORD_STRUCT

    class _Packer:
        size = rs.size
        pack_into = staticmethod(timer.wrap("log", rs.pack_into))

    hloop.RECORD_STRUCT = _Packer()
    bridge._record = bridge._recorder()
    try:
        yield
    finally:
        hloop.RECORD_STRUCT = rs


class _CycleClock:
    """Only the cycle boundary: the unwrapped run's cycle time (one clock read and one list
    append per cycle, the least a per-cycle time can cost the loop it times)."""

    def __init__(self, pacer, n: int) -> None:
        self.n = n
        self.t: list[int] = []
        stamp, clock, wait = self.t.append, time.perf_counter_ns, pacer.wait

        def boundary():
            stamp(clock())
            return wait()

        pacer.wait = boundary

    def cycles_ns(self) -> np.ndarray:
        return np.diff(np.asarray(self.t[: self.n + 1], dtype=np.int64))


def bring_up_and_run(config: dict, loop: ControlLoop, logger):
    """hil run's own bring-up (NMT, SDO, CiA 402 enable, pose) followed by ControlLoop.run()."""
    from hil.runtime.run import bring_up_and_run as bring_up

    stats = bring_up(config, loop, logger)
    if stats.trip is not None and stats.cycles == 0:
        raise RuntimeError(f"bring-up failed: {stats.trip.kind}: {stats.trip.detail}")
    return stats


def run_cycles(kind: str, cycles: int, log: bool, tmp: Path, split: bool, sets=()) -> dict:
    """One lockstep run of `cycles` control cycles; with `split`, the per-part rows too."""
    cfg = bench_config([f"controller.kind={kind}", f"loop.duration_s={cycles * 1e-3}", *sets])
    path = tmp / f"cycle-{kind}-{'log' if log else 'nolog'}-{'split' if split else 'whole'}.mcap"
    timer = clock = None
    with assembled(cfg, path if log else None) as (bridge, logger, bus):
        if split:
            timer = PartTimer(cycles)
            instrument(bridge, bus, logger, timer)
            ctx = _loop_globals(timer, bridge)
        else:
            clock = _CycleClock(bridge.pacer, cycles)
            ctx = contextlib.nullcontext()
        with ctx:
            stats = bring_up_and_run(cfg, bridge, logger)
            t_end = time.perf_counter_ns()
        if timer is not None:
            timer.cycle_boundary()  # close the last cycle
            wall = (t_end - timer.t_first) / 1e9
        else:
            wall = (t_end - clock.t[0]) / 1e9
        t_close = time.perf_counter()
    close_s = time.perf_counter() - t_close  # the log's close (and the bus's)
    with contextlib.suppress(OSError):
        path.unlink()
    out = {
        "cycles": stats.cycles,
        "wall_s": wall,
        "close_s": close_s,
        "trip": None if stats.trip is None else f"{stats.trip.kind}: {stats.trip.detail}",
        "dropped": stats.dropped_records,
    }
    if timer is not None:
        n = min(stats.cycles, len(timer.rows))
        out["rows"], out["ncalls"], out["nchild"] = timer.rows[:n], timer.ncalls[:n], timer.nchild[:n]
    else:
        out["cycle_ns"] = clock.cycles_ns()
    return out


def split_report(res: dict, c_in: float, c_out: float) -> dict:
    """Per-part µs distributions after subtracting the calibrated wrapper cost."""
    rows = res["rows"].astype(float) - res["ncalls"] * c_in - res["nchild"] * c_out
    rows = np.maximum(rows, 0.0) / 1e3
    parts = {p: pct(rows[:, i]) for i, p in enumerate(PARTS)}
    parts["mean_us"] = {p: float(rows[:, i].mean()) for i, p in enumerate(PARTS)}
    bi = [PARTS.index(p) for p in BRIDGE_PARTS]
    parts["bridge_compute"] = pct(rows[:, bi].sum(axis=1))  # decode .. log hand-off
    parts["total"] = pct(rows.sum(axis=1))
    parts["total_without_emulator"] = pct(rows.sum(axis=1) - rows[:, PARTS.index("emulator")])
    return parts


def hil_run_wall(kind: str, duration_s: float, tmp: Path, sets=()) -> float:
    """Wall time of the `hil run` command itself (process start to exit), default lockstep run."""
    hil = ROOT / ".venv" / "bin" / "hil"
    cmd = [str(hil)] if hil.exists() else [sys.executable, "-m", "hil.cli"]
    path = tmp / f"cli-{kind}.mcap"
    args = cmd + [
        "run",
        "--no-progress",
        "--controller",
        kind,
        "--duration",
        str(duration_s),
        "--log",
        str(path),
    ]
    for s in sets:
        args += ["--set", s]
    t0 = time.perf_counter()
    r = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    with contextlib.suppress(OSError):
        path.unlink()
    if r.returncode != 0:
        raise RuntimeError(f"hil run failed ({r.returncode}): {r.stderr.strip()[-400:]}")
    return wall


def controller_step(n: int) -> dict:
    """bench/bench_controller.py's measure(n) if present (the controller engineer's benchmark)."""
    try:
        from bench.bench_controller import measure
    except ImportError:
        try:
            sys.path.insert(0, str(ROOT / "bench"))
            from bench_controller import measure  # type: ignore
        except ImportError:
            return {}
    return measure(n)


def measure(
    cycles: int = 20_000, default_s: float = 30.0, quick: bool = False, tmp: Path | None = None
) -> dict:
    """Every figure of this benchmark (see the module docstring)."""
    import tempfile

    res: dict = {"cycles": cycles, "default_s": default_s}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d) if tmp is None else tmp
        c_in, c_out = _calibrate(20_000 if quick else 100_000)
        res["wrapper_ns"] = {"callee": c_in, "caller": c_out}
        for kind in ("dtsmnac", "pid"):
            r: dict = {}
            split = run_cycles(kind, cycles, True, tmp, split=True)
            r["split"] = split_report(split, c_in, c_out)
            r["calls_per_cycle"] = {p: float(split["ncalls"][:, i].mean()) for i, p in enumerate(PARTS)}
            for log in (True, False):
                whole = run_cycles(kind, cycles, log, tmp, split=False)
                key = "log" if log else "nolog"
                r[f"cycle_{key}"] = pct(whole["cycle_ns"] / 1e3)
                r[f"cycle_{key}_mean_us"] = float(whole["cycle_ns"].mean() / 1e3)
            res[kind] = r
        # lockstep throughput of the default run (30 s DTSMNAC), in-process and as a command
        for kind in ("dtsmnac", "pid"):
            for log in (True, False):
                whole = run_cycles(kind, round(default_s * 1000), log, tmp, split=False)
                res[f"throughput_{kind}_{'log' if log else 'nolog'}"] = {
                    "wall_s": whole["wall_s"],
                    "x_realtime": default_s / whole["wall_s"],
                    "close_s": whole["close_s"],
                    "dropped": whole["dropped"],
                    "trip": whole["trip"],
                }
            wall = hil_run_wall(kind, default_s, tmp)
            res[f"command_{kind}"] = {"wall_s": wall, "x_realtime": default_s / wall}
        # a short run: what start-up and shut-down cost against a run of a few seconds
        wall = hil_run_wall("dtsmnac", SHORT_RUN_S, tmp)
        res["command_dtsmnac_short"] = {"duration_s": SHORT_RUN_S, "wall_s": wall,
                                        "x_realtime": SHORT_RUN_S / wall}
        res["controller_step"] = controller_step(5_000 if quick else 100_000)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20_000)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    res = measure(2_000 if args.quick else args.cycles, 3.0 if args.quick else 30.0, quick=args.quick)

    def clean(o):
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, np.ndarray):
            return None
        return o

    with contextlib.redirect_stderr(io.StringIO()):
        print(json.dumps(clean(res), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
