"""hil/sweep/ (journal, table, progress, report, point): the sweep's pieces one at a time: the
journal (resume), the table (exact CSV and Parquet, nulls), the progress line, the summary,
flattening inspect objects."""

from __future__ import annotations

import csv
import io
import json

import pyarrow.parquet as pq
import pytest

from hil.sweep.journal import Journal, JournalError
from hil.sweep.point import flatten
from hil.sweep.progress import Progress
from hil.sweep.report import format_summary, summarize, write_report
from hil.sweep.table import columns_of, outcome_columns, to_arrow, write_tables


def test_the_journal_keeps_whole_lines_and_cuts_a_torn_one(tmp_path):
    j = Journal(tmp_path / "runs.jsonl")
    assert j.load() == {}
    j.append("a", ["x=1"], {"exit_code": 0, "m": 0.1})
    j.append("b", ["x=2"], {"exit_code": 1, "m": None})
    with j.path.open("a") as f:
        f.write('{"point": "c", "sets": [], "ro')  # SIGKILL mid-write
    assert j.load() == {"a": {"exit_code": 0, "m": 0.1}, "b": {"exit_code": 1, "m": None}}
    j.append("c", ["x=3"], {"exit_code": 0})
    assert list(j.load()) == ["a", "b", "c"]
    j.path.write_text(j.path.read_text() + "not json\n")
    with pytest.raises(JournalError, match="line 4"):
        j.load()


def test_flatten_names_metrics_as_their_json_paths():
    d = {"path": "x", "complete": True, "cycles": 10, "rms": 0.5, "per_joint": [1.0, 2.0], "none": None,
         "compute_us": {"p50": 1.5}, "stale": {"late": [0, 3]}, "events": [{"t": 1}], "laps": []}
    assert flatten(d) == {"cycles": 10, "rms": 0.5, "per_joint[0]": 1.0, "per_joint[1]": 2.0,
                          "compute_us.p50": 1.5, "stale.late[0]": 0, "stale.late[1]": 3}


def test_the_table_is_exact_in_both_files_with_nulls_where_a_row_lacks_a_metric(tmp_path):
    rows = [{"index": 0, "point": "a", "plant.payload_kg": 1, "seed": 1, "controller": "pid", "exit_code": 0,
             "exit_reason": "done", "rms": 1 / 3, "laps[0]": 0.1, "laps[1]": 0.2, "compute_us.p50": 3.0},
            {"index": 1, "point": "b", "plant.payload_kg": 2.5, "seed": 1, "exit_code": 1,
             "exit_reason": "internal_error: x, \"y\"", "plant.disturbance": [{"joint": 1}]}]
    cols = columns_of(rows, ["plant.payload_kg", "seed", "plant.disturbance"])
    assert cols[:8] == ["index", "point", "plant.payload_kg", "seed", "plant.disturbance", "controller",
                        "exit_code", "exit_reason"]
    assert outcome_columns(cols) == [c for c in cols if c != "compute_us.p50"]
    table = to_arrow(rows, cols)
    write_tables(table, tmp_path)
    back = pq.read_table(tmp_path / "results.parquet")
    assert back.equals(table) and back.to_pylist()[0]["rms"] == 1 / 3
    assert back.schema.field("plant.payload_kg").type == "double"
    assert back.schema.field("seed").type == "int64"
    assert back.to_pylist()[1]["laps[0]"] is None
    assert back.to_pylist()[1]["plant.disturbance"] == '[{"joint": 1}]'
    with (tmp_path / "results.csv").open() as f:
        got = list(csv.DictReader(f))
    assert float(got[0]["rms"]) == 1 / 3 and got[1]["rms"] == "" and got[1]["controller"] == ""
    assert got[1]["exit_reason"] == 'internal_error: x, "y"' and got[0]["plant.payload_kg"] == "1.0"
    assert not list(tmp_path.glob("*.tmp"))


def test_progress_reports_done_failed_and_an_eta():
    out = io.StringIO()
    bar = Progress(4, 1, stream=out)
    bar.advance(failed=False)
    bar.advance(failed=True)
    bar.advance(failed=False)
    bar.close()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("[") and "2/4 points" in lines[0] and "ETA" in lines[0]
    assert "4/4 points  1 failed" in lines[-1] and "ETA 0:00" in lines[-1]
    quiet = io.StringIO()
    Progress(2, 2, stream=quiet).advance(False)  # nothing left to do: says nothing
    assert quiet.getvalue() == ""


def test_the_summary_counts_failures_and_takes_statistics_over_finished_runs(tmp_path):
    def row(scenario, kind, code, err):
        return {"scenario": scenario, "controller.kind": kind, "exit_code": code,
                "rms_cartesian_error_last_lap_m": err,
                "max_cartesian_error_m": None if err is None else 2 * err}

    rows = [row("a", "pid", 0, 1e-6), row("a", "pid", 0, 3e-6), row("a", "pid", 1, 9.0),
            row("a", "dtsmnac", 0, 2e-6), row("b", "dtsmnac", 1, None)]
    s = {(x["scenario"], x["controller"]): x for x in summarize(rows)}
    assert s[("a", "pid")]["runs"] == 3 and s[("a", "pid")]["failed"] == 1
    assert s[("a", "pid")]["median_um"] == pytest.approx(2.0)
    assert s[("a", "pid")]["worst_um"] == pytest.approx(3.0)
    assert s[("a", "pid")]["worst_max_um"] == pytest.approx(6.0)
    assert s[("b", "dtsmnac")]["median_um"] is None and s[("b", "dtsmnac")]["failed"] == 1
    text = format_summary(summarize(rows))
    assert "| b | dtsmnac | 1 | 1 | - | - | - | - |" in text
    _, files = write_report(rows, tmp_path)
    assert sorted(p.name for p in files) == ["envelope.png", "error_by_scenario.png", "summary.md"]
    assert all(p.stat().st_size > 1000 for p in files if p.suffix == ".png")
    json.dumps(summarize(rows))  # plain data


def test_a_run_shorter_than_a_lap_is_said_where_its_last_lap_figure_is(tmp_path):
    """flatten keeps last_lap_partial (1/0) as a column; summary.md marks the group's last-lap
    cells and says below the table that those figures are over the whole run."""
    flat = flatten({"last_lap_partial": True, "other_flag": True, "x": 1.5})
    assert flat == {"last_lap_partial": 1, "x": 1.5}
    rows = [{"scenario": "s", "controller.kind": "pid", "exit_code": 0, "last_lap_partial": 1,
             "rms_cartesian_error_last_lap_m": 4e-6, "max_cartesian_error_m": 9e-6},
            {"scenario": "s", "controller.kind": "dtsmnac", "exit_code": 0, "last_lap_partial": 0,
             "rms_cartesian_error_last_lap_m": 3e-6, "max_cartesian_error_m": 8e-6}]
    summary = summarize(rows)
    assert [s["shorter_than_a_lap"] for s in summary] == [1, 0]
    text = format_summary(summary)
    assert "| s | pid | 1 | 0 | 4.00 * | 4.00 * | 4.00 * | 9.00 |" in text
    assert "| s | dtsmnac | 1 | 0 | 3.00 | 3.00 | 3.00 | 8.00 |" in text
    assert "1 finished run(s) were shorter than a lap" in text
    assert "shorter than a lap" not in format_summary(summarize(rows[1:]))


PNG = b"\x89PNG\r\n\x1a\n"


def _runs(kinds=("pid", "dtsmnac"), payloads=(0.0, 1.0, 2.0), seeds=(1, 2), base=18e-6):
    return [{"scenario": "nominal", "controller.kind": kind, "plant.payload_kg": pay, "seed": seed,
             "exit_code": 0,
             "rms_cartesian_error_last_lap_m": base * (1 + 0.1 * j + 0.05 * pay + 0.01 * seed),
             "max_cartesian_error_m": 3e-5}
            for j, kind in enumerate(kinds) for pay in payloads for seed in seeds]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


@pytest.mark.parametrize("seeds", [(1,), (1, 2)])
def test_the_error_boxes_have_a_colour_per_controller_a_visible_median_and_plain_ticks(tmp_path, seeds):
    """One run per group (a flat box) or two: each controller its own fixed colour, the median
    black on it, the log axis labelled 18, 20, ... (never 1.8×10¹)."""
    from matplotlib.colors import to_rgba

    from hil.sweep.report import plot_errors
    from hil.sweep.style import CONTROLLER_COLOURS

    fig = plot_errors(_runs(payloads=(0.0,), seeds=seeds), tmp_path / "e.png")
    assert (tmp_path / "e.png").read_bytes().startswith(PNG)
    ax = fig.axes[0]
    faces = {p.get_gid(): to_rgba(p.get_facecolor()) for p in ax.patches if p.get_gid()}
    assert faces == {"box:pid": to_rgba(CONTROLLER_COLOURS["pid"], 1.0),
                     "box:dtsmnac": to_rgba(CONTROLLER_COLOURS["dtsmnac"], 1.0)}
    medians = {line.get_gid(): to_rgba(line.get_color()) for line in ax.lines
               if (line.get_gid() or "").startswith("median:")}
    assert set(medians) == {"median:pid", "median:dtsmnac"}
    for kind in ("pid", "dtsmnac"):
        assert medians[f"median:{kind}"] != faces[f"box:{kind}"]
    labels = [t.get_text() for t in ax.get_yticklabels(which="both") if t.get_text()]
    assert labels and all(_is_number(t) for t in labels), labels
    lo, hi = ax.get_ylim()
    assert len([t for t in ax.get_yticks() if lo <= t <= hi]) >= 2  # within one decade, still labelled


def test_plain_log_ticks_label_a_few_decades_with_their_2s_and_5s():
    from matplotlib.figure import Figure

    from hil.sweep.style import plain_log_ticks

    fig = Figure()
    ax = fig.subplots()
    ax.plot([1, 2], [12.0, 900.0])
    ax.set_yscale("log")
    plain_log_ticks(ax.yaxis)
    fig.canvas.draw()
    lo, hi = ax.get_ylim()
    shown = {t.get_text() for t in ax.get_yticklabels(which="both")
             if t.get_text() and lo <= t.get_position()[1] <= hi}
    assert {"20", "50", "100", "200", "500"} <= shown
    assert all(_is_number(t) for t in shown)


def test_a_numeric_grid_key_gets_the_error_against_it_a_line_per_controller(tmp_path):
    from matplotlib.colors import to_rgba

    from hil.sweep.report import plot_by_param
    from hil.sweep.style import CONTROLLER_COLOURS

    rows = _runs()
    _, files = write_report(rows, tmp_path, ["controller.kind", "plant.payload_kg"])
    assert [p.name for p in files] == ["summary.md", "error_by_scenario.png", "envelope.png",
                                       "error_by_plant.payload_kg.png"]
    assert (tmp_path / "error_by_plant.payload_kg.png").read_bytes().startswith(PNG)
    fig = plot_by_param(rows, "plant.payload_kg", ["scenario", "controller.kind"], tmp_path / "p.png")
    lines = {line.get_gid(): line for line in fig.axes[0].lines if line.get_gid()}
    assert sorted(lines) == ["line:dtsmnac, scenario=nominal", "line:pid, scenario=nominal"]
    pid = lines["line:pid, scenario=nominal"]
    assert list(pid.get_xdata()) == [0.0, 1.0, 2.0]
    assert to_rgba(pid.get_color()) == to_rgba(CONTROLLER_COLOURS["pid"])
    # a median of the two seeds at each payload, in µm
    assert pid.get_ydata()[0] == pytest.approx(18 * 1.015)
    # no numeric grid key (only the controller; or one value only): no such figure
    out = tmp_path / "none"
    out.mkdir()
    _, files = write_report(_runs(payloads=(1.0,)), out, ["controller.kind", "plant.payload_kg"])
    assert not [p for p in files if p.name.startswith("error_by_") and p.name != "error_by_scenario.png"]
