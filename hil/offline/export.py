"""`hil export`: a log's raw CAN frames as a candump -L file, or its cycle records as CSV.

candump -L lines, `(seconds.micro) vcan0 181#0102030405060708 R`, replay with can-utils'
canplayer and read back with python-can's `can.LogReader`. The interface is the one the
run used (`bus.channel` of the stored config). A realtime run's times are the loop's
monotonic clock, as candump's own, the bus's times. A lockstep run's host times say how fast
this machine computed, not when the robot sent (a 5 s run may take 0.87 s), so its frames are
stamped with robot time: between two cycles' SYNCs a frame's host time is mapped linearly
onto their robot times (k·T0), so cycle k's frames are at LEAD + k·T0 in the order sent;
the frames before the loop (boot) and after it keep their host spacing, and LEAD is the
whole seconds that puts the first frame at or after 0 (no comment line says so: python-can's
reader takes every line for a frame; docs/logs.md does). `absolute=True` gives epoch
times instead, through the wall/monotonic pair the run stored (metadata `clock`; in
lockstep cycle 0 is at its host epoch time). The trailing R/T is the direction (python-can reads it;
canplayer ignores it). Error frames carry CAN_ERR_FLAG in the id (8 hex digits), remote
frames `#R<dlc>`, ids above 0x7FF or with flags bit2 set are written as 29-bit ids.

CSV: one row per cycle, a column per value, each named for what it is, with its unit
(`q1_rad`, `tau_cmd2_Nm`, joints 1-based as in the plots and the DBC); the `internals` are
named for the logged controller (docs/logs.md lists every column).
"""

from __future__ import annotations

import re
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

import numpy as np

from configs import get_dotted
from drivers.frames import FLAG_ERROR_FRAME, FLAG_EXTENDED_ID, FLAG_REMOTE_FRAME
from hil.log.mcapio import LogData, LogError, read_log
from hil.log.record import FIELDS
from hil.offline.outputs import check_output

CAN_ERR_FLAG = 0x20000000
DEFAULT_CHANNEL = "can0"   # for a log whose config names no usable interface
_CHANNEL_NAME = re.compile(r"[A-Za-z0-9_.:@-]{1,64}")


def _joints(name: str, unit: str) -> list[str]:
    return [f"{name}{j}_{unit}" for j in (1, 2)]


def _terms(unit: str, *terms: str) -> list[str]:
    """Per term, joint 1 then joint 2: the order the PID family fills internals in."""
    return [f"{t}{j}_{unit}" for t in terms for j in (1, 2)]


# Controller.internals per kind, as each controller module's docstring defines them.
INTERNALS_COLUMNS: dict[str, list[str]] = {
    "dtsmnac": ["F_hat1_rad", "F_hat2_rad", "G_hat11_urad_per_Nm", "G_hat12_urad_per_Nm",
                "G_hat21_urad_per_Nm", "G_hat22_urad_per_Nm", "delta_hat1_urad", "delta_hat2_urad"],
    "pid": _terms("Nm", "P", "I", "D") + _joints("pid_e", "rad"),
    "pid_ff": _terms("Nm", "P", "I", "D", "tau_ff"),
    "computed_torque": _terms("rad_s2", "P", "I", "D", "v"),
}

# Record field -> its CSV columns ("internals" is filled per controller kind).
RECORD_COLUMNS: dict[str, list[str]] = {
    "t": ["t_s"],
    "q": _joints("q", "rad"), "q_ref": _joints("q_ref", "rad"), "e": _joints("e", "rad"),
    "s": _joints("s", "rad"),
    "tau_ctrl": _joints("tau_ctrl", "Nm"), "tau_cmd": _joints("tau_cmd", "Nm"),
    "tau_act": _joints("tau_act", "Nm"),
    "xy": ["x_m", "y_m"], "xy_ref": ["x_ref_m", "y_ref_m"],
    "k": ["k"], "mono_ns": ["mono_ns"],
    "wake_jitter_us": ["wake_jitter_us"], "compute_us": ["compute_us"], "latency_us": ["latency_us"],
    "cycle_us": ["cycle_us"], "bus_load": ["bus_load_share"],
    "missed": _joints("missed", "cycles"), "statusword": ["statusword1", "statusword2"],
    "overruns": ["overruns_periods"], "flags": ["flags"], "samples": ["samples"],
}


@contextmanager
def _open_out(out: str | Path):
    if str(out) == "-":
        yield sys.stdout
        return
    try:
        f = open(out, "w", newline="")  # noqa: SIM115 - closed below
    except OSError as err:
        raise LogError(f"--out {out}: cannot write ({err.strerror})") from None
    with f:
        yield f


def candump_line(t_ns: int, can_id: int, data: bytes, direction: int, flags: int, channel: str) -> str:
    if flags & FLAG_ERROR_FRAME:
        ident = f"{CAN_ERR_FLAG | (can_id & 0x1FFFFFFF):08X}"
    elif can_id > 0x7FF or flags & FLAG_EXTENDED_ID:
        ident = f"{can_id & 0x1FFFFFFF:08X}"
    else:
        ident = f"{can_id:03X}"
    payload = f"R{len(data)}" if flags & FLAG_REMOTE_FRAME else data.hex().upper()
    suffix = "" if flags & FLAG_ERROR_FRAME else (" T" if direction else " R")
    stamp = f"{t_ns // 1_000_000_000}.{t_ns % 1_000_000_000 // 1000:06d}"
    return f"({stamp}) {channel} {ident}#{payload}{suffix}\n"


def channel_of(log: LogData) -> str:
    """The interface the run used (`bus.channel`), or DEFAULT_CHANNEL where the stored config
    has none a candump line can carry (one word: no space, no `#`)."""
    channel = get_dotted(log.config, "bus.channel")
    if isinstance(channel, bool) or not isinstance(channel, str | int):
        return DEFAULT_CHANNEL
    return str(channel) if _CHANNEL_NAME.fullmatch(str(channel)) else DEFAULT_CHANNEL


def epoch_offset_ns(log: LogData) -> int:
    """Epoch minus monotonic clock, ns, from the pair the run stored when it started."""
    clock = log.metadata.get("clock")
    pair = [clock.get(k) if isinstance(clock, dict) else None for k in ("epoch_ns", "monotonic_ns")]
    if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**63 for v in pair):
        raise LogError(f"{log.path}: no wall-clock reference stored (metadata 'clock'; logs before it "
                       "have none), so absolute times cannot be given: export without --absolute-time")
    return pair[0] - pair[1]


def robot_times_ns(frames_t_ns: np.ndarray, records: np.ndarray) -> tuple[np.ndarray, int]:
    """A lockstep run's frame times on robot time: (times ns, LEAD ns) as the module says.
    Host time is mapped through the records' (mono_ns, t) pairs; outside them host spacing."""
    host = frames_t_ns.astype(np.int64)
    mono = records["mono_ns"].astype(np.int64)
    robot = np.round(records["t"].astype(np.float64) * 1e9).astype(np.int64)
    keep = np.concatenate([[True], np.diff(mono) > 0])  # np.interp needs increasing x
    mono, robot = mono[keep], robot[keep]
    out = np.round(np.interp(host, mono, robot)).astype(np.int64)
    before, after = host < mono[0], host > mono[-1]
    out[before] = robot[0] - (mono[0] - host[before])
    out[after] = robot[-1] + (host[after] - mono[-1])
    first = int(out.min()) if len(out) else 0
    lead = -(first // 1_000_000_000) * 1_000_000_000 if first < 0 else 0
    return out + lead, lead


def candump_times(log: LogData, absolute: bool) -> tuple[np.ndarray, str]:
    """The frames' candump times (ns) and what they are, in words."""
    frames = log.frames
    host = frames["t_ns"].astype(np.int64)
    lockstep = get_dotted(log.config, "loop.pacing") == "lockstep"
    if lockstep and len(log.records):
        period = float(get_dotted(log.config, "loop.period_s") or 0.0)
        times, lead = robot_times_ns(host, log.records)
        step = f" + k × {period:g} s" if period > 0 else " + k·T0"
        what = (f"lockstep run: robot time, cycle k's frames at {lead / 1e9:.6f}{step} "
                "(frames before and after the loop keep their host spacing)")
        if absolute:
            mono0 = int(log.records["mono_ns"][0]) - int(round(float(log.records["t"][0]) * 1e9)) - lead
            times = times + np.int64(epoch_offset_ns(log) + mono0)
            what += "; since the epoch, cycle 0 at its host time"
        return times, what
    what = "lockstep run without cycle records: host times" if lockstep else \
        "realtime run: the bus's times (the loop's monotonic clock)"
    if absolute:
        host = host + np.int64(epoch_offset_ns(log))
        what += ", since the epoch"
    return host, what


def _write_candump(frames: np.ndarray, f: TextIO, channel: str, t_ns: np.ndarray) -> int:
    lines = [
        candump_line(t, cid, bytes(d[:n]), dr, fl, channel)
        for t, cid, n, dr, fl, d in zip(t_ns.tolist(), frames["can_id"].tolist(),
                                        frames["dlc"].tolist(), frames["direction"].tolist(),
                                        frames["flags"].tolist(), frames["data"], strict=True)
    ]
    f.writelines(lines)
    return len(lines)


def csv_columns(controller: str | None = None) -> list[str]:
    """The CSV header: every record field, the internals named for `controller` (or numbered)."""
    internals = INTERNALS_COLUMNS.get(controller or "", [f"internals{i + 1}" for i in range(8)])
    return [c for name, _typ, _n in FIELDS
            for c in (internals if name == "internals" else RECORD_COLUMNS[name])]


def _write_csv(records: np.ndarray, f: TextIO, controller: str | None) -> int:
    fmts, blocks = [], []
    for name, typ, n in FIELDS:
        col = records[name].reshape(len(records), n)
        fmt = {"f8": "%.17g", "f4": "%.9g"}.get(typ, "%d")
        fmts += [fmt] * n
        blocks.append(col.astype(np.float64) if typ[0] == "f" else col.astype(np.int64))
    f.write(",".join(csv_columns(controller)) + "\n")
    if len(records):
        table = np.empty((len(records), len(fmts)), dtype=object)
        i = 0
        for b in blocks:
            table[:, i:i + b.shape[1]] = b
            i += b.shape[1]
        np.savetxt(f, table, fmt=fmts, delimiter=",")
    return len(records)


def export_log(path: str | Path, fmt: str, out: str | Path, absolute_time: bool = False) -> int:
    """Write `fmt` ("candump" or "csv") of the log at `path` to `out` ("-" = stdout); rows written.

    `absolute_time`: candump times since the epoch (the module says what the times are)."""
    if fmt not in ("candump", "csv"):
        raise LogError(f"--format {fmt}: must be candump or csv")
    if absolute_time and fmt != "candump":
        raise LogError("--absolute-time: only for --format candump (the CSV has t_s and mono_ns)")
    if str(out) != "-":
        check_output(out, path)
    log = read_log(path)
    if fmt == "candump":
        t_ns, _what = candump_times(log, absolute_time)
    with _open_out(out) as f:
        if fmt == "candump":
            return _write_candump(log.frames, f, channel_of(log), t_ns)
        return _write_csv(log.records, f, get_dotted(log.config, "controller.kind"))
