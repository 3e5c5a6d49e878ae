"""hil/offline/moves.py, pick_place's per-move metrics: known answers on synthetic records, then
end to end through `hil run` and `hil inspect --json`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import configs
from hil.log.record import CYCLE_DTYPE, FLAG_APPROACH
from hil.offline.moves import KEYS, move_metrics
from hil.offline.summary import format_inspect, inspect_log
from hil.runtime.run import run
from numeric.pick_place import Schedule, fraction

HIL = str(Path(sys.executable).with_name("hil"))
T0 = 1e-3
# lap 4 s: dwell [0, 0.5) at pick, move 0 [0.5, 2), dwell [2, 2.5) at place, move 1 [2.5, 4), dwell [4, 4.5)
SETS = ["trajectory.kind=pick_place", "trajectory.period_s=4", "trajectory.approach_s=0"]
PICK, PLACE = np.array([0.30, 0.45]), np.array([-0.30, 0.45])


def records(seconds: float = 4.5) -> tuple[np.ndarray, Schedule]:
    """Perfect tracking of the lap: xy = xy_ref = the schedule's path."""
    c = configs.load(None, SETS)
    tr = c.trajectory
    r = np.zeros(round(seconds / T0), dtype=CYCLE_DTYPE)
    r["k"] = np.arange(len(r))
    r["t"] = r["k"] * T0
    f = np.array([fraction(float(t), tr.period_s, tr.pick_place.dwell_s, tr.move_s()) for t in r["t"]])
    r["xy_ref"] = PICK + f[:, None] * (PLACE - PICK)
    r["xy"] = r["xy_ref"]
    return r, Schedule.of(tr)


def at(r: np.ndarray, start: float, end: float) -> np.ndarray:
    return (r["t"] >= start - T0 / 2) & (r["t"] < end - T0 / 2)


def test_known_settling_overshoot_end_of_dwell_and_peak_errors():
    r, schedule = records()
    past = PLACE + [-80e-6, 0.0]                    # 80 µm beyond the place along the move (−x)
    r["xy"][at(r, 2.0, 2.030)] = past               # outside the 50 µm band for the first 30 ms
    r["xy"][at(r, 2.030, 2.5)] = PLACE + [0.0, 7e-6]
    r["xy"][at(r, 1.0, 1.001)] += [0.0, 100e-6]     # one cycle 100 µm off the path mid-move
    d = move_metrics(r, schedule, 5e-5, T0)
    first, second = d["moves"]
    assert (first["index"], first["lap"], first["to"]) == (0, 0, "place")
    assert (first["start_s"], first["end_s"]) == (0.5, 2.0)
    assert first["settle_time_s"] == pytest.approx(0.030, abs=1e-12)
    assert first["overshoot_m"] == pytest.approx(80e-6, abs=1e-12)
    assert first["end_of_dwell_error_m"] == pytest.approx(7e-6, abs=1e-12)
    assert first["peak_error_m"] == pytest.approx(100e-6, abs=1e-12)
    assert (second["settle_time_s"], second["overshoot_m"], second["end_of_dwell_error_m"],
            second["peak_error_m"]) == (0.0, 0.0, 0.0, 0.0)
    assert d["moves_unsettled"] == 0
    assert d["move_settle_time_s"] == pytest.approx({"max": 0.030, "median": 0.015, "last_lap_max": 0.030})
    overshoot = {"max": 80e-6, "median": 40e-6, "last_lap_max": 80e-6}
    assert d["move_overshoot_m"] == pytest.approx(overshoot, abs=1e-12)


def test_a_move_still_outside_the_band_at_the_dwell_end_has_no_settling_time():
    r, schedule = records()
    r["xy"][at(r, 4.0, 4.5)] = PICK + [0.0, 60e-6]
    d = move_metrics(r, schedule, 5e-5, T0)
    assert d["moves"][1]["settle_time_s"] is None and d["moves_unsettled"] == 1
    assert d["moves"][1]["end_of_dwell_error_m"] == pytest.approx(60e-6, abs=1e-12)
    assert d["move_settle_time_s"]["max"] == 0.0   # over the moves that settled


def test_moves_in_the_approach_or_cut_by_the_run_end_are_not_counted_and_none_is_null():
    r, schedule = records(4.2)                      # move 1's dwell is cut short
    r["flags"][r["t"] < 0.6] = FLAG_APPROACH        # move 0 starts inside the approach
    d = move_metrics(r, schedule, 5e-5, T0)
    assert d["moves"] == [] and d["moves_unsettled"] == 0
    assert d["move_peak_error_m"] == {"max": None, "median": None, "last_lap_max": None}


def hil(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([HIL, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def test_hil_run_pick_place_then_inspect_has_the_metrics_and_an_ellipse_has_them_null(tmp_path):
    r = hil("run", "--no-progress", "--set", "trajectory.kind=pick_place", "--controller", "pid_ff",
            "--duration", "12", "--log", "pp.mcap", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    d = json.loads(hil("inspect", "pp.mcap", "--json", cwd=tmp_path).stdout)
    assert d["trajectory"] == "pick_place" and d["exit_reason"] == "done"
    (move,) = d["moves"]                            # [5.5, 10) back to the pick place, dwell to 10.5
    assert (move["index"], move["to"], move["end_s"]) == (1, "pick", 10.0)
    assert 0 < move["peak_error_m"] < 1e-3 and move["end_of_dwell_error_m"] < 5e-5
    peak = d["move_peak_error_m"]
    assert peak["max"] == move["peak_error_m"] and peak["last_lap_max"] is None
    assert "settling time           max 0.0 ms" in r.stdout
    assert hil("plot", "pp.mcap", "--out", "figs", cwd=tmp_path).returncode == 0
    assert (tmp_path / "figs" / "moves.png").stat().st_size > 10_000
    r = hil("run", "--no-progress", "--controller", "pid", "--duration", "3", "--log", "e.mcap", cwd=tmp_path)
    d = json.loads(hil("inspect", "e.mcap", "--json", cwd=tmp_path).stdout)
    assert all(d[k] is None for k in KEYS)
    assert hil("plot", "e.mcap", "--out", "efigs", cwd=tmp_path).returncode == 0
    assert not (tmp_path / "efigs" / "moves.png").exists()
    table = format_inspect(d)
    assert "pick_place moves        n/a" in table and "settling time           n/a" in table


@pytest.mark.parametrize("kind", ["pid", "computed_torque", "dtsmnac"])
def test_every_controller_runs_the_pick_place_lap_at_the_defaults(kind, tmp_path):
    s = run(configs.load(None, ["trajectory.kind=pick_place", f"controller.kind={kind}", "loop.duration_s=12",
                                "loop.progress=false", f"log.path={tmp_path / 'r.mcap'}"]))
    assert (s["exit_code"], s["exit_reason"]) == (0, "done")
    d = inspect_log(s["log"])
    assert len(d["moves"]) == 1 and d["moves"][0]["end_of_dwell_error_m"] < 5e-5
