"""`hil compare A B [C ...]`: the inspect metrics of runs side by side, their ratios to A,
overlaid plots. Units are those of `hil inspect`: µm, mrad, N·m, µs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from configs import get_dotted
from hil.log.mcapio import read_log
from hil.offline.outputs import check_output, check_output_dir
from hil.offline.summary import summarize_log

# (key in the inspect object, label, scale for the table, unit)
METRICS = [
    ("rms_cartesian_error_m", "RMS Cartesian error", 1e6, "µm"),
    ("max_cartesian_error_m", "max Cartesian error", 1e6, "µm"),
    ("rms_cartesian_error_last_lap_m", "last-lap RMS Cartesian", 1e6, "µm"),
    ("rms_joint_error_rad", "RMS joint error j1 j2", 1e3, "mrad"),
    ("max_joint_error_rad", "max joint error j1 j2", 1e3, "mrad"),
    ("max_abs_torque_nm", "max |torque| j1 j2", 1.0, "N·m"),
    ("move_settle_time_s.max", "pick_place max settling time", 1e3, "ms"),
    ("move_overshoot_m.max", "pick_place max overshoot", 1e6, "µm"),
    ("move_end_of_dwell_error_m.max", "pick_place max end-of-dwell error", 1e6, "µm"),
    ("move_peak_error_m.max", "pick_place max peak move error", 1e6, "µm"),
    ("move_peak_error_m.median", "pick_place median peak move error", 1e6, "µm"),
    ("compute_us.p50", "compute p50", 1.0, "µs"),
    ("compute_us.p999", "compute p99.9", 1.0, "µs"),
    ("cycle_jitter_us.p999", "cycle jitter p99.9", 1.0, "µs"),
    ("overruns", "overruns", 1.0, ""),
    ("missed_frames", "missed frames", 1.0, ""),
    ("dropped_records", "dropped records", 1.0, ""),
    ("cycles", "cycles", 1.0, ""),
]
# wall time: in lockstep no real-time figure
TIMING = ("compute_us.p50", "compute_us.p999", "cycle_jitter_us.p999")


COMPARE_FIGURES = ("compare_xy.png", "compare_error.png", "compare_torques.png")


def letters(n: int) -> list[str]:
    """The logs' names in the result: a, b, c, ..."""
    return [chr(ord("a") + i) for i in range(n)]


def _ratio(a: Any, b: Any) -> Any:
    """b / a elementwise; None where a is 0 or either is null."""
    if a is None or b is None:
        return None
    if isinstance(a, list):
        return [_ratio(x, y) for x, y in zip(a, b, strict=True)]
    return None if not a else float(b) / float(a)


def _ratios(values: dict[str, Any]) -> dict[str, Any]:
    """Each log's value over A's: "ratio" for B (as with two logs), "ratio_c", ... for the others."""
    a = values["a"]
    return {("ratio" if k == "b" else f"ratio_{k}"): _ratio(a, v) for k, v in values.items() if k != "a"}


def compare_logs(*paths: str | Path) -> dict[str, Any]:
    """Every log's inspect object under its letter ("a", "b", ...), and per metric and per lap
    (the laps every run has) each log's value and its ratio to A ("ratio" = B/A, "ratio_c" = C/A, ...)."""
    if len(paths) < 2:
        raise ValueError("compare needs two or more logs")
    names = letters(len(paths))
    ds = dict(zip(names, (summarize_log(read_log(p, frames=False)) for p in paths), strict=True))
    metrics = {}
    for key, *_ in METRICS:
        values = {n: get_dotted(d, key) for n, d in ds.items()}
        metrics[key] = values | _ratios(values)
    per_lap = [d["per_lap_rms_cartesian_error_m"] for d in ds.values()]
    laps = []
    for i in range(min(len(x) for x in per_lap)):
        values = {n: lap[i] for n, lap in zip(names, per_lap, strict=True)}
        laps.append({"lap": i + 1} | values | _ratios(values))
    return {"logs": names, **ds, "metrics": metrics, "per_lap_rms_cartesian_error_m": laps}


def _cell(v: Any, scale: float) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, list):
        return " ".join(_cell(x, scale) for x in v)
    if isinstance(v, int) and scale == 1.0:
        return str(v)
    return f"{v * scale:.4g}"


def format_compare(d: dict[str, Any]) -> str:
    """The table: a column per log, then one per ratio to A; timing rows say when a run was lockstep."""
    names = d["logs"]
    runs = [d[n] for n in names]
    ratio_keys = ["ratio" if n == "b" else f"ratio_{n}" for n in names[1:]]
    head = [("", *(n.upper() for n in names), *(f"{n.upper()}/A" for n in names[1:])),
            ("log", *(Path(r["path"]).name for r in runs), *("" for _ in ratio_keys)),
            ("controller", *(r["controller"] for r in runs), *("" for _ in ratio_keys)),
            ("pacing", *(r["pacing"] for r in runs), *("" for _ in ratio_keys)),
            ("complete", *(str(r["complete"]) for r in runs), *("" for _ in ratio_keys))]

    def row(label: str, values: dict[str, Any], scale: float) -> tuple[str, ...]:
        return (label, *(_cell(values[n], scale) for n in names),
                *(_cell(values[k], 1.0) for k in ratio_keys))

    lockstep = any(r["pacing"] == "lockstep" for r in runs)
    rows = head + [
        row((f"{label} [{unit}]" if unit else label)
            + (" (lockstep: not real time)" if lockstep and key in TIMING else ""), d["metrics"][key], scale)
        for key, label, scale, unit in METRICS
    ] + [row(f"lap {lap['lap']} RMS [µm]", lap, 1e6) for lap in d["per_lap_rms_cartesian_error_m"]]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                               enumerate(zip(r, widths, strict=True))).rstrip() for r in rows)


def compare_plots(a: str | Path, b: str | Path, out_dir: str | Path,
                  more: Sequence[str | Path] = ()) -> list[Path]:
    """The runs (A, B and any more) overlaid: XY paths with their magnified normal errors, the
    error curves with the per-lap RMS, and the torques sent against the clamp."""
    from hil.offline import plot  # matplotlib: the [plot] extra, needed only for the figures

    inputs = [a, b, *more]
    out = Path(out_dir)
    check_output_dir(out)
    for name in COMPARE_FIGURES:
        check_output(out / name, *inputs)
    logs = [read_log(p, frames=False) for p in inputs]
    out.mkdir(parents=True, exist_ok=True)
    names = [f"{n.upper()}: {log.config.get('controller', {}).get('kind', Path(p).stem)}"
             for n, log, p in zip(letters(len(inputs)), logs, inputs, strict=True)]
    runs = list(zip(names, logs, strict=True))
    figures = (plot.fig_xy(runs), plot.fig_error(runs), plot.fig_torques(runs))
    paths: list[Path] = []
    for name, fig in zip(COMPARE_FIGURES, figures, strict=True):
        plot.save(fig, out, name, paths)
    return paths
