"""The README's results, made by `hil sweep` and `hil tune` from the specs in studies/.

    .venv/bin/python -m bench.robustness              # sweeps + tune (resumed), then README + JSON
    .venv/bin/python -m bench.robustness --check      # then PASS/FAIL per acceptance criterion
    .venv/bin/python -m bench.robustness --render     # README blocks again from bench/robustness.json

It runs `hil sweep` on each of SWEEPS and `hil tune studies/tune.yaml`, the commands a user
types, each into its own folder under --out (both resume: a rerun runs only what is
missing, so a finished study costs nothing), reads their tables, and writes two blocks of
README.md: the robustness table (between the robustness markers) and the headline, DTSMNAC
against the best tuned baseline on the tune's held-out scenarios (between the tune markers).
Nothing else in the file changes; the numbers go to bench/robustness.json, and the README
blocks are a function of that file alone (`render`; tests/test_robustness.py checks the
README against it).
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_cycle import machine  # noqa: E402
from hil.tune.spec import load_tune_spec  # noqa: E402

COMMAND = ".venv/bin/python -m bench.robustness"
BLOCKS = {"robustness": ("<!-- robustness:begin -->", "<!-- robustness:end -->"),
          "headline": ("<!-- tune:begin -->", "<!-- tune:end -->"),
          "pick-place": ("<!-- pick-place:begin -->", "<!-- pick-place:end -->")}
# Each sweep and the column of the table its runs fill (None: the column is controller.kind).
SWEEPS = (("studies/robustness.yaml", None), ("studies/robustness-seeded.yaml", None),
          ("studies/robustness-frozen.yaml", "frozen"))
TUNE = "studies/tune.yaml"
# Payloads picked up and released at moments over a lap, and the pick_place task: every kind at
# its defaults, and the tune's best computed torque (the best tuned baseline) beside them.
PICK_SWEEPS = ("studies/pick-place.yaml", "studies/pick-place-heldout.yaml", "studies/pick-place-task.yaml")
EVENT_LAP = 1   # per_lap index of the lap [12, 22) s that holds a pick-place study's event
TUNED = "computed_torque"
COLUMNS = {"pid": "PID", "pid_ff": "PID + feedforward", "computed_torque": "computed torque",
           "dtsmnac": "DTSMNAC", "frozen": "DTSMNAC, frozen weights"}
PICK_COLUMNS = {**{k: v for k, v in COLUMNS.items() if k != "frozen"}, "tuned": "computed torque, tuned"}
LABELS = {
    "default": "default", "noise-0.5": "encoder noise 0.5 counts", "noise-1": "encoder noise 1 count",
    "noise-2": "encoder noise 2 counts", "drop-0.1": "0.1 % frames dropped", "drop-1": "1 % frames dropped",
    "drop-2": "2 % frames dropped", "glitch-0.1": "0.1 % encoder glitches",
    "glitch-0.5": "0.5 % encoder glitches", "coulomb-2.5": "Coulomb friction × 2.5",
    "sine-0.137": "8 N·m sine on joint 1 at 0.137 Hz (not lap-periodic)",
    "step-j2": "5 N·m step on joint 2 at 15 s", "payload-5": "payload 1 → 5 kg picked up at 12 s",
    "period-2.5": "fast laps: 2.5 s period", "heavy": "heavy: 3 kg payload, viscous × 1.3",
    "eight": "figure-eight path", "sine-0.1": "8 N·m sine on joint 1 at 0.1 Hz (lap-periodic)",
}
LAST_LAP, MAX_ERR, CLAMP = "rms_cartesian_error_last_lap_m", "max_cartesian_error_m", "torque_at_clamp_share"
MOVE_METRICS = ("move_end_of_dwell_error_m.max", "move_peak_error_m.max", "move_settle_time_s.max",
                "move_overshoot_m.max")
KEEP = ("scenario", "seed", "controller.kind", "trajectory.kind", "exit_code", "exit_reason", LAST_LAP,
        MAX_ERR, "per_lap_rms_cartesian_error_m", "torque_at_clamp_share", "iae_cartesian_error_m_s",
        "torque_total_variation_nm_per_s", "control_energy_nm2_s", *MOVE_METRICS)


# ---------------------------------------------------------------------------------------------
# running the studies and reading their tables


def hil(args: list[str]) -> None:
    """One `hil` command through this interpreter, in the repository; its failure stops us."""
    proc = subprocess.run([sys.executable, "-m", "hil.cli", *args], cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"robustness: `hil {' '.join(args)}` exited {proc.returncode}")


def _value(text: str) -> Any:
    """A CSV cell as the sweep wrote it (shortest round-trip floats, empty = null)."""
    if text == "":
        return None
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            return text


def read_csv(path: Path) -> list[dict[str, Any]]:
    with path.open(newline="") as f:
        return [{k: _value(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _kept(row: dict[str, Any]) -> dict[str, Any]:
    """The columns the README and --check use (lists of per-joint/per-lap values re-joined)."""
    out = {k: row.get(k) for k in KEEP if k in row}
    for name in KEEP:
        items = [row[k] for k in sorted((k for k in row if k.startswith(name + "[")),
                                        key=lambda k: int(k[len(name) + 1:-1])) if row[k] is not None]
        if items:
            out[name] = items
    return out


def sweep_runs(out: Path, workers: int) -> list[dict[str, Any]]:
    """Every sweep run (resuming), as {column, scenario, seed, ...kept metrics}."""
    runs = []
    for spec, column in SWEEPS:
        folder = out / Path(spec).stem
        hil(["sweep", spec, "--out", str(folder), "--workers", str(workers)])
        for row in read_csv(folder / "results.csv"):
            runs.append({"column": column or row["controller.kind"], **_kept(row)})
    return runs


def tuned_spec(spec: str, folder: Path, tuned_sets: dict[str, Any]) -> Path:
    """`spec` for the tuned baseline alone: its grid's controller.kind is TUNED, its base carries
    the tune's best settings (a spec of the sweep's own folder, so no study is copied by hand)."""
    data = yaml.safe_load((ROOT / spec).read_text())
    data["grid"]["controller.kind"] = [TUNED]
    data["base"] = {**data.get("base", {}), **{k: v for k, v in tuned_sets.items() if k != "controller.kind"}}
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "spec.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def pick_runs(out: Path, workers: int, tuned_sets: dict[str, Any]) -> list[dict[str, Any]]:
    """Every run of PICK_SWEEPS (resuming) at the defaults, and of the tuned baseline."""
    runs = []
    for spec in PICK_SWEEPS:
        for column, path in ((None, ROOT / spec), ("tuned", None)):
            folder = out / (Path(spec).stem + ("-tuned" if column else ""))
            hil(["sweep", str(path or tuned_spec(spec, folder, tuned_sets)), "--out", str(folder),
                 "--workers", str(workers)])
            runs += [{"column": column or row["controller.kind"], **_kept(row)}
                     for row in read_csv(folder / "results.csv")]
    return runs


def tune_results(out: Path, workers: int) -> dict[str, Any]:
    """`hil tune` (resuming), then its best settings and held-out runs."""
    folder = out / Path(TUNE).stem
    hil(["tune", TUNE, "--out", str(folder), "--workers", str(workers)])
    best = yaml.safe_load((folder / "best.yaml").read_text())
    heldout = [{k: row[k] for k in ("study", "gains", "scenario")} | _kept(row)
               for row in read_csv(folder / "heldout.csv")]
    spec = load_tune_spec(ROOT / TUNE)
    return {"spec": TUNE, "trials": spec.trials, "train": list(spec.train),
            "penalty_m": spec.penalty, "best": best, "heldout": heldout,
            "summary": (folder / "summary.md").read_text()}


# ---------------------------------------------------------------------------------------------
# the README blocks, from the JSON alone


def um(x: float | None, nd: int = 2) -> str:
    return "n/a" if x is None else f"{x * 1e6:.{nd}f}"


def _worst(runs: list[dict[str, Any]], key: str) -> float | None:
    vals = [max(v) if isinstance(v, list) else v for v in (r.get(key) for r in runs)]
    return None if not vals or None in vals else max(vals)


def _cell(runs: list[dict[str, Any]]) -> str:
    if not runs:
        return "-"
    text = f"{um(_worst(runs, LAST_LAP))} / {um(_worst(runs, MAX_ERR), 1)}"
    trips = sorted({f"{r['exit_reason']}" + (f" (seed {r['seed']})" if r.get("seed") is not None else "")
                    for r in runs if r["exit_code"] != 0})
    clamp = _worst(runs, CLAMP)
    if clamp:
        text += f", {clamp * 100:.2f} % at clamp"
    return text + (f", {', '.join(trips)}" if trips else "")


def scenario_sets(scenario: str) -> str:
    """The scenario's settings as `--set`s, read from the spec that holds it."""
    from hil.sweep.spec import set_text

    for spec, _ in SWEEPS:
        scenarios = yaml.safe_load((ROOT / spec).read_text())["scenarios"]
        if scenario in scenarios:
            return ", ".join(f"`{set_text(k, v)}`" for k, v in scenarios[scenario].items())
    return ""


def robustness_block(data: dict[str, Any]) -> str:
    runs = data["runs"]
    scenarios = list(dict.fromkeys(r["scenario"] for r in runs))
    columns = [c for c in COLUMNS if any(r["column"] == c for r in runs)]
    lines = [data["header"], "", "| scenario (`--set`) | " + " | ".join(COLUMNS[c] for c in columns) + " |",
             "|---|" + "---:|" * len(columns)]
    for scenario in scenarios:
        seeded = any(r["scenario"] == scenario and r["column"] != "frozen" and r.get("seed") is not None
                     for r in runs)
        sets = data["sets"].get(scenario, "")
        label = LABELS.get(scenario, scenario) + (f": {sets}" if sets else "") + (" †" if seeded else "")
        cells = [_cell([r for r in runs if r["scenario"] == scenario and r["column"] == c]) for c in columns]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "Each cell: the Cartesian tracking error of the last full lap [12, 22) s (RMS) / of the "
              "whole run after the approach (max), µm, of a 22 s lockstep run; then the share of tracking "
              "cycles with the torque at `safety.torque_limit_nm` if any, and the trip of a run that "
              "did not finish. Every controller at its defaults; frozen weights: "
              "`controller.dtsmnac.adapt=false`. † run with `faults.seed` = 1, 2, 3 (the encoder noise "
              "draws from it too): the worst over the seeds. Every run's numbers: `bench/robustness.json`."]
    return "\n".join(lines)


def _heldout_mean(tune: dict[str, Any], study: str, gains: str) -> float:
    rows = [r for r in tune["heldout"] if r["study"] == study and r["gains"] == gains]
    vals = [r[LAST_LAP] if r["exit_code"] == 0 and r.get(LAST_LAP) is not None else tune["penalty_m"]
            for r in rows]
    return math.fsum(vals) / len(vals)


def headline_block(data: dict[str, Any]) -> str:
    tune = data["tune"]
    studies = list(tune["best"])
    kind = {s: tune["best"][s]["set"].get("controller.kind", s) for s in studies}
    ours = next(s for s in studies if kind[s] == "dtsmnac")
    baselines = [s for s in studies if kind[s] != "dtsmnac"]
    best = min(baselines, key=lambda s: _heldout_mean(tune, s, "tuned"))
    a, b = _heldout_mean(tune, ours, "tuned"), _heldout_mean(tune, best, "tuned")
    by = {(r["study"], r["scenario"]): r for r in tune["heldout"] if r["gains"] == "tuned"}
    scenarios = list(dict.fromkeys(r["scenario"] for r in tune["heldout"]))
    wins = sum(1 for s in scenarios if by[(ours, s)]["exit_code"] == 0 and (
        by[(best, s)]["exit_code"] != 0 or by[(ours, s)][LAST_LAP] < by[(best, s)][LAST_LAP]))
    verdict = (f"tuned DTSMNAC's mean last-lap error is the best tuned baseline's ({best}) / {b / a:.2f}"
               if a <= b else f"the best tuned baseline ({best}) beats tuned DTSMNAC: its mean last-lap "
               f"error is DTSMNAC's / {a / b:.2f}")
    lines = [f"**Headline.** On {len(scenarios)} held-out scenarios no trial ever ran, after "
             f"{tune['trials']} trials of Optuna each on {', '.join(tune['train'])}, {verdict} "
             f"({um(a)} against {um(b)} µm); "
             f"DTSMNAC is better on {wins} of the {len(scenarios)} scenarios.", "",
             "Made by (`" + COMMAND + "` runs it, resuming):", "",
             f"    .venv/bin/hil tune {tune['spec']} --out DIR      # DIR/best.yaml, heldout.csv, summary.md",
             "", tune["summary"].rstrip("\n")]
    return "\n".join(lines)


def event_lap(r: dict[str, Any]) -> float | None:
    """The RMS of the lap that holds the event (null when the run ended before it)."""
    laps = r.get("per_lap_rms_cartesian_error_m") or []
    return laps[EVENT_LAP] if len(laps) > EVENT_LAP else None


def _pick_cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "-"
    if r["exit_code"] != 0:
        return str(r["exit_reason"])
    if r.get(MOVE_METRICS[0]) is not None:   # a pick_place lap: end of dwell / peak, settling
        settle = r.get(MOVE_METRICS[2])
        return (f"{um(r[MOVE_METRICS[0]])} / {um(r[MOVE_METRICS[1]], 1)}, "
                + ("n/a" if settle is None else f"{settle * 1e3:.0f} ms"))
    return f"{um(event_lap(r))} / {um(r.get(LAST_LAP))}"


def pick_rows(runs: list[dict[str, Any]]) -> dict[tuple[str, str], dict[str, dict[str, Any]]]:
    """(scenario, path) -> column -> run, in the specs' order."""
    rows: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for r in runs:
        rows.setdefault((r["scenario"], r.get("trajectory.kind") or "pick_place"), {})[r["column"]] = r
    return rows


def pick_block(data: dict[str, Any]) -> str:
    runs = data["pick_runs"]
    rows = pick_rows(runs)
    columns = [c for c in PICK_COLUMNS if any(r["column"] == c for r in runs)]
    head = ["| scenario | path | " + " | ".join(PICK_COLUMNS[c] for c in columns) + " |",
            "|---|---|" + "---:|" * len(columns)]
    events = [("| " + f"{s} | {p} | " + " | ".join(_pick_cell(by.get(c)) for c in columns) + " |")
              for (s, p), by in rows.items() if p != "pick_place"]
    task = [("| " + f"{s} | {p} | " + " | ".join(_pick_cell(by.get(c)) for c in columns) + " |")
            for (s, p), by in rows.items() if p == "pick_place"]
    verdicts = [f"- {status}: {name}" + (f" ({len(failed)} not: {'; '.join(failed)})" if failed else "")
                for name, status, failed in check_pick(runs)]
    tuned = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in data["tuned_sets"].items())
    return "\n".join([
        data["pick_header"], "", *verdicts, "", *head, *events, "",
        "Each cell: the RMS Cartesian error of the lap that holds the event [12, 22) s / of the lap "
        "after it [22, 32) s, µm (a 32 s lockstep run), or the trip of a run that did not finish. "
        "The criteria above judge the lap after the event; the event lap, beside them:", "",
        *[f"- {line}" for line in event_lap_lines(runs)], "", *head, *task, "",
        "pick_place (32 s): the largest end-of-dwell error / peak error during a move, µm, and the "
        "longest settling time to `trajectory.pick_place.settle_tolerance_m`. Every controller at its "
        f"defaults but the last column: the tune's best computed torque (`{tuned}`)."])


def replace_block(text: str, name: str, block: str) -> str:
    """`text` with what is between the markers of block `name` replaced; the rest unchanged."""
    begin, end = BLOCKS[name]
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise ValueError(f"expected one {begin} … {end} pair")
    a, b = text.index(begin) + len(begin), text.index(end)
    return text[:a] + "\n" + block.strip("\n") + "\n" + text[b:]


def render(text: str, data: dict[str, Any]) -> str:
    """README text with the blocks the JSON `data` has made from it (a block it lacks is kept)."""
    if data.get("runs"):
        text = replace_block(text, "robustness", robustness_block(data))
    if data.get("pick_runs"):
        text = replace_block(text, "pick-place", pick_block(data))
    return replace_block(text, "headline", headline_block(data)) if data.get("tune") else text


# ---------------------------------------------------------------------------------------------
# acceptance criteria (--check), on the runs of the robustness table

CLAMP_SHARE_MAX = 0.01
NOISE_DROP_LIMITS_M = {"noise-0.5": 50e-6, "noise-1": 50e-6, "drop-0.1": 50e-6, "drop-1": 50e-6,
                       "noise-2": 100e-6, "drop-2": 100e-6}
DEFAULT_LIMIT_M = 4.0e-6
ADAPT_OVER_FROZEN_MAX = 1.05
Cases = list[tuple[str, bool]]


def _by(runs: list[dict[str, Any]]) -> dict[tuple[str, Any], dict[str, dict[str, Any]]]:
    out: dict[tuple[str, Any], dict[str, dict[str, Any]]] = {}
    for r in runs:
        out.setdefault((r["scenario"], r.get("seed")), {})[r["column"]] = r
    return out


def _where(r: dict[str, Any]) -> str:
    return r["scenario"] + ("" if r.get("seed") is None else f" seed {r['seed']}")


def _done_unclamped(runs: list[dict[str, Any]]) -> Cases:
    return [(f"{_where(r)} {r['column']}: {r['exit_reason']}, at clamp {_worst([r], CLAMP)}",
             r["exit_code"] == 0 and (_worst([r], CLAMP) or 0.0) < CLAMP_SHARE_MAX)
            for r in runs if r["column"] in ("pid", "dtsmnac", "frozen")]


def _ratio(runs: list[dict[str, Any]], a: str, b: str, factor: float) -> Cases:
    """a's last lap against factor × b's, per scenario and seed (frozen's unseeded rows: seed 1)."""
    cases = []
    for (scenario, seed), by in _by(runs).items():
        # frozen weights run every row at seeds 1-3; a row without a random fault pairs with seed 1
        other = by.get(b) or (_by(runs).get((scenario, 1), {}).get(b) if seed is None else None)
        if a in by and other is not None:
            x, y = by[a].get(LAST_LAP), other.get(LAST_LAP)
            where = scenario + ("" if seed is None else f" seed {seed}")
            cases.append((f"{where}: {a} {um(x)} µm, {b} {um(y)} µm",
                          x is not None and y is not None and x <= factor * y))
    return cases


def _limits(runs: list[dict[str, Any]], limits: dict[str, float]) -> Cases:
    return [(f"{_where(r)}: {um(r.get(LAST_LAP))} µm (≤ {limits[r['scenario']] * 1e6:g})",
             r.get(LAST_LAP) is not None and r[LAST_LAP] <= limits[r["scenario"]])
            for r in runs if r["column"] == "dtsmnac" and r["scenario"] in limits]


CRITERIA: tuple[tuple[str, Callable[[list[dict[str, Any]]], Cases]], ...] = (
    (f"PID and DTSMNAC runs exit done, the torque at the clamp on < {CLAMP_SHARE_MAX * 100:g} % of cycles",
     _done_unclamped),
    ("DTSMNAC's last-lap RMS ≤ PID's on every row", lambda rs: _ratio(rs, "dtsmnac", "pid", 1.0)),
    ("DTSMNAC's last-lap RMS ≤ 50 µm at noise ≤ 1 count and drops ≤ 1 %, ≤ 100 µm at 2 counts and 2 %",
     lambda rs: _limits(rs, NOISE_DROP_LIMITS_M)),
    (f"DTSMNAC's last-lap RMS on the clean default ≤ {DEFAULT_LIMIT_M * 1e6:g} µm",
     lambda rs: _limits(rs, {"default": DEFAULT_LIMIT_M})),
    (f"DTSMNAC (adaptive) no more than {(ADAPT_OVER_FROZEN_MAX - 1) * 100:g} % worse than frozen weights",
     lambda rs: _ratio(rs, "dtsmnac", "frozen", ADAPT_OVER_FROZEN_MAX)),
)


PICK_LIMITS_M = {"ellipse": 30e-6, "eight": 50e-6}
TUNED_SHARE = 0.9


def _pick_events(runs: list[dict[str, Any]]) -> list[dict[str, dict[str, Any]]]:
    return [by for (_, path), by in pick_rows(runs).items() if path != "pick_place" and "dtsmnac" in by]


def _last_lap(r: dict[str, Any]) -> float | None:
    return r.get(LAST_LAP)


def _no_worse(runs: list[dict[str, Any]], other: str,
              metric: Callable[[dict[str, Any]], float | None] = _last_lap) -> Cases:
    """DTSMNAC against `other` per event on `metric` (a trip or a missing figure of `other` is
    DTSMNAC's; events where DTSMNAC finished without the figure are left out)."""
    cases = []
    for by in _pick_events(runs):
        a, b = by["dtsmnac"], by.get(other)
        if b is None or (a["exit_code"] == 0 and metric(a) is None):
            continue
        ok = a["exit_code"] == 0 and (b["exit_code"] != 0 or metric(b) is None or metric(a) <= metric(b))
        cases.append((f"{a['scenario']} {a['trajectory.kind']}: {_pick_cell(a)} against {_pick_cell(b)}", ok))
    return cases


def event_lap_lines(runs: list[dict[str, Any]]) -> list[str]:
    """How often DTSMNAC's event lap is at or below each other kind's (informative, no criterion)."""
    lines = []
    for other in ("pid_ff", "computed_torque", "tuned"):
        cases = _no_worse(runs, other, event_lap)
        if cases:
            held = sum(ok for _, ok in cases)
            lines.append(f"DTSMNAC's event lap at or below {PICK_COLUMNS[other]}'s: {held} of {len(cases)}")
    return lines


def _share(cases: Cases, share: float) -> Cases:
    """One case: at least `share` of `cases` hold."""
    held = sum(ok for _, ok in cases)
    return [(f"{held} of {len(cases)}", held >= share * len(cases))] if cases else []


PICK_CRITERIA: tuple[tuple[str, Callable[[list[dict[str, Any]]], Cases]], ...] = (
    ("every DTSMNAC run exits done", lambda rs: [(f"{r['scenario']} {r.get('trajectory.kind')}: "
                                                  f"{r['exit_reason']}", r["exit_code"] == 0)
                                                 for r in rs if r["column"] == "dtsmnac"]),
    ("DTSMNAC's lap after the event ≤ 30 µm on the ellipse, ≤ 50 µm on the eight",
     lambda rs: [(f"{by['dtsmnac']['scenario']} {path}: {_pick_cell(by['dtsmnac'])}",
                  by["dtsmnac"]["exit_code"] == 0 and by["dtsmnac"][LAST_LAP] <= PICK_LIMITS_M[path])
                 for (_, path), by in pick_rows(rs).items() if path in PICK_LIMITS_M and "dtsmnac" in by]),
    ("DTSMNAC at or below PID + feedforward on every event", lambda rs: _no_worse(rs, "pid_ff")),
    (f"DTSMNAC at or below the tuned computed torque on ≥ {TUNED_SHARE * 100:g} % of the events",
     lambda rs: _share(_no_worse(rs, "tuned"), TUNED_SHARE)),
)


def check_pick(runs: list[dict[str, Any]]) -> list[tuple[str, str, list[str]]]:
    return _verdicts(PICK_CRITERIA, runs)


def check(runs: list[dict[str, Any]]) -> list[tuple[str, str, list[str]]]:
    """(criterion, PASS | FAIL | SKIP, the failing cases) per criterion."""
    return _verdicts(CRITERIA, runs)


def _verdicts(criteria: tuple[tuple[str, Callable[[list[dict[str, Any]]], Cases]], ...],
              runs: list[dict[str, Any]]) -> list[tuple[str, str, list[str]]]:
    out = []
    for name, cases_of in criteria:
        cases = cases_of(runs)
        failed = [what for what, ok in cases if not ok]
        out.append((name, "SKIP" if not cases else ("FAIL" if failed else "PASS"), failed))
    return out


# ---------------------------------------------------------------------------------------------


def pick_data(out: Path, workers: int, tune: dict[str, Any]) -> dict[str, Any]:
    """The pick-and-place block's runs and header (the tuned baseline from the tune's best)."""
    tuned_sets = tune["best"][TUNED]["set"]
    started = dt.datetime.now().astimezone()
    runs = pick_runs(out, workers, tuned_sets)
    header = (f"Written by `{COMMAND}` (`hil sweep` on {', '.join(f'`{s}`' for s in PICK_SWEEPS)}) on "
              f"{started:%Y-%m-%d} at commit {machine()['git']}; {len(runs)} runs.")
    return {"pick_runs": runs, "pick_header": header, "tuned_sets": tuned_sets}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "build" / "studies"), help="the studies' folders (resumable)")
    ap.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--json", default=str(ROOT / "bench" / "robustness.json"))
    ap.add_argument("--no-tune", action="store_true",
                    help="run no tune: its headline and best settings as --json has them")
    ap.add_argument("--no-sweep", action="store_true", help="the headline only")
    ap.add_argument("--pick-only", action="store_true",
                    help="the pick-and-place block only (the other blocks as the JSON has them)")
    ap.add_argument("--render", action="store_true", help="only rewrite the README from --json")
    ap.add_argument("--check", action="store_true", help="then print PASS/FAIL per acceptance criterion")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be at least 1")
    readme, json_path = Path(args.readme), Path(args.json)
    text = readme.read_text()
    try:
        for name in BLOCKS:  # no markers: fail now, not after the runs
            replace_block(text, name, "")
    except ValueError as err:
        ap.error(f"--readme {readme}: {err}")
    if args.render:
        data = json.loads(json_path.read_text())
    elif args.pick_only:
        data = json.loads(json_path.read_text())
        data.update(pick_data(Path(args.out), args.workers, data["tune"]))
        json_path.write_text(json.dumps(data, indent=1) + "\n")
    else:
        started = dt.datetime.now().astimezone()
        t0 = time.perf_counter()
        runs = [] if args.no_sweep else sweep_runs(Path(args.out), args.workers)
        kept = json.loads(json_path.read_text()).get("tune") if json_path.is_file() else None
        tune = kept if args.no_tune else tune_results(Path(args.out), args.workers)
        wall = time.perf_counter() - t0
        info = machine()
        header = (f"Written by `{COMMAND}` (`hil sweep` on {', '.join(f'`{s}`' for s, _ in SWEEPS)}) on "
                  f"{started:%Y-%m-%d} at commit {info['git']}; {len(runs)} runs.")
        data = {"command": COMMAND, "started": started.isoformat(timespec="seconds"), "wall_s": wall,
                "machine": info, "header": header, "runs": runs,
                "sets": {r["scenario"]: scenario_sets(r["scenario"]) for r in runs}, "tune": tune}
        if not args.no_sweep and tune is not None:
            data.update(pick_data(Path(args.out), args.workers, tune))
        json_path.write_text(json.dumps(data, indent=1) + "\n")
    readme.write_text(render(text, data))
    print(f"wrote {readme} from {json_path}")
    if not args.check:
        return 0
    verdicts = check(data["runs"]) + (check_pick(data["pick_runs"]) if data.get("pick_runs") else [])
    for name, status, failed in verdicts:
        print(f"{status}  {name}")
        for what in failed:
            print(f"        {what}")
    return 1 if any(status == "FAIL" for _, status, _ in verdicts) else 0


if __name__ == "__main__":
    sys.exit(main())
