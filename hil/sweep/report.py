"""The sweep's summary: a table (DIR/summary.md, also printed) and its figures.

Grouped by scenario (when the spec names scenarios) and controller, on the last-lap RMS
Cartesian error. Statistics are over the runs that finished (exit code 0); the others are
counted as failed. The robustness envelope is, per controller, the share of all its runs
that finished within a given error: a failed run is within none. A numeric grid key also
gets the error against it, a line per group of the other labels.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from hil.sweep.style import MEDIAN_COLOUR, colours, plain_log_ticks

ERROR = "rms_cartesian_error_last_lap_m"
PARTIAL = "last_lap_partial"  # hil.sweep.point's column: 1 where the run was shorter than a lap
MAX_ERROR = "max_cartesian_error_m"
UM = 1e6


def _controller(row: dict[str, Any]) -> str:
    return str(row.get("controller.kind") or row.get("controller") or "unknown")


def _groups(rows: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        groups[(str(row.get("scenario") or "all"), _controller(row))].append(row)
    return dict(groups)


def _ok(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    """`key` of the runs that finished and have it (a metric over no samples is null)."""
    return np.array([r[key] for r in rows if r.get("exit_code") == 0 and r.get(key) is not None], dtype=float)


def _positive(x: np.ndarray) -> np.ndarray:
    return x[np.isfinite(x) & (x > 0)]  # what a log axis can show


def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (scenario, controller): runs, failed, and the error's median / p95 / worst in µm
    (null where no run finished)."""
    out = []
    for (scenario, controller), group in _groups(rows).items():
        err, mx = _ok(group, ERROR), _ok(group, MAX_ERROR)
        stats = {"median_um": None, "p95_um": None, "worst_um": None, "worst_max_um": None}
        if err.size:
            stats.update(median_um=float(np.median(err) * UM), p95_um=float(np.percentile(err, 95) * UM),
                         worst_um=float(err.max() * UM))
        if mx.size:
            stats["worst_max_um"] = float(mx.max() * UM)
        partial = sum(bool(r.get(PARTIAL)) for r in group if r.get("exit_code") == 0)
        out.append({"scenario": scenario, "controller": controller, "runs": len(group),
                    "failed": sum(r.get("exit_code") != 0 for r in group), "shorter_than_a_lap": partial,
                    **stats})
    return out


def _um(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def format_summary(summary: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table."""
    lines = ["| scenario | controller | runs | failed | last-lap RMS median µm | p95 µm | worst µm "
             "| worst max error µm |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    mark = lambda s: " *" if s.get("shorter_than_a_lap") else ""  # noqa: E731
    lines += [f"| {s['scenario']} | {s['controller']} | {s['runs']} | {s['failed']} | {_um(s['median_um'])}"
              f"{mark(s)} | {_um(s['p95_um'])}{mark(s)} | {_um(s['worst_um'])}{mark(s)} "
              f"| {_um(s['worst_max_um'])} |" for s in summary]
    short = sum(s.get("shorter_than_a_lap", 0) for s in summary)
    if short:
        lines += ["", f"\\* {short} finished run(s) were shorter than a lap: their \"last-lap\" RMS is "
                  "over the whole run (approach excluded), not over a lap."]
    return "\n".join(lines) + "\n"


def _save(fig: Figure, path: Path) -> Figure:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig


def plot_errors(rows: list[dict[str, Any]], path: Path) -> Figure:
    """Box plots of the last-lap RMS per scenario, one box per controller in its colour
    (hil.sweep.style), the median a black line on it; returns the figure it saved."""
    groups = _groups(rows)
    scenarios = list(dict.fromkeys(s for s, _ in groups))
    controllers = list(dict.fromkeys(c for _, c in groups))
    colour = colours(controllers)
    fig = Figure(figsize=(max(6.0, 1.2 * len(scenarios) * len(controllers)), 4.5))
    ax = fig.subplots()
    width = 0.8 / len(controllers)
    for j, controller in enumerate(controllers):
        data = [_positive(_ok(groups.get((s, controller), []), ERROR)) * UM for s in scenarios]
        positions = [i + (j - (len(controllers) - 1) / 2) * width for i in range(len(scenarios))]
        keep = [(d, p) for d, p in zip(data, positions, strict=True) if d.size]
        if keep:
            box = ax.boxplot([d for d, _ in keep], positions=[p for _, p in keep], widths=width * 0.9,
                             patch_artist=True, manage_ticks=False,
                             medianprops={"color": MEDIAN_COLOUR, "linewidth": 2.0})
            for patch in box["boxes"]:
                patch.set_facecolor(colour[controller])
                patch.set_gid(f"box:{controller}")
            for line in box["medians"]:
                line.set_gid(f"median:{controller}")
        ax.plot([], [], color=colour[controller], linewidth=8, label=controller)
    ax.plot([], [], color=MEDIAN_COLOUR, linewidth=2.0, label="median")
    ax.set_xticks(range(len(scenarios)), scenarios)
    ax.set_yscale("log")
    plain_log_ticks(ax.yaxis)
    ax.set_ylabel("last-lap RMS Cartesian error, µm")
    ax.set_title("error per scenario and controller (finished runs)")
    ax.legend()
    ax.grid(True, axis="y", which="both", alpha=0.3)
    return _save(fig, path)


def plot_envelope(rows: list[dict[str, Any]], path: Path) -> Figure:
    """Per controller, the share of its runs within each error (failed runs within none)."""
    by_controller: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        by_controller[_controller(row)].append(row)
    colour = colours(by_controller)
    fig = Figure(figsize=(6.5, 4.5))
    ax = fig.subplots()
    for controller, group in by_controller.items():
        err = np.sort(_positive(_ok(group, ERROR))) * UM
        if err.size:
            share = np.arange(1, err.size + 1) / len(group)
            ax.step(np.concatenate([[err[0]], err]), np.concatenate([[0.0], share]), where="post",
                    color=colour[controller], label=f"{controller} ({len(group)} runs)")
    ax.set_xscale("log")
    plain_log_ticks(ax.xaxis)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("last-lap RMS Cartesian error, µm")
    ax.set_ylabel("share of runs within it")
    ax.set_title("robustness envelope")
    ax.legend(loc="lower right")
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def numeric_keys(rows: list[dict[str, Any]], keys: list[str]) -> list[str]:
    """Those of the grid's `keys` whose values in `rows` are all numbers, two or more of them."""
    return [k for k in keys if all(_number(r.get(k)) for r in rows) and len({r[k] for r in rows}) > 1]


def plot_by_param(rows: list[dict[str, Any]], param: str, others: list[str], path: Path) -> Figure:
    """The last-lap RMS against a numeric grid key: a line per group of the other labels
    (`others`: scenario, controller, the other grid keys) through the median of its finished
    runs at each value, each run a faint dot; a controller's lines in its colour, told apart
    by their style."""
    lines: dict[tuple[str, tuple[Any, ...]], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        lines[(_controller(row), tuple(row.get(k) for k in others))].append(row)
    colour = colours(c for c, _ in lines)
    styles = ("-", "--", ":", "-.")
    seen: dict[str, int] = defaultdict(int)
    fig = Figure(figsize=(7.0, 4.5))
    ax = fig.subplots()
    for (controller, rest), group in lines.items():
        xs, medians = [], []
        for x in sorted({r[param] for r in group}):
            err = _positive(_ok([r for r in group if r[param] == x], ERROR)) * UM
            if err.size:
                ax.plot([x] * err.size, err, "o", color=colour[controller], alpha=0.25, markersize=3)
                xs.append(x)
                medians.append(float(np.median(err)))
        style = styles[seen[controller] % len(styles)]
        seen[controller] += 1
        label = ", ".join([controller, *(f"{k}={v}" for k, v in zip(others, rest, strict=True)
                                         if v is not None and k != "controller.kind")])
        ax.plot(xs, medians, style, marker="o", color=colour[controller], label=label, gid=f"line:{label}")
    ax.set_yscale("log")
    plain_log_ticks(ax.yaxis)
    ax.set_xlabel(param)
    ax.set_ylabel("last-lap RMS Cartesian error, µm")
    ax.set_title(f"error against {param} (median of finished runs; dots: each run)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def write_report(rows: list[dict[str, Any]], out: Path,
                 grid: list[str] | None = None) -> tuple[str, list[Path]]:
    """summary.md and the figures in `out`, with error_by_<key>.png for each numeric key of
    the `grid`; returns the table's text and the files written."""
    text = format_summary(summarize(rows))
    (out / "summary.md").write_text(text)
    paths = [out / "summary.md"]
    if any(math.isfinite(v) and v > 0 for v in _ok(rows, ERROR)):  # something for log axes
        for name, plot in (("error_by_scenario.png", plot_errors), ("envelope.png", plot_envelope)):
            plot(rows, out / name)
            paths.append(out / name)
        grid = grid or []
        for key in numeric_keys(rows, grid):
            others = ["scenario", *(k for k in grid if k != key)]
            plot_by_param(rows, key, others, out / f"error_by_{key}.png")
            paths.append(out / f"error_by_{key}.png")
    return text, paths
