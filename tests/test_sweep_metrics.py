"""hil/offline/analysis.py: the metrics beyond RMS in `hil inspect --json`, on records with known
answers: IAE, ISE, max error, torque total variation, control energy; null, never 0, over no
samples."""

from __future__ import annotations

import numpy as np
import pytest

from hil.log.record import CYCLE_DTYPE, FLAG_APPROACH, FLAG_STOPPING
from hil.offline import analysis

T0 = 0.001


def records(n: int, approach: int = 0) -> np.ndarray:
    r = np.zeros(n, dtype=CYCLE_DTYPE)
    r["k"] = np.arange(n)
    r["t"] = r["k"] * T0
    r["flags"][:approach] = FLAG_APPROACH
    r["xy_ref"] = (0.0, 0.55)
    r["xy"] = r["xy_ref"] + np.array([0.003, 0.004])  # 5 mm
    r["e"] = (0.01, -0.02)
    return r


def test_iae_and_ise_integrate_the_tracking_errors():
    r = records(3000, approach=1000)
    r["e"][:1000] = 9.0  # the approach is not tracking
    s = analysis.summarize(r, T0, 10.0, "lockstep")
    assert s["iae_cartesian_error_m_s"] == pytest.approx(0.005 * 2.0)
    assert s["ise_cartesian_error_m2_s"] == pytest.approx(0.005 ** 2 * 2.0)
    assert s["iae_joint_error_rad_s"] == pytest.approx([0.01 * 2.0, 0.02 * 2.0])
    assert s["ise_joint_error_rad2_s"] == pytest.approx([1e-4 * 2.0, 4e-4 * 2.0])
    r["xy"][2500] += (0.0, 0.01)
    r["e"][2500] = (-0.5, 0.0)
    s = analysis.summarize(r, T0, 10.0, "lockstep")
    assert s["max_cartesian_error_m"] == pytest.approx(float(np.hypot(0.003, 0.014)))
    assert s["max_joint_error_rad"] == pytest.approx([0.5, 0.02])


def test_torque_total_variation_and_control_energy_use_the_torque_sent_in_control_cycles():
    r = records(2001)
    r["tau_cmd"][:, 0] = np.where(np.arange(2001) % 2 == 0, 1.0, -1.0)  # a 2 N·m step every cycle
    r["tau_cmd"][:, 1] = 3.0
    r["tau_ctrl"] = 100.0  # what the controller asked before the clamp does not count
    r["flags"][-1] = FLAG_STOPPING
    r["tau_cmd"][-1] = 50.0  # nor does the stop ramp
    s = analysis.summarize(r, T0, 10.0, "lockstep")
    assert s["torque_total_variation_nm_per_s"] == pytest.approx([2.0 / T0, 0.0])
    assert s["control_energy_nm2_s"] == pytest.approx([2000 * T0, 9.0 * 2000 * T0])


def test_a_metric_over_no_samples_is_null():
    r = records(1500, approach=1500)  # all approach: no tracking cycle
    s = analysis.summarize(r, T0, 10.0, "lockstep", ([100.0, 50.0], [0.04, 0.02]))
    for key in ("iae_cartesian_error_m_s", "ise_cartesian_error_m2_s", "iae_joint_error_rad_s",
                "ise_joint_error_rad2_s", "max_cartesian_error_m", "max_joint_error_rad",
                "rms_cartesian_error_m", "rms_joint_error_rad", "rms_cartesian_error_last_lap_m"):
        assert s[key] is None, key
    assert s["control_energy_nm2_s"] == [0.0, 0.0] and s["torque_total_variation_nm_per_s"] == [0.0, 0.0]
    one = records(1)
    s = analysis.summarize(one, T0, 10.0, "lockstep")
    assert s["torque_total_variation_nm_per_s"] is None and s["control_energy_nm2_s"] == [0.0, 0.0]
    none = records(1)
    none["flags"] = FLAG_STOPPING
    s = analysis.summarize(none, T0, 10.0, "lockstep", ([100.0, 50.0], [0.04, 0.02]))
    assert s["control_energy_nm2_s"] is None and s["torque_at_clamp_share"] is None
    assert analysis.summarize(records(0), T0, 10.0, "lockstep")["max_abs_torque_nm"] is None


def test_the_inspect_table_shows_null_metrics_as_n_a():
    from hil.offline import moves
    from hil.offline.summary import format_inspect

    r = records(1500, approach=1500)
    d = {"path": "x.mcap", "complete": True, "controller": "pid", "pacing": "lockstep",
         "trajectory": "ellipse",
         "period_s": T0, "duration_s": 1.5, "exit_reason": "done", "dropped_records": 0, "dropped_frames": 0,
         "drop_counts_known": True, "events": [], **analysis.summarize(r, T0, 10.0, "lockstep"),
         **moves.not_applicable()}
    text = format_inspect(d)
    assert "last lap RMS            n/a" in text and "IAE / ISE Cartesian     n/a   n/a" in text
