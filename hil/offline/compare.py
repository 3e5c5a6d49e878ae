"""`hil compare A B`: the inspect metrics of two runs side by side, their ratio, overlaid plots."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from configs import get_dotted
from hil.log.mcapio import read_log
from hil.offline import plot
from hil.offline.outputs import refuse_overwrite
from hil.offline.summary import summarize_log

# (key in the inspect object, label, scale for the table, unit)
METRICS = [
    ("rms_cartesian_error_m", "RMS Cartesian error", 1e3, "mm"),
    ("max_cartesian_error_m", "max Cartesian error", 1e3, "mm"),
    ("rms_cartesian_error_last_lap_m", "last-lap RMS Cartesian", 1e3, "mm"),
    ("rms_joint_error_rad", "RMS joint error", 1e3, "mrad"),
    ("max_joint_error_rad", "max joint error", 1e3, "mrad"),
    ("max_abs_torque_nm", "max |torque|", 1.0, "N·m"),
    ("compute_us.p50", "compute p50", 1.0, "µs"),
    ("compute_us.p999", "compute p99.9", 1.0, "µs"),
    ("cycle_jitter_us.p999", "cycle jitter p99.9", 1.0, "µs"),
    ("overruns", "overruns", 1.0, ""),
    ("missed_frames", "missed frames", 1.0, ""),
    ("dropped_records", "dropped records", 1.0, ""),
    ("cycles", "cycles", 1.0, ""),
]


COMPARE_FIGURES = ("compare_xy.png", "compare_error.png", "compare_torques.png")


def _ratio(a: Any, b: Any) -> Any:
    """b / a elementwise; None where a is 0 or either is null."""
    if a is None or b is None:
        return None
    if isinstance(a, list):
        return [_ratio(x, y) for x, y in zip(a, b, strict=True)]
    return None if not a else float(b) / float(a)


def compare_logs(a: str | Path, b: str | Path) -> dict[str, Any]:
    """Both inspect objects plus, per metric, {a, b, ratio = b / a}; per-lap errors aligned."""
    da, db = summarize_log(read_log(a, frames=False)), summarize_log(read_log(b, frames=False))
    metrics = {}
    for key, *_ in METRICS:
        va, vb = get_dotted(da, key), get_dotted(db, key)
        metrics[key] = {"a": va, "b": vb, "ratio": _ratio(va, vb)}
    la, lb = da["per_lap_rms_cartesian_error_m"], db["per_lap_rms_cartesian_error_m"]
    laps = [{"lap": i + 1, "a": x, "b": y, "ratio": _ratio(x, y)}
            for i, (x, y) in enumerate(zip(la, lb, strict=False))]  # laps both runs have
    return {"a": da, "b": db, "metrics": metrics, "per_lap_rms_cartesian_error_m": laps}


def _cell(v: Any, scale: float) -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return " ".join(_cell(x, scale) for x in v)
    if isinstance(v, int) and scale == 1.0:
        return str(v)
    return f"{v * scale:.4g}"


def format_compare(d: dict[str, Any]) -> str:
    a, b = d["a"], d["b"]
    head = [("", "A", "B", "B/A"),
            ("log", Path(a["path"]).name, Path(b["path"]).name, ""),
            ("controller", a["controller"], b["controller"], ""),
            ("complete", str(a["complete"]), str(b["complete"]), "")]
    rows = head + [
        (f"{label} [{unit}]" if unit else label, _cell(d["metrics"][key]["a"], scale),
         _cell(d["metrics"][key]["b"], scale), _cell(d["metrics"][key]["ratio"], 1.0))
        for key, label, scale, unit in METRICS
    ] + [(f"lap {lap['lap']} RMS [mm]", _cell(lap["a"], 1e3), _cell(lap["b"], 1e3), _cell(lap["ratio"], 1.0))
         for lap in d["per_lap_rms_cartesian_error_m"]]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    return "\n".join("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                               enumerate(zip(r, widths, strict=True))).rstrip() for r in rows)


def compare_plots(a: str | Path, b: str | Path, out_dir: str | Path) -> list[Path]:
    """Both runs overlaid: XY paths with their magnified normal errors, the error curves with
    the per-lap RMS, and the torques sent against the clamp."""
    out = Path(out_dir)
    for name in COMPARE_FIGURES:
        refuse_overwrite(out / name, a, b)
    la, lb = read_log(a, frames=False), read_log(b, frames=False)
    out.mkdir(parents=True, exist_ok=True)
    names = [f"A: {la.config.get('controller', {}).get('kind', Path(a).stem)}",
             f"B: {lb.config.get('controller', {}).get('kind', Path(b).stem)}"]
    runs = list(zip(names, (la, lb), strict=True))
    figures = (plot.fig_xy(runs), plot.fig_error(runs), plot.fig_torques(runs))
    paths: list[Path] = []
    for name, fig in zip(COMPARE_FIGURES, figures, strict=True):
        plot.save(fig, out, name, paths)
    return paths
