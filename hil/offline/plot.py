"""`hil plot`: the paper's kind of figures (Figs. 5-11) from one log, as PNGs.

Each figure answers a control engineer's question at a glance: joint angles with their error
per joint, the XY path with its error normal to the path magnified, torques against the
clamp, the tracking error with its per-lap RMS, the NN weights per net (F̂, Ĝ, δ̂ as the
paper's Figs. 9-11), and the timing against the deadline. Every plot over time shades the
approach and the safe-stop ramp and marks the run's events (EMCY, trips, safe stop), so a
faulted run's figures show the fault. Long runs are reduced to at most MAX_POINTS per line
(min/max per bin over time, so no spike is lost): a figure cannot show more, and matplotlib
would take seconds per million points.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402 - the backend must be chosen first
from matplotlib import patheffects  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import NullLocator  # noqa: E402

from configs import get_dotted  # noqa: E402
from hil.log.mcapio import LogData, read_log  # noqa: E402
from hil.log.record import FLAG_APPROACH, FLAG_STOPPING  # noqa: E402
from hil.offline import analysis  # noqa: E402
from hil.offline.outputs import check_output, check_output_dir  # noqa: E402
from hil.offline.summary import clamp_of, move_metrics_of, period_of  # noqa: E402

MAX_POINTS = 20000
MAX_LAPS = 1000          # more laps than this (a damaged robot time) are not drawn one by one
MAX_EVENT_LABELS = 6     # events beyond these are drawn, not labelled
FIGURES = ("torques.png", "joints.png", "xy.png", "error.png", "weights.png", "timing.png")
# Bring-up milestones logged at t = 0; everything else (EMCY, trips, safe stop, signals,
# overruns, drops, a shutdown error) is marked on the plots.
ROUTINE_EVENTS = frozenset({"drives_operational", "drives_enabled", "control_start", "config_mismatch"})
EVENT_GID = "event"          # gid of the event markers: tests and tools find them by it
APPROACH_GID = "approach"
STOP_GID = "stop_ramp"
LIMIT_GID = "torque_limit"
Runs = list[tuple[str, LogData]]
OUTLINE = [patheffects.withStroke(linewidth=4, foreground="white")]  # a line readable over dense data


def thin(n: int) -> slice:
    """A stride that keeps at most MAX_POINTS of n samples."""
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def envelope(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to at most MAX_POINTS rows: per bin its min and its max (per column),
    so a spike of one cycle still shows; short series are returned as they are."""
    n = len(t)
    if n <= MAX_POINTS:
        return t, y
    per = -(-n // (MAX_POINTS // 2))
    m = n // per
    with np.errstate(all="ignore"):
        yb = y[: m * per].reshape((m, per) + y.shape[1:])
        lo, hi = np.nanmin(yb, axis=1), np.nanmax(yb, axis=1)
    tb = t[: m * per: per]
    tt = np.repeat(tb, 2)
    yy = np.empty((2 * m,) + y.shape[1:], dtype=np.float64)
    yy[0::2], yy[1::2] = lo, hi
    return tt, yy


def _title(log: LogData) -> str:
    c = log.config
    return f"{c.get('controller', {}).get('kind', '?')} · {c.get('trajectory', {}).get('kind', '?')}" + (
        "" if log.complete else " · INCOMPLETE LOG")


def _new(rows: int, cols: int, size: tuple[float, float], **kw) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, axes


def save(fig: Figure, out_dir: Path, name: str, paths: list[Path]) -> None:
    p = out_dir / name
    for ax in fig.axes:  # a log axis's minor ticks cost the layout half its time and say little
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() == "log":
                axis.set_minor_locator(NullLocator())
    fig.savefig(p, dpi=110)
    paths.append(p)


def _outside_legend(ax: Axes, **kw) -> None:
    """A legend right of the axes: it never covers the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, **kw)


# --- phases and events --------------------------------------------------------------------


def phase_spans(records: np.ndarray, flag: int) -> list[tuple[float, float]]:
    """[t_first, t_last + T0) of each run of consecutive records with `flag` set."""
    on = (records["flags"] & flag) != 0
    if not on.any():
        return []
    t = records["t"]
    edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    spans = [(float(t[a]), float(t[b - 1]) + (step if np.isfinite(step) else 0.0))
             for a, b in zip(edges[0::2], edges[1::2], strict=True)]
    return [(a, b) for a, b in spans if np.isfinite(a) and np.isfinite(b)]


def marked_events(log: LogData) -> list[dict]:
    """The events a plot over time marks: all but the bring-up milestones, at a finite time."""
    out = []
    for e in log.events:
        t = e.get("t")
        if e.get("kind") in ROUTINE_EVENTS or not isinstance(t, int | float) or not np.isfinite(t):
            continue
        out.append(e)
    return out


def _event_colour(level: object) -> str:
    return "red" if isinstance(level, int) and level >= 4 else "darkorange" if level == 3 else "dimgrey"


def decorate_time(axes: list[Axes], runs: Runs, label_on: Axes | None = None) -> None:
    """Shade the approach and the safe-stop ramp, mark every event (a vertical line, its kind
    written on `label_on`, the first axes by default) on each axes of a plot over time."""
    approach, stop, events = set(), set(), []
    for _, log in runs:
        approach.update(phase_spans(log.records, FLAG_APPROACH))
        stop.update(phase_spans(log.records, FLAG_STOPPING))
        events += marked_events(log)
    label_on = label_on or axes[0]
    for ax in axes:
        for i, (a, b) in enumerate(sorted(approach)):
            ax.axvspan(a, b, color="0.85", alpha=0.6, lw=0, zorder=0, gid=APPROACH_GID,
                       label="approach" if i == 0 else None)
        for i, (a, b) in enumerate(sorted(stop)):
            ax.axvspan(a, b, color="mistyrose", alpha=0.9, lw=0, zorder=0, gid=STOP_GID,
                       label="safe-stop ramp" if i == 0 else None)
        if events:
            ax.vlines([e["t"] for e in events], 0, 1, transform=ax.get_xaxis_transform(),
                      colors=[_event_colour(e.get("level")) for e in events], lw=1.0, zorder=3,
                      gid=EVENT_GID, label="event")
    lo, hi = label_on.get_xlim()
    for i, (t, text, colour) in enumerate(event_labels(events)[:MAX_EVENT_LABELS]):
        right_half = t > (lo + hi) / 2
        label = label_on.text(t, 0.96 - 0.11 * i, f" {text} ", transform=label_on.get_xaxis_transform(),
                              va="top", ha="right" if right_half else "left", fontsize=7, color=colour,
                              gid=EVENT_GID, clip_on=True, zorder=4,
                              bbox={"facecolor": "white", "alpha": 0.8, "lw": 0, "pad": 1})
        label.set_in_layout(False)


def event_labels(events: list[dict]) -> list[tuple[float, str, str]]:
    """(t, text, colour) per distinct event time: the kinds at that time, the first one's detail."""
    at: dict[float, list[dict]] = {}
    for e in events:
        at.setdefault(float(e["t"]), []).append(e)
    out = []
    for t, group in at.items():
        detail = str(group[0].get("detail", ""))
        detail = detail if len(detail) <= 48 else detail[:47] + "…"
        kinds = " + ".join(dict.fromkeys(str(e.get("kind")) for e in group))
        level = max((e.get("level") for e in group if isinstance(e.get("level"), int)), default=None)
        out.append((t, f"{kinds}: {detail}" if detail else kinds, _event_colour(level)))
    return out


# --- torques ------------------------------------------------------------------------------


def _draw_limits(ax: Axes, log: LogData, j: int) -> None:
    clamp = clamp_of(log.config)
    if clamp is None:
        return
    lim = clamp[0][j]
    ax.axhline(lim, color="red", ls="--", lw=0.9, gid=LIMIT_GID, label=f"clamp ±{lim:g} N·m")
    ax.axhline(-lim, color="red", ls="--", lw=0.9, gid=LIMIT_GID)


def fig_torques(runs: Runs) -> Figure:
    """Per joint against the clamp of the log's config: for one run the controller's output,
    the torque sent and the drive's actual torque; for several, each run's torque sent and
    its difference from the first run's, cycle by cycle (the same k)."""
    several = len(runs) > 1
    fig, grid = _new(2, 2 if several else 1, (14 if several else 9, 5.5), sharex=True)
    axes = grid[:, 0]
    for j, ax in enumerate(axes):
        for i, (label, log) in reversed(list(enumerate(runs))):
            r = log.records
            if not several:
                t, y = envelope(r["t"], np.stack([r["tau_ctrl"][:, j], r["tau_cmd"][:, j],
                                                  r["tau_act"][:, j]], axis=1))
                ax.plot(t, y[:, 0], lw=1.6, color="0.7", label="controller output")
                ax.plot(t, y[:, 1], lw=0.8, color="C0", label="sent (after clamp, slew)")
                ax.plot(t, y[:, 2], lw=0.6, ls=":", color="C1", label="actual (drive)")
            else:
                t, y = envelope(r["t"], r["tau_cmd"][:, j])
                ax.plot(t, y, lw=0.7, color=f"C{i}", alpha=0.8, label=f"{label}: sent")
        _draw_limits(ax, runs[0][1], j)
        ax.set_ylabel(f"τ{j + 1} [N·m]")
        ax.grid(alpha=0.3)
    if several:
        _draw_differences(grid[:, 1], runs)
    decorate_time(list(grid.ravel()), runs)
    for ax in grid.ravel():
        _outside_legend(ax)
    axes[0].set_title(f"Torque sent — {', '.join(label for label, _ in runs)}" if several
                      else f"Control actions — {_title(runs[0][1])}")
    for ax in grid[-1]:
        ax.set_xlabel("t [s]")
    return fig


def _draw_differences(axes: np.ndarray, runs: Runs) -> None:
    """τ sent by each later run minus the first run's, on the cycles both logged."""
    base_label, base = runs[0]
    for i, (label, log) in enumerate(runs[1:], start=1):
        _, ia, ib = np.intersect1d(base.records["k"], log.records["k"], return_indices=True)
        for j, ax in enumerate(axes):
            d = log.records["tau_cmd"][ib, j] - base.records["tau_cmd"][ia, j]
            t, y = envelope(base.records["t"][ia], d)
            ax.plot(t, y, lw=0.6, color=f"C{i}", label=f"{label} − {base_label}")
    for j, ax in enumerate(axes):
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"Δτ{j + 1} [N·m]")
        ax.grid(alpha=0.3)
    axes[0].set_title("Difference in torque sent, same cycle")


# --- joints -------------------------------------------------------------------------------


def _tracking_ylim(ax: Axes, values: np.ndarray, track: np.ndarray) -> None:
    """Scale an error panel to the tracking cycles: the approach's large blend error would
    otherwise flatten the tracking error to a line (it is drawn, clipped, in the shade)."""
    v = np.abs(values[track])
    v = v[np.isfinite(v)]
    if v.size and v.max() > 0:
        lim = 1.15 * float(v.max())
        ax.set_ylim(-lim if (values[track] < 0).any() else 0.0, lim)


def fig_joints(log: LogData) -> Figure:
    """Per joint: reference and measured angle (left) and their difference e = q − q_ref (right)."""
    r = log.records
    track = analysis.tracking_mask(r)
    fig, axes = _new(2, 2, (12, 5.5), sharex=True)
    for j in (0, 1):
        t, y = envelope(r["t"], np.stack([r["q_ref"][:, j], r["q"][:, j]], axis=1))
        left, right = axes[j]
        left.plot(t, y[:, 0], "k--", lw=0.9, label="reference")
        left.plot(t, y[:, 1], lw=0.8, color="C0", label="measured")
        left.set_ylabel(f"q{j + 1} [rad]")
        te, ye = envelope(r["t"], r["e"][:, j] * 1e3)
        right.plot(te, ye, lw=0.7, color="C4", label="e = q − q_ref")
        _tracking_ylim(right, r["e"][:, j] * 1e3, track)
        right.axhline(0.0, color="k", lw=0.5)
        right.set_ylabel(f"e{j + 1} [mrad]")
        for ax in (left, right):
            ax.grid(alpha=0.3)
    decorate_time(list(axes.ravel()), [("run", log)])
    _outside_legend(axes[0, 0])
    _outside_legend(axes[0, 1])
    axes[0, 0].set_title(f"Joint positions — {_title(log)}")
    axes[0, 1].set_title("Joint error (scaled to the tracking cycles)")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return fig


# --- XY -----------------------------------------------------------------------------------


def normal_error(xy: np.ndarray, xy_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e_n, n): the tool error's component normal to the reference path (m, signed) and the
    unit normals. The tangential part is a lag along the path; e_n is the contour error."""
    with np.errstate(all="ignore"):
        tangent = np.gradient(xy_ref, axis=0) if len(xy_ref) > 1 else np.zeros_like(xy_ref)
        norm = np.hypot(tangent[:, 0], tangent[:, 1])
        n = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1) / np.where(norm > 0, norm, np.inf)[:, None]
        e_n = np.sum((xy - xy_ref) * n, axis=1)
    return e_n, n


def magnification(e_n: list[np.ndarray], extent: float) -> float:
    """The power of ten (1 to 10⁶) that draws the largest normal error at most about a seventh
    of the path's extent: ×1000 for errors of tens of µm on a path of decimetres."""
    peak = max((float(np.nanmax(np.abs(e))) for e in e_n if e.size and np.isfinite(e).any()), default=0.0)
    if not peak > 0 or not np.isfinite(extent) or extent <= 0:
        return 1000.0
    return float(10.0 ** np.clip(np.floor(np.log10(0.15 * extent / peak)), 0, 6))


def fig_xy(runs: Runs) -> Figure:
    """The tool path against the reference (left), and the reference with each run's error
    normal to the path magnified (right): the accuracy the left one cannot show."""
    fig, axes = _new(1, 2, (12, 6))
    path_ax, mag_ax = axes[0]
    ref = runs[0][1].records
    track0 = analysis.tracking_mask(ref)
    rs = ref[track0][thin(int(track0.sum()))]
    approach = ref[(ref["flags"] & FLAG_APPROACH) != 0]
    approach = approach[thin(len(approach))]
    for ax in (path_ax, mag_ax):
        ax.plot(rs["xy_ref"][:, 0], rs["xy_ref"][:, 1], "k--", lw=0.8, zorder=3, label="reference")
    path_ax.plot(approach["xy_ref"][:, 0], approach["xy_ref"][:, 1], color="0.6", lw=0.8, label="approach")
    errors = []
    for _, log in runs:
        r = log.records[analysis.tracking_mask(log.records)]
        errors.append(normal_error(r["xy"], r["xy_ref"]))
    with np.errstate(all="ignore"):
        span = np.nanmax(rs["xy_ref"], axis=0) - np.nanmin(rs["xy_ref"], axis=0) if len(rs) else np.zeros(2)
    gain = magnification([e for e, _ in errors], float(np.nanmax(span)) if len(rs) else 0.0)
    for (label, log), (e_n, n) in zip(runs, errors, strict=True):
        r = log.records[analysis.tracking_mask(log.records)]
        s = thin(len(r))
        path_ax.plot(r["xy"][s, 0], r["xy"][s, 1], lw=0.8, label=label)
        with np.errstate(all="ignore"):
            shown = r["xy_ref"] + gain * e_n[:, None] * n
        peak = float(np.nanmax(np.abs(e_n))) * 1e6 if e_n.size and np.isfinite(e_n).any() else float("nan")
        mag_ax.plot(shown[s, 0], shown[s, 1], lw=0.8, label=f"{label} (max |eₙ| {peak:.1f} µm)")
    for ax in (path_ax, mag_ax):
        mark_events_xy(ax, runs)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=8)
    path_ax.set_title("Tool path (XY), tracking cycles")
    mag_ax.set_title(f"Reference + error normal to the path ×{gain:g}")
    return fig


def mark_events_xy(ax: Axes, runs: Runs) -> None:
    """Each event's place on the path: the tool position at the record nearest its time."""
    for _, log in runs:
        r = log.records
        events = marked_events(log)
        if not events or len(r) == 0:
            continue
        t = r["t"]
        at = [int(np.nanargmin(np.abs(t - e["t"]))) if np.isfinite(t).any() else 0 for e in events]
        ax.plot(r["xy"][at, 0], r["xy"][at, 1], "x", color="red", ms=9, mew=2, zorder=5, gid=EVENT_GID,
                label="event: " + ", ".join(dict.fromkeys(str(e.get("kind")) for e in events))[:60])


# --- error --------------------------------------------------------------------------------


def lap_rms(log: LogData) -> list[tuple[float, float, float]]:
    """(t_start, t_end, RMS Cartesian error, m) of each full lap: `hil inspect`'s per-lap RMS."""
    r = log.records
    track = analysis.tracking_mask(r)
    t = r["t"][track]
    if t.size == 0 or not np.isfinite(t).all() or (np.diff(t) <= 0).any():
        return []
    lap_s = get_dotted(log.config, "trajectory.period_s", 10.0)
    period = period_of(log)
    if not isinstance(lap_s, int | float) or not lap_s > 0 or (t[-1] - t[0]) / lap_s > MAX_LAPS:
        return []
    ce = analysis.cartesian_error(r[track])
    return [(float(t[a]), float(t[b - 1]) + period, float(analysis.rms(ce[a:b])))
            for a, b in analysis.lap_bounds(t, float(lap_s), period) if b > a]


def fig_error(runs: Runs) -> Figure:
    """‖e‖² (the paper's quadratic error), the Cartesian error with each full lap's RMS drawn
    over its lap, and the per-lap RMS as bars (runs side by side)."""
    fig = Figure(figsize=(10, 8), layout="constrained")
    grid = fig.add_gridspec(3, 1, height_ratios=[1, 1.2, 0.9])
    quad = fig.add_subplot(grid[0])
    cart = fig.add_subplot(grid[1], sharex=quad)
    bars = fig.add_subplot(grid[2])
    width = 0.8 / len(runs)
    n_laps = 0
    for i, (label, log) in enumerate(runs):
        r = log.records[(log.records["flags"] & FLAG_STOPPING) == 0]
        colour = f"C{i}"
        with np.errstate(all="ignore"):
            t, q = envelope(r["t"], np.maximum(analysis.quadratic_error(r), 1e-16))
            tc, c = envelope(r["t"], analysis.cartesian_error(r) * 1e6)
        quad.semilogy(t, q, lw=0.8, color=colour, label=label)
        cart.plot(tc, c, lw=0.7, color=colour, alpha=0.8, label=f"{label}: |xy − xy_ref|")
        laps = lap_rms(log)
        n_laps = max(n_laps, len(laps))
        for k, (a, b, v) in enumerate(laps):
            cart.hlines(v * 1e6, a, b, colors=colour, lw=2.4, gid="lap_rms", zorder=4, path_effects=OUTLINE,
                        label=f"{label}: lap RMS" if k == 0 else None)
            if len(laps) <= 12:
                cart.text((a + b) / 2, v * 1e6, f"{v * 1e6:.2f} µm", ha="center", va="bottom", fontsize=8,
                          color=colour, zorder=5, path_effects=OUTLINE)
        x = np.arange(1, len(laps) + 1) + (i - (len(runs) - 1) / 2) * width
        values = [v * 1e6 for *_, v in laps]
        drawn = bars.bar(x, values, width=width, color=colour, label=label, gid="lap_rms_bars")
        if len(laps) <= 30:
            bars.bar_label(drawn, fmt="%.2f", fontsize=7)
    tracking = [analysis.cartesian_error(log.records[analysis.tracking_mask(log.records)]) * 1e6
                for _, log in runs]
    whole = [(label, float(analysis.rms(ce)) if ce.size else None)
             for (label, _), ce in zip(runs, tracking, strict=True)]
    track = np.concatenate(tracking)
    if not n_laps:
        bars.set_axis_off()
        bars.text(0.5, 0.5, "no full lap: laps start at the first tracking cycle, each trajectory.period_s\n"
                  + "\n".join(f"{label}: RMS over all tracking cycles " +
                              ("n/a (none)" if v is None else f"{v:.2f} µm") for label, v in whole),
                  ha="center", va="center", fontsize=9, transform=bars.transAxes)
    _tracking_ylim(cart, track, np.ones(len(track), dtype=bool))
    decorate_time([quad, cart], runs)
    quad.set_ylabel("‖e‖² [rad²]")
    cart.set_ylabel("Cartesian error [µm]")
    cart.set_xlabel("t [s]")
    quad.set_title("Quadratic tracking error (joint space)")
    cart.set_title("Cartesian error; thick: RMS of each full lap (scaled to the tracking cycles)")
    bars.set_title("RMS Cartesian error per full lap")
    bars.set_xlabel("lap")
    bars.margins(y=0.15)
    bars.set_ylabel("RMS [µm]")
    if 0 < n_laps <= 30:
        bars.set_xticks(range(1, n_laps + 1))
    for ax in (quad, cart, bars) if n_laps else (quad, cart):
        ax.grid(alpha=0.3)
        _outside_legend(ax)
    return fig


# --- weights ------------------------------------------------------------------------------


def weight_nets(log: LogData) -> list[tuple[str, slice]] | None:
    """Per net and joint, (title, slice of the weights vector): DTSMNAC's weights() is
    [θ_F (2 × m), θ_G (2 × m), θ_δ (2 × m_δ)] row by row. None when the config does not
    say how a vector of this length splits (another controller, a foreign log)."""
    n = log.weights["w"].shape[1]
    m = get_dotted(log.config, "controller.dtsmnac.neurons")
    md = get_dotted(log.config, "controller.dtsmnac.neurons_delta")
    counts = all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (m, md))
    if get_dotted(log.config, "controller.kind") != "dtsmnac" or not counts or 4 * m + 2 * md != n:
        return None
    out, at = [], 0
    for net, size in (("F̂", m), ("Ĝ", m), ("δ̂", md)):
        for j in (1, 2):
            out.append((f"{net} net, joint {j} ({size} weights)", slice(at, at + size)))
            at += size
    return out


def fig_weights(log: LogData) -> Figure | None:
    """The NN weights over time, one row per net (F̂, Ĝ, δ̂: the paper's Figs. 9-11), one
    column per joint; None for a log without weights."""
    w = log.weights
    if w is None or len(w) == 0:
        return None
    nets = weight_nets(log)
    if nets is None:
        nets = [(f"weights ({w['w'].shape[1]}; layout unknown)", slice(None))]
    rows = (len(nets) + 1) // 2
    fig, axes = _new(rows, min(2, len(nets)), (12, 2.6 * rows + 0.6), sharex=True)
    flat = axes.ravel()
    for ax, (title, cols) in zip(flat, nets, strict=False):
        t, y = envelope(w["t"], w["w"][:, cols])
        ax.plot(t, y, lw=0.6)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("θ")
        ax.grid(alpha=0.3)
        with np.errstate(all="ignore"):
            still = y.size and bool(np.all(np.nanmax(y, axis=0) == np.nanmin(y, axis=0)))
        if still:
            ax.text(0.5, 0.75, "constant: not adapted in this run", transform=ax.transAxes,
                    ha="center", va="center", fontsize=9, color="0.4")
    decorate_time(list(flat[:len(nets)]), [("run", log)])
    for ax in flat[-2:]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"NN weights — {_title(log)}")
    return fig


# --- timing -------------------------------------------------------------------------------


def _log_hist(ax: Axes, data: np.ndarray, deadline_us: float, title: str, xlabel: str) -> None:
    data = data[np.isfinite(data) & (data > 0)]  # a file without CRCs can carry damaged values
    if data.size:
        lo = max(float(data.min()), 0.1)
        hi = max(float(data.max()), deadline_us * 1.5)
        ax.hist(data, bins=np.geomspace(lo, hi, 120), log=True)
    else:  # nothing to draw: a positive range, so the log axis has something to scale
        ax.set_xlim(0.1, deadline_us * 1.5)
    ax.set_xscale("log")
    ax.axvline(deadline_us, color="red", ls="--", lw=1.0, gid="deadline",
               label=f"deadline T0 = {deadline_us:g} µs")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("cycles")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)


def fig_timing(log: LogData) -> Figure:
    """Compute time and SYNC-to-torque latency against the deadline; under realtime pacing
    also the SYNC-to-SYNC interval minus T0 (lockstep has no clock to miss, so not there)."""
    r = log.records
    period_us = period_of(log) * 1e6
    pacing = get_dotted(log.config, "loop.pacing", "?")
    realtime = pacing == "realtime"
    fig, axes = _new(2, 2, (12, 7.5))
    (comp, lat), (over_t, cyc) = axes
    _log_hist(comp, r["compute_us"].astype(np.float64), period_us,
              "compute per cycle (decode + safety + controller + encode)", "compute [µs]")
    _log_hist(lat, r["latency_us"].astype(np.float64), period_us, "latency: SYNC sent → torque frames sent",
              "latency [µs]")
    t, y = envelope(r["t"], r["compute_us"].astype(np.float64))
    over_t.plot(t, y, lw=0.6)
    over_t.axhline(period_us, color="red", ls="--", lw=1.0, gid="deadline")
    over_t.set_yscale("log")
    over_t.set_title("compute per cycle over time", fontsize=10)
    over_t.set_xlabel("t [s]")
    over_t.set_ylabel("compute [µs]")
    over_t.grid(alpha=0.3)
    decorate_time([over_t], [("run", log)])
    if realtime:
        c = r["cycle_us"].astype(np.float64)
        c = c[(c > 0) & np.isfinite(c)] - period_us
        if c.size:
            cyc.hist(c, bins=200, log=True)
        cyc.axvline(period_us, color="red", ls="--", lw=1.0, gid="deadline", label="+T0: a whole period late")
        cyc.set_title("SYNC-to-SYNC interval − T0 (jitter)", fontsize=10)
        cyc.set_xlabel("cycle − T0 [µs]")
        cyc.set_ylabel("cycles")
        cyc.grid(alpha=0.3)
        cyc.legend(loc="upper right", fontsize=8)
    else:
        cyc.set_axis_off()
        cyc.text(0.5, 0.5, f"{pacing} pacing: no real-time clock, so no SYNC jitter to show;\n"
                 "compute and latency here measure this PC's speed, not real-time behaviour",
                 ha="center", va="center", fontsize=9, transform=cyc.transAxes, wrap=True)
    fig.suptitle(f"Timing — {pacing} pacing, T0 = {period_us:g} µs — {_title(log)}")
    return fig


# --- pick_place moves ---------------------------------------------------------------------

MOVES_FIGURE = "moves.png"
MAX_MOVES_DRAWN = 40
FLOOR_UM = 0.1           # the log axis's floor: a perfect cycle is drawn here


def fig_moves(log: LogData) -> Figure | None:
    """pick_place: per move, the distance to its target against time from the planned arrival,
    the move's tracking error before it, the settle tolerance as a band and each settling
    time marked; None for another path kind or a run without a complete move."""
    d = move_metrics_of(log, period_of(log))
    if not d["moves"]:
        return None
    tol = float(get_dotted(log.config, "trajectory.pick_place.settle_tolerance_m"))
    dwell = float(get_dotted(log.config, "trajectory.pick_place.dwell_s"))
    r = log.records[analysis.tracking_mask(log.records)]
    fig, axes = _new(1, 1, (11, 5))
    ax = axes[0, 0]
    ax.axhspan(FLOOR_UM, tol * 1e6, color="palegreen", alpha=0.5, lw=0,
               label=f"settle tolerance {tol * 1e6:g} µm")
    for i, mv in enumerate(d["moves"][-MAX_MOVES_DRAWN:]):
        colour = f"C{i % 10}"
        inside = (r["t"] >= mv["start_s"]) & (r["t"] < mv["end_s"] + dwell)
        part = r[inside]
        target = np.array(log_target(log, mv))
        to_target = np.hypot(*(part["xy"] - target).T)
        tracking = np.hypot(*(part["xy"] - part["xy_ref"]).T)
        dt = part["t"] - mv["end_s"]
        moving = dt < 0
        ax.plot(dt[moving], np.maximum(tracking[moving] * 1e6, FLOOR_UM), lw=0.7, color=colour, alpha=0.6)
        ax.plot(dt[~moving], np.maximum(to_target[~moving] * 1e6, FLOOR_UM), lw=0.9, color=colour,
                label=f"move {mv['index']} to {mv['to']}")
        if mv["settle_time_s"] is not None:
            ax.axvline(mv["settle_time_s"], color=colour, ls=":", lw=1.0, gid="settle")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("t − planned arrival [s] (before 0: tracking error moving; after: distance to target)")
    ax.set_ylabel("error [µm]")
    ax.set_title(f"pick_place moves — {_title(log)}; dotted: settled")
    ax.grid(alpha=0.3)
    _outside_legend(ax)
    return fig


def log_target(log: LogData, mv: dict) -> tuple[float, float]:
    """The place a move of the log goes to, from its stored config."""
    key = "place_m" if mv["to"] == "place" else "pick_m"
    return tuple(get_dotted(log.config, f"trajectory.pick_place.{key}"))


# --- the commands -------------------------------------------------------------------------


def plot_log(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write the figures of one log into out_dir (created); returns the PNG paths."""
    out = Path(out_dir)
    check_output_dir(out)
    for name in (*FIGURES, MOVES_FIGURE):
        check_output(out / name, path)
    log = read_log(path, frames=False)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    run = [("measured", log)]
    figures = [("torques.png", fig_torques(run)), ("joints.png", fig_joints(log)), ("xy.png", fig_xy(run)),
               ("error.png", fig_error(run)), ("weights.png", fig_weights(log)),
               ("timing.png", fig_timing(log)), (MOVES_FIGURE, fig_moves(log))]
    for name, fig in figures:
        if fig is not None:
            save(fig, out, name, paths)
    return paths
