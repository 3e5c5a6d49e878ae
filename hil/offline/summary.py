"""`hil inspect`: one JSON object (docs/design.md §8) and a human table for a log.

Reads the whole log with `mcapio.read_log` (numpy per channel) and leaves the arithmetic to
`analysis.summarize`; this module only joins it with what the metadata and the writer's
final summary say (controller, pacing, exit reason, drop counts).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import configs
from configs import ConfigError, get_dotted
from drivers.identity import describe as describe_identity
from drivers.protocol import JointScaling
from hil.log.mcapio import LogData, read_log
from hil.log.record import FLAG_STOPPING
from hil.offline import analysis, moves
from numeric.pick_place import Schedule


def period_of(log: LogData) -> float:
    """loop.period_s from the config, else the median step of the records' robot time."""
    period = get_dotted(log.config, "loop.period_s")
    if period is not None:   # the reader kept only a value the schema allows
        return float(period)
    t = log.records["t"]
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.001


def clamp_of(config: dict) -> tuple[list[float], list[float]] | None:
    """(clamp, drive unit) per joint in N·m as the loop sent torques: safety.torque_limit_nm, or
    the drive's max torque where that is lower (the units saturate there); None without a config."""
    try:
        typed = configs.from_mapping(config)
    except ConfigError:
        return None
    scaling = [JointScaling.from_config(j) for j in typed.joints]
    return ([min(lim, s.max_torque_nm) for lim, s in zip(typed.safety.torque_limit_nm, scaling, strict=True)],
            [s.nm_per_unit for s in scaling])


def move_metrics_of(log: LogData, period: float) -> dict[str, Any]:
    """pick_place's per-move metrics, timed by the schedule of the config the log stored; all
    null for another path kind (or a pick_place log whose config does not check)."""
    if get_dotted(log.config, "trajectory.kind") != "pick_place":
        return moves.not_applicable()
    try:
        tr = configs.from_mapping(log.config).trajectory
    except ConfigError:
        return moves.not_applicable()
    return moves.move_metrics(log.records, Schedule.of(tr), tr.pick_place.settle_tolerance_m, period)


def summarize_log(log: LogData) -> dict[str, Any]:
    """The inspect object for a log already read (compare and plot share it)."""
    period = period_of(log)
    pacing = get_dotted(log.config, "loop.pacing", "unknown")
    lap_s = float(get_dotted(log.config, "trajectory.period_s", 10.0))
    rec = log.records
    d: dict[str, Any] = {
        "path": str(log.path),
        "complete": log.complete,
        "controller": get_dotted(log.config, "controller.kind", "unknown"),
        "pacing": pacing,
        "trajectory": get_dotted(log.config, "trajectory.kind", "unknown"),
        "period_s": period,
        "lap_s": lap_s,
        "duration_s": float(np.count_nonzero((rec["flags"] & FLAG_STOPPING) == 0) * period),
        "t_first_s": float(rec["t"][0]) if len(rec) else 0.0,
        "t_last_s": float(rec["t"][-1]) if len(rec) else 0.0,
    }
    d.update(analysis.summarize(rec, period, lap_s, pacing, clamp_of(log.config)))
    d.update(move_metrics_of(log, period))
    s = log.summary or {}
    d["exit_reason"] = s.get("exit_reason", "unknown (log unfinished)" if not log.complete else "unknown")
    d["dropped_records"] = int(s.get("dropped_records", 0))
    d["dropped_frames"] = int(s.get("dropped_frames", 0))
    d["dropped_events"] = int(s.get("dropped_events", 0))
    d["drop_counts_known"] = log.summary is not None
    d["frames"] = log.frame_count
    d["frames_ignored"] = dict(s.get("frames_ignored", {}))  # malformed, unknown, late, error frames, ...
    d["glitches"] = int(s.get("glitches", 0))
    drives = s.get("drives")  # each drive's identity as read at bring-up (null: not read)
    d["drives"] = [x if isinstance(x, dict) else None for x in drives] if isinstance(drives, list) else None
    if "live_clients" in s:  # a `hil run --live`: what the WebSocket clients got and lost
        d["live"] = {k: int(s.get(f"live_{k}", 0)) for k in ("clients", "sent", "dropped")}
    d["weights_samples"] = 0 if log.weights is None else int(len(log.weights))
    d["events"] = [{"t": e["t"], "kind": e["kind"], "detail": e["detail"]} for e in log.events]
    if not log.complete:
        d["incomplete_reason"] = log.stop_reason
    d["bytes_after_footer"] = log.bytes_after_footer  # 0, or what no log of ours puts there
    d["skipped"] = list(log.skipped)  # what the reader passed over (damage, foreign layout)
    return d


def inspect_log(path: str | Path) -> dict[str, Any]:
    """`hil inspect LOG --json`. Raises mcapio.LogError for a file that is not a bridge log."""
    return summarize_log(read_log(path, frames=False))


def _fmt_p(p: dict[str, float]) -> str:
    return f"p50 {p['p50']:.1f}  p99 {p['p99']:.1f}  p99.9 {p['p999']:.1f}  max {p['max']:.1f}"


def _opt(v: float | list[float] | None, scale: float, fmt: str, unit: str) -> str:
    """A metric for the table in its one unit: "n/a" where it is null (no samples), a per-joint
    pair labelled j1 / j2."""
    if v is None:
        return "n/a"
    if isinstance(v, list):
        return "  ".join(f"j{i} {x * scale:{fmt}}" for i, x in enumerate(v, 1)) + f" {unit}"
    return f"{v * scale:{fmt}} {unit}"


def _spread(v: dict[str, float | None] | None, scale: float, fmt: str, unit: str) -> str:
    """A pick_place aggregate: max, median and the last lap's max; "n/a" for another path kind."""
    if v is None:
        return "n/a"
    return (f"max {_opt(v['max'], scale, fmt, unit)}   median {_opt(v['median'], scale, fmt, unit)}"
            f"   last lap max {_opt(v['last_lap_max'], scale, fmt, unit)}")


def _moves_row(d: dict[str, Any]) -> str:
    if d["moves"] is None:
        return "n/a"
    return f"{len(d['moves'])} complete, {d['moves_unsettled']} not settled within the dwell"


NOT_REAL_TIME = "   (lockstep: wall time of an unpaced run, not a real-time figure)"


def format_inspect(d: dict[str, Any]) -> str:
    """The human table of `hil inspect LOG` (and of `hil run`'s summary)."""
    note = NOT_REAL_TIME if d["pacing"] == "lockstep" else ""
    rows = [
        ("log", d["path"] + ("" if d["complete"] else f"   [INCOMPLETE: {d.get('incomplete_reason', '')}]")),
        ("controller / pacing", f"{d['controller']} / {d['pacing']}   trajectory {d['trajectory']}"),
        ("cycles", f"{d['cycles']} ({d['tracking_cycles']} tracking)   {d['duration_s']:.3f} s at "
                   f"T0 = {d['period_s'] * 1e3:g} ms"),
        ("exit", d["exit_reason"]),
        ("RMS joint error", _opt(d["rms_joint_error_rad"], 1e3, ".3f", "mrad")),
        ("max joint error", _opt(d["max_joint_error_rad"], 1e3, ".3f", "mrad")),
        ("RMS Cartesian error", _opt(d["rms_cartesian_error_m"], 1e6, ".2f", "µm") + "   max "
                                + _opt(d["max_cartesian_error_m"], 1e6, ".2f", "µm")),
        ("last lap RMS", _opt(d["rms_cartesian_error_last_lap_m"], 1e6, ".2f", "µm")
                         + ("   (run shorter than a lap: whole run)" if d["last_lap_partial"] else "")),
        ("per-lap RMS", "  ".join(f"{x * 1e6:.2f}" for x in d["per_lap_rms_cartesian_error_m"]) + " µm"
                        if d["per_lap_rms_cartesian_error_m"] else "-"),
        ("pick_place moves", _moves_row(d)),
        ("settling time", _spread(d["move_settle_time_s"], 1e3, ".1f", "ms")),
        ("overshoot", _spread(d["move_overshoot_m"], 1e6, ".2f", "µm")),
        ("end-of-dwell error", _spread(d["move_end_of_dwell_error_m"], 1e6, ".2f", "µm")),
        ("peak move error", _spread(d["move_peak_error_m"], 1e6, ".2f", "µm")),
        ("IAE / ISE Cartesian", _opt(d["iae_cartesian_error_m_s"], 1e6, ".3f", "µm·s") + "   "
                                + _opt(d["ise_cartesian_error_m2_s"], 1e12, ".3f", "µm²·s")),
        ("IAE joint", _opt(d["iae_joint_error_rad_s"], 1e3, ".4f", "mrad·s")),
        ("ISE joint", _opt(d["ise_joint_error_rad2_s"], 1e12, ".1f", "µrad²·s")),
        ("max |torque|", _opt(d["max_abs_torque_nm"], 1.0, ".2f", "N·m")),
        ("torque total variation", _opt(d["torque_total_variation_nm_per_s"], 1.0, ".2f", "N·m/s")),
        ("control energy", _opt(d["control_energy_nm2_s"], 1.0, ".1f", "N²·m²·s")),
        ("torque at clamp", _opt(d["torque_at_clamp_share"], 100.0, ".2f", "% of control cycles")),
        ("compute", _fmt_p(d["compute_us"]) + " µs" + note),
        ("cycle jitter", _fmt_p(d["cycle_jitter_us"]) + " µs" + note),
        ("latency", _fmt_p(d["latency_us"]) + " µs" + note),
        ("bus load", f"mean {d['bus_load']['mean'] * 100:.1f} %  max {d['bus_load']['max'] * 100:.1f} %"),
        ("overruns / missed", f"{d['overruns']} overruns, {d['missed_frames']} missed encoder frames"),
        ("stale samples", "  ".join(f"{kind} {v[0]} / {v[1]}" for kind, v in d["stale_samples"].items())),
        ("dropped", f"{d['dropped_records']} records, {d['dropped_frames']} frames"
                    + ("" if d["drop_counts_known"] else " (unknown: no final summary)")
                    + (f", {d['missing_records']} records missing" if d["missing_records"] else "")),
        ("events", str(len(d["events"]))),
    ]
    if any(d.get("drives") or ()):  # absent from logs older than the identity read
        rows.insert(-1, ("drives", "; ".join(f"node {x.get('node')}: {describe_identity(x)}"
                                             for x in d["drives"] if x)))
    if "live" in d:
        rows.insert(-1, ("live view", f"{d['live']['clients']} clients, {d['live']['sent']} messages sent, "
                                      f"{d['live']['dropped']} dropped (slow clients' oldest)"))
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    lines += [f"  {e['t']:10.3f} s  {e['kind']:<12} {e['detail']}" for e in d["events"][:20]]
    if len(d["events"]) > 20:
        lines.append(f"  … {len(d['events']) - 20} more (see --json)")
    return "\n".join(lines)


# (header, cell of an inspect object) per column of `hil inspect A B ...`, µm and N·m as above
ROW_COLUMNS: list[tuple[str, Any]] = [
    ("log", lambda d: d["path"] + ("" if d["complete"] else " [INCOMPLETE]")),
    ("controller", lambda d: d["controller"]),
    ("pacing", lambda d: d["pacing"]),
    ("cycles", lambda d: str(d["cycles"])),
    ("exit", lambda d: d["exit_reason"]),
    ("RMS Cart. µm", lambda d: _cell(d["rms_cartesian_error_m"], 1e6)),
    ("max Cart. µm", lambda d: _cell(d["max_cartesian_error_m"], 1e6)),
    ("last lap µm", lambda d: _cell(d["rms_cartesian_error_last_lap_m"], 1e6)),
    ("max |τ| j1 j2 N·m", lambda d: _cell(d["max_abs_torque_nm"], 1.0)),
    ("overruns", lambda d: str(d["overruns"])),
    ("missed", lambda d: str(d["missed_frames"])),
]


def _cell(v: float | list[float] | None, scale: float) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, list):
        return " ".join(_cell(x, scale) for x in v)
    return f"{v * scale:.2f}"


def format_inspect_rows(ds: list[dict[str, Any]]) -> str:
    """`hil inspect A B ...`: one row per log, the key figures (`--json` has them all)."""
    rows = [[h for h, _ in ROW_COLUMNS]] + [[cell(d) for _, cell in ROW_COLUMNS] for d in ds]
    widths = [max(len(r[i]) for r in rows) for i in range(len(ROW_COLUMNS))]
    return "\n".join("  ".join(c.ljust(w) if i < 5 else c.rjust(w) for i, (c, w) in
                               enumerate(zip(r, widths, strict=True))).rstrip() for r in rows)
