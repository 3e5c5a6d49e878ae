"""What a tune leaves in DIR beside the sweep's tables: best.yaml (each controller's best
settings, one block of dotted keys each, as a sweep scenario or `--set` takes them),
heldout.csv (the held-out runs, the sweep's columns) and summary.md (also printed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
import yaml

from hil.sweep.spec import set_text
from hil.sweep.table import write_csv
from hil.tune.objective import run_score, score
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


def _cell(tune: TuneSpec, row: dict[str, Any] | None) -> str:
    if row is None:
        return "-"
    if row.get("exit_code") != 0:
        return f"{row.get('exit_reason')}"
    return _value(tune.metric, run_score(row, tune.metric, tune.penalty))


def format_summary(tune: TuneSpec, best: dict[str, dict[str, Any]], heldout: list[dict[str, Any]]) -> str:
    """The best trials, then the held-out table: tuned (defaults) per scenario and the mean."""
    unit = _unit(tune.metric)
    lines = [f"Tuned: {tune.trials} trials per controller (TPE, seed {tune.seed}, batches of {tune.batch}) "
             f"on {', '.join(tune.train)}; objective: the mean `{tune.metric}` over them, a run that "
             f"fails scoring {_value(tune.metric, tune.penalty)} {unit}.", "",
             f"| controller | best trial | objective {unit} | settings (`--set`) |", "|---|---:|---:|---|"]
    for study in tune.studies:
        b = best[study.name]
        sets = " ".join(f"`{set_text(k, v)}`" for k, v in best_settings(study, b["params"]).items())
        lines.append(f"| {study.name} | {b['trial']} | {_value(tune.metric, b['objective'])} | {sets} |")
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
    return "\n".join(lines) + "\n"


def write_report(tune: TuneSpec, best: dict[str, dict[str, Any]], heldout: pa.Table,
                 out: Path) -> tuple[str, list[Path]]:
    """best.yaml, heldout.csv and summary.md in `out`; returns the summary and the files."""
    blocks = {s.name: {"trial": best[s.name]["trial"], "objective": best[s.name]["objective"],
                       "set": best_settings(s, best[s.name]["params"])} for s in tune.studies}
    header = (f"# hil tune: each controller's best trial of {tune.trials} on {', '.join(tune.train)}\n"
              f"# (objective: the mean {tune.metric}); `set` is what a sweep scenario or --set takes.\n")
    body = yaml.safe_dump(blocks, sort_keys=False, allow_unicode=True, default_flow_style=None)
    (out / "best.yaml").write_text(header + body)
    write_csv(heldout, out / "heldout.csv")
    text = format_summary(tune, best, heldout.to_pylist())
    (out / "summary.md").write_text(text)
    return text, [out / "best.yaml", out / "heldout.csv", out / "summary.md"]
