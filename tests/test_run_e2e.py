"""`hil run` end to end on the embedded emulator, as a user runs it: real processes, real logs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from hil_runs import HIL, hil, inspect

from drivers import cia402
from hil.log.mcapio import read_log
from hil.log.record import FLAG_TORQUE_OFF


@pytest.fixture(scope="module")
def pid_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    logs = {}
    for name, extra in (("a", []), ("b", []), ("heavy", ["--set", "plant.payload_kg=2.0"])):
        log = d / f"{name}.mcap"
        out = hil("run", "--controller", "pid", "--duration", "5", "--no-progress", "--log", str(log), *extra)
        assert out.returncode == 0, out.stderr
        logs[name] = log
    return logs


def test_run_completes_and_inspect_reports_every_key(pid_runs):
    result = inspect(pid_runs["a"])
    assert result["cycles"] == 5000
    assert result["complete"] is True
    assert result["dropped_records"] == 0
    assert result["controller"] == "pid"
    assert result["pacing"] == "lockstep"
    assert result["period_s"] == 0.001
    assert result["duration_s"] == pytest.approx(5.0, abs=0.002)
    for key in ("overruns", "missed_frames", "rms_joint_error_rad", "max_joint_error_rad",
                "rms_cartesian_error_m", "max_cartesian_error_m", "rms_cartesian_error_last_lap_m",
                "max_abs_torque_nm", "compute_us", "cycle_jitter_us", "bus_load", "events"):
        assert key in result, key
    for key in ("p50", "p99", "p999", "max"):
        assert key in result["compute_us"] and key in result["cycle_jitter_us"]
    assert result["missed_frames"] == 0
    assert result["torque_at_clamp_share"] == [0.0, 0.0]
    kinds = [e["kind"] for e in result["events"]]
    assert "drives_enabled" in kinds and "control_start" in kinds


def test_a_tiny_torque_limit_keeps_the_torque_at_the_clamp(tmp_path):
    log = tmp_path / "tiny.mcap"
    out = hil("run", "--controller", "pid", "--duration", "3", "--no-progress", "--log", str(log),
              "--set", "safety.torque_limit_nm=[1, 1]",
              # the trips that stop a stalled arm would end this run within 0.25 s
              "--set", "safety.saturation_trip_s=1000",
              "--set", "safety.tracking_error_trip_rad=[.inf, .inf]")
    assert out.returncode == 0, out.stderr
    result = inspect(log)
    assert result["max_abs_torque_nm"] == pytest.approx([1.0, 1.0])
    assert min(result["torque_at_clamp_share"]) > 0.9


def test_lockstep_reruns_are_bit_identical_and_payload_changes_the_run(pid_runs):
    a = read_log(pid_runs["a"]).records
    b = read_log(pid_runs["b"]).records
    heavy = read_log(pid_runs["heavy"]).records
    for field in ("q", "tau_cmd", "tau_ctrl", "tau_act"):
        assert np.array_equal(a[field], b[field]), field
    assert not np.array_equal(a["q"], heavy["q"])
    assert not np.array_equal(a["tau_cmd"], heavy["tau_cmd"])


def test_replay_is_identical(pid_runs):
    out = hil("replay", str(pid_runs["a"]), "--json")
    assert out.returncode == 0, out.stdout + out.stderr
    result = json.loads(out.stdout)
    assert result["cycles"] == 5000
    assert result["identical"] is True
    assert result["max_abs_torque_diff_nm"] == 0.0


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["run", "--controller", "lqr"], "--controller"),
        (["run", "--duration", "abc"], "--duration"),
        (["run", "--bogus"], "--bogus"),
        (["run", "--set", "plant.payload_kg=heavy"], "plant.payload_kg"),
        (["run", "--set", "plant.nope=1"], "plant.nope"),
        (["run", "--duration", "-1"], "loop.duration_s"),
        (["run", "--config", "/nonexistent.yaml"], "/nonexistent.yaml"),
        (["run", "--bus", "nosuchinterface:x"], "nosuchinterface"),
        (["run", "--set", "controller.dtsmnac={nosuchgain: 1}"], "controller.dtsmnac"),
        (["run", "--set", "safety.oscillation_window_s=-1"], "safety.oscillation_window_s"),
        (["run", "--set", "safety.tracking_error_trip_rad=[0.02]"], "safety.tracking_error_trip_rad"),
        (["inspect", "/nonexistent.mcap"], "/nonexistent.mcap"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, needle, tmp_path):
    out = hil(*args, "--log", str(tmp_path / "x.mcap")) if args[0] == "run" else hil(*args)
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, out.stderr
    assert needle in lines[0]
    assert "Traceback" not in out.stderr


def test_ten_minute_lockstep_run_logs_every_cycle(tmp_path):
    log = tmp_path / "ten.mcap"
    out = hil("run", "--controller", "pid", "--duration", "600", "--no-progress", "--log", str(log),
              timeout=900)
    assert out.returncode == 0, out.stderr
    result = inspect(log)
    assert result["cycles"] == 600_000
    assert result["complete"] is True
    assert result["dropped_records"] == 0 and result["dropped_frames"] == 0
    assert result["missing_records"] == 0
    records = read_log(log, frames=False).records
    assert np.array_equal(records["k"], np.arange(len(records)))


def test_kill_9_mid_run_leaves_an_unfinished_log_that_inspect_reads_and_recover_completes(tmp_path):
    """A power cut: bridge and writer die at once (SIGKILL to the process group)."""
    log = tmp_path / "killed.mcap"
    proc = subprocess.Popen([*HIL, "run", "--controller", "pid", "--duration", "600", "--no-progress",
                             "--log", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 2_000_000):
        time.sleep(0.05)
    killed_at_ns = time.monotonic_ns()
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    torn = inspect(log)
    assert torn["complete"] is False
    assert torn["cycles"] > 1000
    assert torn["events"] and torn["controller"] == "pid"
    records = read_log(log, frames=False).records
    assert np.array_equal(records["k"], np.arange(len(records)))  # a prefix, nothing scrambled
    lost_s = (killed_at_ns - int(records["mono_ns"][-1])) * 1e-9
    print(f"kill -9: {len(records)} cycles kept, last one {lost_s:.3f} s of wall time before the kill")
    fixed = tmp_path / "fixed.mcap"
    out = hil("recover", str(log), "--out", str(fixed))
    assert out.returncode == 0, out.stderr
    recovered = inspect(fixed)
    assert recovered["complete"] is True
    assert recovered["cycles"] == torn["cycles"]
    assert np.array_equal(read_log(fixed, frames=False).records, records)


def test_torque_off_reads_encoders_and_never_enables_the_drives(tmp_path):
    log = tmp_path / "off.mcap"
    push = "plant.disturbance=[{joint: 1, kind: pulse, start_s: 0.5, duration_s: 0.5, amplitude_nm: 15}]"
    out = hil("run", "--torque-off", "--duration", "2", "--no-progress", "--log", str(log), "--set", push)
    assert out.returncode == 0, out.stderr
    data = read_log(log)
    rec = data.records
    assert np.all(rec["tau_cmd"] == 0.0)
    assert np.all(rec["flags"] & FLAG_TORQUE_OFF)
    assert all(cia402.state_of(int(s)) is cia402.SWITCHED_ON for s in rec["statusword"][:, 0])
    assert np.ptp(rec["q"][:, 0]) > 0.01          # the push by hand is seen by the encoder
    rpdo = data.frames[(data.frames["can_id"] == 0x201) & (data.frames["direction"] == 1)]
    controlwords = {int(f["data"][0]) | int(f["data"][1]) << 8 for f in rpdo}
    assert cia402.CW_ENABLE_OPERATION not in controlwords


def test_dtsmnac_weights_are_logged_as_they_learn(tmp_path):
    log = tmp_path / "w.mcap"
    out = hil("run", "--duration", "4", "--no-progress", "--log", str(log))
    assert out.returncode == 0, out.stderr
    data = read_log(log)
    weights = data.weights
    assert weights is not None and len(weights) == 4000 // data.config["log"]["weights_every"]
    assert np.all(np.isfinite(weights["w"]))
    assert not np.array_equal(weights["w"][0], weights["w"][-1])  # the nets adapted during the run
    assert np.array_equal(weights["k"], np.arange(0, 4000, data.config["log"]["weights_every"]))


@pytest.mark.parametrize("controller", ["pid", "dtsmnac"])
def test_the_robot_profiles_first_closed_loop_stays_within_its_limits_on_the_emulator(tmp_path, controller):
    """configs/robot-can0.yaml's low torque limits must suffice for its own trajectory: a first
    power-on that the saturation trip stops at once would teach the user nothing."""
    log = tmp_path / "robot.mcap"
    profile = Path(__file__).resolve().parents[1] / "configs" / "robot-can0.yaml"
    out = hil("run", "--config", str(profile), "--controller", controller, "--no-progress",
              "--log", str(log), "--set", "bus.interface=sr800sim", "--set", "bus.channel=sr800",
              "--set", "loop.pacing=lockstep", "--set", "realtime.require=false")
    assert out.returncode == 0, out.stderr
    result = inspect(log)
    assert result["exit_reason"] == "done"
    assert max(result["torque_at_clamp_share"]) == 0.0
    assert max(result["max_joint_error_rad"]) < 1e-3
