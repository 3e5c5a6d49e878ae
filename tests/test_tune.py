"""`hil tune` (hil/tune/): a tiny real tune is the same bit for bit on 1 and 2 workers and after a
kill and resume; every controller gets the same budget; a bad spec is one line and exit 2."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.sweep.spec import SpecError
from hil.sweep.table import outcome_columns
from hil.tune.objective import score
from hil.tune.spec import parse

ROOT = Path(__file__).resolve().parent.parent
TINY = {
    "base": {"loop.duration_s": 2.5},
    "trials": 3,
    "batch": 2,
    "train": {"nominal": {}, "noisy": {"plant.encoder_noise_counts": 1, "faults.seed": 1}},
    "heldout": {"eight": {"trajectory.kind": "eight"}},
    "controllers": {
        "pid": {"set": {"controller.kind": "pid"},
                "space": {"controller.pid.bandwidth_hz": {"low": 3, "high": 30, "log": True}},
                "start": {"controller.pid.bandwidth_hz": 8.98}},
        "dtsmnac": {"set": {"controller.kind": "dtsmnac"},
                    "space": {"controller.dtsmnac.lambda": {"low": 10, "high": 160, "log": True},
                              "controller.dtsmnac.reaching_memory": {"low": 0, "high": 0.95}}},
    },
}
LAST = "rms_cartesian_error_last_lap_m"
RUNS = 2 * 3 * 2 + 2 * 2 * 1  # controllers × trials × train + controllers × (tuned, default) × held out


def hil_tune(spec: Path, out: Path, *extra: str, **kw):
    args = [sys.executable, "-m", "hil.cli", "tune", str(spec), "--out", str(out), "--no-progress", *extra]
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, **kw)


def table(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    keep = outcome_columns(list(rows[0]))
    return [{k: row[k] for k in keep} for row in rows]


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def one_worker(spec, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tune") / "one"
    proc = hil_tune(spec, out, "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    assert f"{RUNS} runs: 0 done before, {RUNS} run now" in proc.stderr
    assert "were shorter than a lap" in proc.stdout  # the CLI prints summary.md, the note with it
    return out


def test_two_workers_and_a_killed_then_resumed_tune_give_the_same_results(spec, one_worker, tmp_path):
    out = tmp_path / "two"
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "tune", str(spec), "--out", str(out),
                             "--no-progress", "--workers", "2"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    journal = out / "runs.jsonl"
    while proc.poll() is None and (not journal.exists() or journal.read_text().count("\n") < 5):
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # the tune and its workers, no goodbye
    proc.wait()
    done = journal.read_text().count("\n")
    assert 5 <= done < RUNS
    again = hil_tune(spec, out, "--workers", "2")
    assert again.returncode == 0, again.stderr
    assert f"{RUNS} runs: {done} done before, {RUNS - done} run now" in again.stderr
    assert journal.read_text().count("\n") == RUNS  # nothing run twice
    assert (out / "best.yaml").read_bytes() == (one_worker / "best.yaml").read_bytes()
    assert (out / "summary.md").read_bytes() == (one_worker / "summary.md").read_bytes()
    assert table(out / "heldout.csv") == table(one_worker / "heldout.csv")
    assert table(out / "results.csv") == table(one_worker / "results.csv")


def test_every_controller_gets_the_same_budget_and_the_best_is_the_lowest_score(one_worker):
    rows = table(one_worker / "results.csv")
    train = [r for r in rows if r["phase"] == "train"]
    best = yaml.safe_load((one_worker / "best.yaml").read_text())
    assert list(best) == ["pid", "dtsmnac"]
    for study in best:
        mine = [r for r in train if r["study"] == study]
        assert sorted({int(r["trial"]) for r in mine}) == [0, 1, 2]
        assert sorted(r["scenario"] for r in mine) == ["noisy"] * 3 + ["nominal"] * 3
        scores = {t: score([{"exit_code": int(r["exit_code"]), LAST: float(r[LAST] or "nan")}
                            for r in mine if int(r["trial"]) == t], LAST, 1e-3) for t in range(3)}
        assert best[study]["objective"] == min(scores.values())
        assert scores[best[study]["trial"]] == best[study]["objective"]
    pid_start = [r for r in train if r["study"] == "pid" and r["trial"] == "0"]
    assert {r["controller.pid.bandwidth_hz"] for r in pid_start} == {"8.98"}  # the spec's start is trial 0
    held = table(one_worker / "heldout.csv")
    assert [(r["study"], r["gains"], r["scenario"]) for r in held] == [
        ("pid", "tuned", "eight"), ("pid", "default", "eight"),
        ("dtsmnac", "tuned", "eight"), ("dtsmnac", "default", "eight")]
    tuned = next(r for r in held if r["study"] == "pid" and r["gains"] == "tuned")
    assert float(tuned["controller.pid.bandwidth_hz"]) == best["pid"]["set"]["controller.pid.bandwidth_hz"]


def test_a_failed_run_scores_the_penalty():
    rows = [{"exit_code": 0, "m": 2e-6}, {"exit_code": 1, "m": 1e-6}, {"exit_code": 0, "m": None},
            {"exit_code": 0, "m": float("inf")}]
    assert score(rows, "m", 1e-3) == (2e-6 + 3e-3) / 4


BAD = [
    ("[1, 2]", "top level must be a mapping"),
    ("{trials: 3}", "train is missing"),
    ({**TINY, "trials": 0}, "trials: expected a whole number >= 1"),
    ({**TINY, "colour": 1}, "unknown key 'colour'"),
    ({**TINY, "metric": "cycles"}, "metric: expected one of"),
    ({**TINY, "heldout": {"nominal": {}}}, "'nominal' is both a training and a held-out scenario"),
    ({**TINY, "base": {"bus.channel": "x"}}, "bus.channel cannot be set"),
    ({**TINY, "controllers": {"pid": {"set": {"controller.kind": "pid"},
                                      "space": {"controller.pid.nonsense": {"low": 1, "high": 2}}}}},
     "controller.pid.nonsense is not a numeric config key"),
    ({**TINY, "controllers": {"pid": {"set": {"controller.kind": "pid"},
                                      "space": {"controller.pid.bandwidth_hz": {"low": 3, "high": 900}}}}},
     "pid on train.nominal: config key 'controller.pid.bandwidth_hz': must be in [0, 500]"),
    ({**TINY, "controllers": {"pid": {"set": {"controller.kind": "pid"},
                                      "space": {"controller.pid.bandwidth_hz": {"low": 0, "high": 9,
                                                                                "log": True}}}}},
     "low > 0 (log)"),
    ({**TINY, "controllers": {"pid": {"set": {"controller.kind": "pid"},
                                      "space": {"controller.pid.bandwidth_hz": {"low": 3, "high": 9}},
                                      "start": {"controller.pid.bandwidth_hz": 10}}}},
     "start: controller.pid.bandwidth_hz is outside its space"),
    ({**TINY, "train": {"x": {"plant.payload_kg": "heavy"}}},
     "pid on train.x: config key 'plant.payload_kg'"),
]


@pytest.mark.parametrize(("spec", "message"), BAD)
def test_a_bad_spec_is_one_line_and_exit_2(spec, message, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(spec if isinstance(spec, str) else yaml.safe_dump(spec, sort_keys=False))
    proc = hil_tune(path, tmp_path / "out")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("hil tune: "), proc.stderr
    assert message in proc.stderr
    assert not (tmp_path / "out").exists()


def test_bad_flags_are_one_line_and_exit_2(spec, tmp_path):
    for extra, message in ((["--trials", "0"], "--trials"), (["--workers", "0"], "--workers"),
                           (["--scheduler", "tcp://127.0.0.1:1"], "cannot reach the Dask scheduler")):
        proc = hil_tune(spec, tmp_path / "out", *extra)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and message in proc.stderr, proc.stderr
    missing = hil_tune(tmp_path / "nope.yaml", tmp_path / "out")
    assert missing.returncode == 2 and "cannot read" in missing.stderr


def test_the_shipped_spec_is_valid_and_gives_every_controller_the_same_budget():
    tune = parse(yaml.safe_load((ROOT / "studies" / "tune.yaml").read_text()))
    kinds = [s.sets["controller.kind"] for s in tune.studies]
    assert kinds == ["pid", "pid_ff", "computed_torque", "dtsmnac"]
    assert all(s.start is not None for s in tune.studies)  # each starts from its defaults
    assert len(tune.train) == 3 and not set(tune.train) & set(tune.heldout)


@settings(max_examples=200)
@given(st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner,
                                                                                max_size=5), max_leaves=20))
def test_any_document_is_a_tune_spec_or_one_spec_error(doc):
    try:
        parse(doc)
    except SpecError as err:
        assert "\n" not in str(err)


@settings(max_examples=100)
@given(st.dictionaries(st.sampled_from(["low", "high", "log", "step"]),
                       st.none() | st.booleans() | st.floats() | st.integers(-5, 500), max_size=4))
def test_any_range_is_a_parameter_or_one_spec_error(rng):
    spec = {**TINY, "controllers": {"pid": {"set": {"controller.kind": "pid"},
                                            "space": {"controller.pid.bandwidth_hz": rng}}}}
    try:
        parse(spec)
    except SpecError as err:
        assert "\n" not in str(err)


PNG = b"\x89PNG\r\n\x1a\n"


def test_runs_shorter_than_a_lap_are_said_where_the_figures_are_and_the_plots_are_beside(one_worker):
    """2.5 s runs are shorter than a lap: summary.md marks the best objectives and held-out
    figures with * and says below that they are over the whole run; history.png and a
    params_<controller>.png per controller stand beside it."""
    text = (one_worker / "summary.md").read_text()
    best_rows = [line for line in text.splitlines() if line.startswith(("| pid |", "| dtsmnac |"))]
    assert len(best_rows) == 2 and all(" * |" in line for line in best_rows)
    assert "| eight | " in text and text.split("| eight | ")[1].split("\n")[0].count(" *") == 4
    assert "12 of the 12 training runs and 4 of the 4 held-out runs were shorter than a lap" in text
    for name in ("history.png", "params_pid.png", "params_dtsmnac.png"):
        assert (one_worker / name).read_bytes().startswith(PNG), name


def _train_rows(partial: int) -> list[dict]:
    return [{"phase": "train", "study": study, "trial": t, "scenario": sc, "exit_code": 0,
             "last_lap_partial": partial,
             LAST: (20 - 3 * t + (k == "noisy")) * 1e-6 * (1 + i), **params(t)}
            for i, (study, params) in enumerate((
                ("pid", lambda t: {"controller.pid.bandwidth_hz": 5.0 + t}),
                ("dtsmnac", lambda t: {"controller.dtsmnac.lambda": 20.0 * (t + 1),
                                       "controller.dtsmnac.reaching_memory": 0.1 * t})))
            for t in range(3) for sc, k in (("nominal", "nominal"), ("noisy", "noisy"))]


def test_the_tune_plots_draw_each_trial_the_best_so_far_and_each_parameter(tmp_path):
    from matplotlib.colors import to_rgba

    from hil.sweep.style import CONTROLLER_COLOURS
    from hil.tune.plots import plot_history, plot_params, trials_of

    tune = parse(TINY)
    trials = trials_of(tune, _train_rows(0))
    assert [n for n, _, _ in trials["pid"]] == [0, 1, 2]
    assert trials["pid"][0][1] == pytest.approx(20.5e-6)  # the mean over the training scenarios
    fig = plot_history(tune, trials, tmp_path / "h.png")
    lines = {line.get_gid(): line for line in fig.axes[0].lines if line.get_gid()}
    assert list(lines["best:pid"].get_ydata()) == pytest.approx([20.5, 17.5, 14.5])
    assert to_rgba(lines["trials:dtsmnac"].get_color()) == to_rgba(CONTROLLER_COLOURS["dtsmnac"])
    assert to_rgba(lines["trials:pid"].get_color()) != to_rgba(lines["trials:dtsmnac"].get_color())
    labels = [t.get_text() for t in fig.axes[0].get_yticklabels(which="both") if t.get_text()]
    assert labels and all(text.replace(".", "", 1).isdigit() for text in labels), labels
    study = tune.studies[1]
    fig = plot_params(tune, study, trials["dtsmnac"], tmp_path / "p.png")
    assert [ax.get_xlabel() for ax in fig.axes] == [p.key for p in study.space]
    for name in ("h.png", "p.png"):
        assert (tmp_path / name).read_bytes().startswith(PNG)


def test_the_tune_summary_has_no_lap_note_when_every_run_tracked_a_lap():
    from hil.tune.report import format_summary

    tune = parse(TINY)
    best = {"pid": {"trial": 2, "objective": 14.5e-6, "params": {"controller.pid.bandwidth_hz": 7.0}},
            "dtsmnac": {"trial": 2, "objective": 29e-6, "params": {}}}
    held = [{"study": s, "gains": g, "scenario": "eight", "exit_code": 0, "last_lap_partial": 0, LAST: 2e-5}
            for s in ("pid", "dtsmnac") for g in ("tuned", "default")]
    assert "shorter than a lap" not in format_summary(tune, best, held, _train_rows(0))
    assert " * |" not in format_summary(tune, best, held, _train_rows(0))
    short = format_summary(tune, best, held, _train_rows(1))
    assert "12 of the 12 training runs and 0 of the 4 held-out runs were shorter than a lap" in short
