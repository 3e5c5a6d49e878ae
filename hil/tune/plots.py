"""The tune's figures, beside its summary: history.png (each controller's objective per trial
and its best so far) and params_<controller>.png (the objective against each searched key,
one panel a key, the best trial starred). A controller is drawn in its kind's colour
(hil.sweep.style), as in the sweep's figures."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from hil.sweep.style import colours, plain_log_ticks
from hil.tune.objective import score
from hil.tune.spec import Study, TuneSpec

UM = 1e6


def trials_of(tune: TuneSpec, train: list[dict[str, Any]]) -> dict[str, list[tuple[int, float, dict]]]:
    """Per controller, its trials told so far in order: (number, objective, the trial's row
    labels), the objective as the search was told it (the mean over the training runs)."""
    runs: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for row in train:
        runs[(row["study"], int(row["trial"]))].append(row)
    out: dict[str, list[tuple[int, float, dict]]] = {}
    for study in tune.studies:
        told = [runs[(study.name, n)] for n in sorted(n for s, n in runs if s == study.name)]
        out[study.name] = [(int(r[0]["trial"]), score(r, tune.metric, tune.penalty), r[0])
                           for r in told if len(r) == len(tune.train)]
    return out


def _scale(tune: TuneSpec) -> tuple[float, str]:
    return (UM, "µm") if tune.metric.endswith("_m") else (1.0, "")


def _colours(tune: TuneSpec) -> dict[str, str]:
    """Each controller's colour: its kind's, or, where two share a kind, one per name."""
    kinds = [str(s.sets.get("controller.kind", s.name)) for s in tune.studies]
    keys = kinds if len(set(kinds)) == len(kinds) else [s.name for s in tune.studies]
    by = colours(keys)
    return {s.name: by[key] for s, key in zip(tune.studies, keys, strict=True)}


def _save(fig: Figure, path: Path) -> Figure:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig


def plot_history(tune: TuneSpec, trials: dict[str, list[tuple[int, float, dict]]], path: Path) -> Figure:
    """Each controller's objective per trial (dots) and the best so far (a step line)."""
    k, unit = _scale(tune)
    colour = _colours(tune)
    fig = Figure(figsize=(7.0, 4.5))
    ax = fig.subplots()
    for name, told in trials.items():
        if not told:
            continue
        n = np.array([t[0] for t in told])
        y = np.array([t[1] for t in told]) * k
        ax.plot(n, y, "o", color=colour[name], alpha=0.6, gid=f"trials:{name}")
        ax.step(n, np.minimum.accumulate(y), where="post", color=colour[name], label=f"{name}: best so far",
                gid=f"best:{name}")
    ax.set_yscale("log")
    plain_log_ticks(ax.yaxis)
    ax.set_xlabel("trial")
    ax.set_ylabel(f"objective: mean {tune.metric} {unit}".rstrip())
    ax.set_title("optimisation history (dots: each trial)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def plot_params(tune: TuneSpec, study: Study, told: list[tuple[int, float, dict]], path: Path) -> Figure:
    """The objective against each searched key of one controller, one panel a key."""
    k, unit = _scale(tune)
    colour = _colours(tune)[study.name]
    fig = Figure(figsize=(4.0 * len(study.space), 4.0))
    axes = fig.subplots(1, len(study.space), squeeze=False)[0]
    y = np.array([t[1] for t in told]) * k
    best = int(np.argmin(y)) if y.size else None
    for ax, p in zip(axes, study.space, strict=True):
        x = np.array([float(t[2][p.key]) for t in told])
        ax.scatter(x, y, color=colour, alpha=0.7, gid=f"scatter:{p.key}")
        if best is not None:
            ax.plot([x[best]], [y[best]], "*", color="black", markersize=12,
                    label=f"best (trial {told[best][0]})")
            ax.legend(fontsize=8)
        ax.set_yscale("log")
        if p.log:
            ax.set_xscale("log")
            ax.set_xlim(p.low, p.high)
            plain_log_ticks(ax.xaxis)
        plain_log_ticks(ax.yaxis)
        ax.set_xlabel(p.key)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel(f"objective {unit}".rstrip())
    fig.suptitle(f"{study.name}: objective against its parameters ({len(told)} trials)")
    return _save(fig, path)


def write_plots(tune: TuneSpec, train: list[dict[str, Any]], out: Path) -> list[Path]:
    """history.png and params_<controller>.png in `out`; the files written."""
    trials = trials_of(tune, train)
    if not any(trials.values()):
        return []
    paths = [out / "history.png"]
    plot_history(tune, trials, paths[0])
    for study in tune.studies:
        if trials[study.name]:
            paths.append(out / f"params_{study.name}.png")
            plot_params(tune, study, trials[study.name], paths[-1])
    return paths
