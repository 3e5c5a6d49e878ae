"""hil/offline/ (analysis, summary, compare, recover): offline tools on synthetic logs with known
answers: analysis, inspect, compare and recover of a torn file (plot: test_plot.py; export:
test_export.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from synthetic_logs import T0, records, write_log

from hil.log.channels import FRAME_DTYPE, robot_ns, weights_dtype
from hil.log.mcapio import LogError, read_log
from hil.log.record import FLAG_STOPPING
from hil.offline import analysis
from hil.offline.recover import recover_log
from hil.offline.summary import format_inspect, inspect_log


def test_constant_errors_give_known_rms_and_approach_is_excluded():
    r = records(25_000, approach=2000)
    s = analysis.summarize(r, T0, 10.0, "lockstep")
    assert s["cycles"] == 25_000 and s["tracking_cycles"] == 23_000
    assert s["rms_joint_error_rad"] == pytest.approx([0.01, 0.02])
    assert s["max_joint_error_rad"] == pytest.approx([0.01, 0.02])
    assert s["rms_cartesian_error_m"] == pytest.approx(0.005)
    assert s["max_cartesian_error_m"] == pytest.approx(0.005)
    assert s["laps"] == 2 and s["last_lap_partial"] is False
    assert s["per_lap_rms_cartesian_error_m"] == pytest.approx([0.005, 0.005])
    assert s["max_abs_torque_nm"] == pytest.approx([3.0, 1.5])
    assert s["compute_us"]["max"] == 99 and s["compute_us"]["p50"] == pytest.approx(49.5, abs=0.5)
    assert s["cycle_jitter_us"] == {"p50": 0.0, "p99": 0.0, "p999": 0.0, "max": 0.0}  # lockstep
    assert s["bus_load"]["mean"] == pytest.approx(0.5)


def test_per_lap_and_last_lap_follow_the_error_of_each_lap():
    r = records(30_000)
    lap = (r["t"] // 10.0).astype(int)
    r["xy"] = r["xy_ref"] + np.stack([np.zeros(len(r)), (lap + 1) * 1e-3], axis=1)
    s = analysis.summarize(r, T0, 10.0, "realtime")
    assert s["per_lap_rms_cartesian_error_m"] == pytest.approx([1e-3, 2e-3, 3e-3])
    assert s["rms_cartesian_error_last_lap_m"] == pytest.approx(3e-3)
    assert s["rms_cartesian_error_m"] == pytest.approx(math.sqrt((1 + 4 + 9) / 3) * 1e-3)
    r["cycle_us"][::100] = 1040.0
    s = analysis.summarize(r, T0, 10.0, "realtime")
    assert s["cycle_jitter_us"]["max"] == pytest.approx(40.0) and s["cycle_jitter_us"]["p50"] == 0.0


def test_short_run_uses_the_whole_run_and_says_so():
    r = records(3000)
    r["flags"][-100:] = FLAG_STOPPING
    r["xy"][-100:] += 1.0  # the stop ramp is not tracking either
    s = analysis.summarize(r, T0, 10.0, "lockstep")
    assert s["laps"] == 0 and s["last_lap_partial"] is True
    assert s["rms_cartesian_error_last_lap_m"] == pytest.approx(0.005)


def test_torque_at_clamp_share_counts_control_cycles_within_half_a_drive_unit():
    r = records(10_000, approach=2000)
    r["tau_cmd"][:2000] = (100.0, 50.0)              # at the clamp while approaching: counted
    r["tau_cmd"][2000:4000, 0] = -100.0
    r["tau_cmd"][4000:6000, 0] = 100.0 - 0.019       # within half a unit (0.04 N·m on j1)
    r["tau_cmd"][6000:8000, 0] = 100.0 - 0.021       # just outside
    r["tau_cmd"][2000:2800, 1] = 50.0
    r["flags"][-500:] = FLAG_STOPPING                # the stop ramp is not control
    r["tau_cmd"][-500:] = (100.0, 50.0)
    clamp = ([100.0, 50.0], [0.04, 0.02])
    s = analysis.summarize(r, T0, 10.0, "lockstep", clamp)
    assert s["torque_at_clamp_share"] == pytest.approx([6000 / 9500, 2800 / 9500])
    assert analysis.summarize(r, T0, 10.0, "lockstep")["torque_at_clamp_share"] is None  # no clamp known
    r["flags"][:] = FLAG_STOPPING  # no control cycle: no samples
    assert analysis.summarize(r, T0, 10.0, "lockstep", clamp)["torque_at_clamp_share"] is None


def test_error_metrics_skip_cycles_without_a_fresh_sample():
    r = records(12_000, approach=1000)
    clean = analysis.summarize(r, T0, 10.0, "lockstep")
    r["missed"][5000] = (0, 3)        # joint 2's frame lost for 3 cycles: q is 3 cycles old
    r["xy"][5000] += 1.0
    r["e"][5000] += 1.0
    s = analysis.summarize(r, T0, 10.0, "lockstep")
    assert s["max_cartesian_error_m"] == clean["max_cartesian_error_m"]
    assert s["max_joint_error_rad"] == clean["max_joint_error_rad"]
    assert s["tracking_cycles"] == clean["tracking_cycles"] - 1
    assert s["missed_frames"] == 1


def test_inspect_json_has_the_contract_keys_and_values(tmp_path):
    r = records(12_000, approach=1000)
    r["overruns"][5] = 3
    r["missed"][7] = (1, 0)
    events = [(0.5, "state", "operation enabled"), (11.9, "safe_stop", "x")]
    p = write_log(tmp_path / "a.mcap", r, events=events,
                  summary={"exit_reason": "duration reached", "dropped_records": 2, "dropped_frames": 1})
    d = inspect_log(p)
    for key in ("cycles", "duration_s", "period_s", "controller", "pacing", "complete", "dropped_records",
                "overruns", "missed_frames", "rms_joint_error_rad", "max_joint_error_rad",
                "rms_cartesian_error_m", "max_cartesian_error_m", "rms_cartesian_error_last_lap_m",
                "per_lap_rms_cartesian_error_m", "max_abs_torque_nm", "compute_us", "cycle_jitter_us",
                "latency_us", "bus_load", "events", "exit_reason", "dropped_frames"):
        assert key in d, key
    assert d["complete"] is True and d["cycles"] == 12_000 and d["duration_s"] == pytest.approx(12.0)
    assert (d["controller"], d["pacing"], d["period_s"]) == ("dtsmnac", "lockstep", 0.001)
    assert d["overruns"] == 3 and d["missed_frames"] == 1
    assert (d["dropped_records"], d["dropped_frames"], d["exit_reason"]) == (2, 1, "duration reached")
    assert d["events"] == [{"t": 0.5, "kind": "state", "detail": "operation enabled"},
                           {"t": 11.9, "kind": "safe_stop", "detail": "x"}]
    assert d["laps"] == 1 and d["rms_cartesian_error_last_lap_m"] == pytest.approx(0.005)
    assert d["torque_at_clamp_share"] == [0.0, 0.0]  # |τ| ≤ 3 N·m against the default 100 / 50 N·m clamp
    json.dumps(d)  # serialisable as is
    text = format_inspect(d)
    assert "dtsmnac" in text and "5000.00 µm" in text and "safe_stop" in text
    assert "j1 0.00  j2 0.00 % of control cycles" in text


def test_torn_log_is_read_as_incomplete_and_recovered_complete(tmp_path):
    r = records(5000)
    full = write_log(tmp_path / "full.mcap", r, flush_every=500, summary=None)
    torn = tmp_path / "torn.mcap"
    data = full.read_bytes()
    torn.write_bytes(data[: len(data) - 3000])  # cut inside the last chunk
    d = inspect_log(torn)
    assert d["complete"] is False and d["incomplete_reason"]
    assert 4000 < d["cycles"] < 5000 and d["missing_records"] == 0 and d["t_first_s"] == 0.0
    rep = recover_log(torn, tmp_path / "fixed.mcap")
    assert rep["was_complete"] is False and rep["cycles"] == d["cycles"] and rep["bytes_dropped"] > 0
    fixed = read_log(tmp_path / "fixed.mcap")
    assert fixed.complete and np.array_equal(fixed.records, read_log(torn).records)
    assert fixed.metadata["git_commit"] == "deadbee"
    assert [a.name for a in fixed.attachments] == ["config.yaml"]
    assert fixed.summary["exit_reason"].startswith("unknown")
    with open(tmp_path / "fixed.mcap", "rb") as f:  # indexed: the seeking reader's summary works
        assert make_reader(f).get_summary().statistics.channel_message_counts


def test_recover_refuses_to_overwrite_its_input(tmp_path):
    p = write_log(tmp_path / "a.mcap", records(10), summary={})
    with pytest.raises(LogError, match="must differ"):
        recover_log(p, p)


def test_not_a_log_is_a_one_line_log_error(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_text("hello")
    with pytest.raises(LogError, match="not an MCAP file"):
        inspect_log(bad)
    with pytest.raises(LogError, match="cannot read"):
        inspect_log(tmp_path / "missing.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(LogError, match="not an MCAP"):
        inspect_log(tmp_path / "empty.mcap")


def _frames() -> np.ndarray:
    f = np.zeros(5, FRAME_DTYPE)
    f["t_ns"] = [1_000_000_000, 1_000_250_000, 1_000_500_000, 1_001_000_000, 1_002_000_000]
    f["can_id"] = [0x080, 0x181, 0x201, 0x1ABCDEF0, 0x602]
    f["dlc"] = [1, 8, 4, 2, 0]
    f["direction"] = [1, 0, 1, 1, 1]
    f["flags"] = [0, 0, 0, 0, 2]  # the last is a remote frame
    f["data"][0, :1] = [7]
    f["data"][1] = [1, 2, 3, 4, 5, 6, 7, 8]
    f["data"][2, :4] = [0x0F, 0, 0x10, 0]
    f["data"][3, :2] = [0xAA, 0x55]
    return f


def test_weights_and_frames_round_trip_through_read_log(tmp_path):
    wd = weights_dtype(4)
    w = np.zeros(3, wd)
    w["k"], w["t"], w["w"] = [0, 10, 20], [0.0, 0.01, 0.02], np.arange(12.0).reshape(3, 4)
    p = write_log(tmp_path / "a.mcap", records(30), frames=_frames(), weights=w, summary={})
    d = read_log(p)
    assert d.weights.tobytes() == w.tobytes() and d.frames.tobytes() == _frames().tobytes()
    light = read_log(p, frames=False)
    assert len(light.frames) == 0 and light.frame_count == d.frame_count == 5
    assert robot_ns(0.0125) == 12_500_000  # log_time of every channel: robot time in ns
