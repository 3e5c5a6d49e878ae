"""What a tune leaves in DIR beside the sweep's tables: best.yaml (each controller's best
settings, one block of dotted keys each, as a sweep scenario or `--set` takes them),
heldout.csv (the held-out runs, the sweep's columns), summary.md (also printed) and the
figures of hil.tune.plots. Where the objective is the last-lap RMS and runs were shorter
than a lap, summary.md marks the figures that are over the whole run instead, as the
sweep's summary does."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
import yaml

from hil.sweep.report import ERROR, PARTIAL
from hil.sweep.spec import set_text
from hil.sweep.table import write_csv
from hil.tune.objective import run_score, score
from hil.tune.plots import write_plots
from hil.tune.spec import Study, TuneSpec

UM = 1e6
TUNED, DEFAULT = "tuned", "default"  # the held-out runs' `gains`: the best trial's, the config's


def best_settings(study: Study, params: dict[str, float]) -> dict[str, Any]:
    """The controller's settings with its best parameters: the block of best.yaml."""
    by_key = {p.key: p for p in study.space}
    return {**study.sets, **{k: by_key[k].value(v) for k, v in params.items()}}


def _value(metric: str, v: float) -> str:
    return f"{v * UM:.2f}" if metric.endswith("_m") else f"{v:.4g}"


def _unit(metric: str) -> str:
    return "µm" if metric.endswith("_m") else "as in hil inspect"


def _partial(tune: TuneSpec, row: dict[str, Any] | None) -> bool:
    """A finished run whose "last-lap" objective is over the whole run (shorter than a lap)."""
    return (tune.metric == ERROR and row is not None and row.get("exit_code") == 0
            and bool(row.get(PARTIAL)))


def _cell(tune: TuneSpec, row: dict[str, Any] | None) -> str:
    if row is None:
        return "-"
    if row.get("exit_code") != 0:
        return f"{row.get('exit_reason')}"
    mark = " *" if _partial(tune, row) else ""
    return _value(tune.metric, run_score(row, tune.metric, tune.penalty)) + mark


def _partial_note(tune: TuneSpec, train: list[dict[str, Any]], heldout: list[dict[str, Any]]) -> list[str]:
    short_train = sum(_partial(tune, r) for r in train)
    short_held = sum(_partial(tune, r) for r in heldout)
    if not short_train + short_held:
        return []
    return ["", f"\\* {short_train} of the {len(train)} training runs and {short_held} of the {len(heldout)} "
            f"held-out runs were shorter than a lap: their \"last-lap\" `{tune.metric}` is over the whole "
            "run (approach excluded), not over a lap; a longer `loop.duration_s` compares laps."]


def format_summary(tune: TuneSpec, best: dict[str, dict[str, Any]], heldout: list[dict[str, Any]],
                   train: list[dict[str, Any]] | None = None) -> str:
    """The best trials, then the held-out table: tuned (defaults) per scenario and the mean; a
    `*` on a last-lap figure over a run shorter than a lap (`train`: the training runs)."""
    train = train or []
    unit = _unit(tune.metric)
    lines = [f"Tuned: {tune.trials} trials per controller (TPE, seed {tune.seed}, batches of {tune.batch}) "
             f"on {', '.join(tune.train)}; objective: the mean `{tune.metric}` over them, a run that "
             f"fails scoring {_value(tune.metric, tune.penalty)} {unit}.", "",
             f"| controller | best trial | objective {unit} | settings (`--set`) |", "|---|---:|---:|---|"]
    for study in tune.studies:
        b = best[study.name]
        sets = " ".join(f"`{set_text(k, v)}`" for k, v in best_settings(study, b["params"]).items())
        mark = " *" if any(_partial(tune, r) for r in train
                           if r.get("study") == study.name and r.get("trial") == b["trial"]) else ""
        objective = _value(tune.metric, b["objective"]) + mark
        lines.append(f"| {study.name} | {b['trial']} | {objective} | {sets} |")
    names = [s.name for s in tune.studies]
    by = {(r["study"], r["gains"], r["scenario"]): r for r in heldout}
    lines += ["", f"Held-out scenarios, `{tune.metric}` in {unit}: tuned (defaults); a failed run shows "
              "its exit reason.", "", "| scenario | " + " | ".join(names) + " |",
              "|---|" + "---:|" * len(names)]
    for scenario in tune.heldout:
        cells = [f"{_cell(tune, by.get((n, TUNED, scenario)))} "
                 f"({_cell(tune, by.get((n, DEFAULT, scenario)))})" for n in names]
        lines.append(f"| {scenario} | " + " | ".join(cells) + " |")
    means = []
    for n in names:
        pair = []
        for gains in (TUNED, DEFAULT):
            rows = [by[(n, gains, s)] for s in tune.heldout if (n, gains, s) in by]
            pair.append(_value(tune.metric, score(rows, tune.metric, tune.penalty)) if rows else "-")
        means.append(f"**{pair[0]}** ({pair[1]})")
    lines.append("| mean (a failed run: the penalty) | " + " | ".join(means) + " |")
    lines += _partial_note(tune, train, heldout)
    return "\n".join(lines) + "\n"


def write_report(tune: TuneSpec, best: dict[str, dict[str, Any]], heldout: pa.Table, out: Path,
                 train: list[dict[str, Any]] | None = None) -> tuple[str, list[Path]]:
    """best.yaml, heldout.csv, summary.md and the figures of the `train` runs in `out`;
    returns the summary and the files."""
    train = train or []
    blocks = {s.name: {"trial": best[s.name]["trial"], "objective": best[s.name]["objective"],
                       "set": best_settings(s, best[s.name]["params"])} for s in tune.studies}
    header = (f"# hil tune: each controller's best trial of {tune.trials} on {', '.join(tune.train)}\n"
              f"# (objective: the mean {tune.metric}); `set` is what a sweep scenario or --set takes.\n")
    body = yaml.safe_dump(blocks, sort_keys=False, allow_unicode=True, default_flow_style=None)
    (out / "best.yaml").write_text(header + body)
    write_csv(heldout, out / "heldout.csv")
    text = format_summary(tune, best, heldout.to_pylist(), train)
    (out / "summary.md").write_text(text)
    return text, [out / "best.yaml", out / "heldout.csv", out / "summary.md", *write_plots(tune, train, out)]
