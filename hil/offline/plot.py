"""`hil plot`: the paper's kind of figures (Figs. 5-11) from one log, as PNGs.

Control actions (torques), joint positions against their references, the XY path against
the reference, the quadratic error over time, the NN weights (if the controller had any),
and a timing histogram. Long runs are thinned to at most MAX_POINTS per line: a figure
cannot show more, and matplotlib would take seconds per million points.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first
import numpy as np  # noqa: E402

from hil.log.mcapio import LogData, read_log  # noqa: E402
from hil.log.record import FLAG_STOPPING  # noqa: E402
from hil.offline import analysis  # noqa: E402
from hil.offline.outputs import check_output, check_output_dir  # noqa: E402

MAX_POINTS = 20000
FIGURES = ("torques.png", "joints.png", "xy.png", "error.png", "weights.png", "timing.png")


def thin(n: int) -> slice:
    """A stride that keeps at most MAX_POINTS of n samples."""
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def _title(log: LogData) -> str:
    c = log.config
    return f"{c.get('controller', {}).get('kind', '?')} · {c.get('trajectory', {}).get('kind', '?')}" + (
        "" if log.complete else " · INCOMPLETE LOG")


def _save(fig, out_dir: Path, name: str, paths: list[Path]) -> None:
    p = out_dir / name
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)


def plot_torques(log: LogData, out_dir: Path, paths: list[Path]) -> None:
    r = log.records[thin(len(log.records))]
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for j, ax in enumerate(axes):
        ax.plot(r["t"], r["tau_cmd"][:, j], lw=0.8, label="commanded")
        ax.plot(r["t"], r["tau_act"][:, j], lw=0.6, alpha=0.7, label="actual (drive)")
        ax.set_ylabel(f"τ{j + 1} [N·m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"Control actions — {_title(log)}")
    axes[-1].set_xlabel("t [s]")
    _save(fig, out_dir, "torques.png", paths)


def plot_joints(log: LogData, out_dir: Path, paths: list[Path]) -> None:
    r = log.records[thin(len(log.records))]
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for j, ax in enumerate(axes):
        ax.plot(r["t"], r["q_ref"][:, j], "k--", lw=0.8, label="reference")
        ax.plot(r["t"], r["q"][:, j], lw=0.8, label="measured")
        ax.set_ylabel(f"q{j + 1} [rad]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"Joint positions — {_title(log)}")
    axes[-1].set_xlabel("t [s]")
    _save(fig, out_dir, "joints.png", paths)


def _controlled(log: LogData) -> np.ndarray:
    """Control cycles only: in the stop ramp the reference is frozen, its "error" means nothing."""
    r = log.records[(log.records["flags"] & FLAG_STOPPING) == 0]
    return r[thin(len(r))]


def plot_xy(logs: list[tuple[str, LogData]], out_dir: Path, paths: list[Path], name: str = "xy.png") -> None:
    fig, ax = plt.subplots(figsize=(6, 6))
    ref = logs[0][1].records
    ref = ref[thin(len(ref))]
    ax.plot(ref["xy_ref"][:, 0], ref["xy_ref"][:, 1], "k--", lw=1.0, label="reference")
    for label, log in logs:
        r = _controlled(log)
        ax.plot(r["xy"][:, 0], r["xy"][:, 1], lw=0.8, label=label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    ax.set_title("Tool path (XY)")
    _save(fig, out_dir, name, paths)


def plot_error(logs: list[tuple[str, LogData]], out_dir: Path, paths: list[Path],
               name: str = "error.png") -> None:
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    for label, log in logs:
        r = _controlled(log)
        axes[0].semilogy(r["t"], np.maximum(analysis.quadratic_error(r), 1e-16), lw=0.8, label=label)
        axes[1].plot(r["t"], analysis.cartesian_error(r) * 1e3, lw=0.8, label=label)
    axes[0].set_ylabel("‖e‖² [rad²]")
    axes[1].set_ylabel("Cartesian error [mm]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title("Quadratic tracking error")
    _save(fig, out_dir, name, paths)


def plot_weights(log: LogData, out_dir: Path, paths: list[Path]) -> None:
    w = log.weights
    if w is None or len(w) == 0:
        return
    w = w[thin(len(w))]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(w["t"], w["w"], lw=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("weight")
    ax.grid(alpha=0.3)
    ax.set_title(f"NN weights ({w['w'].shape[1]}) — {_title(log)}")
    _save(fig, out_dir, "weights.png", paths)


def plot_timing(log: LogData, out_dir: Path, paths: list[Path]) -> None:
    r = log.records
    period_us = float(log.config.get("loop", {}).get("period_s", 0.001)) * 1e6
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, data, label in (
        (axes[0], r["compute_us"], "compute [µs]"),
        (axes[1], r["cycle_us"][r["cycle_us"] > 0] - period_us, "cycle − T0 [µs]"),
    ):
        data = data[np.isfinite(data)]  # a file without CRCs can carry damaged values
        if len(data):
            ax.hist(data, bins=200, log=True)
        ax.set_xlabel(label)
        ax.set_ylabel("cycles")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"Timing — {log.config.get('loop', {}).get('pacing', '?')} pacing")
    _save(fig, out_dir, "timing.png", paths)


def plot_log(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write the figures of one log into out_dir (created); returns the PNG paths."""
    out = Path(out_dir)
    check_output_dir(out)
    for name in FIGURES:
        check_output(out / name, path)
    log = read_log(path, frames=False)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    plot_torques(log, out, paths)
    plot_joints(log, out, paths)
    plot_xy([("measured", log)], out, paths)
    plot_error([("run", log)], out, paths)
    plot_weights(log, out, paths)
    plot_timing(log, out, paths)
    return paths
