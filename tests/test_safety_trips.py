"""Every safety trip, driven by the emulator's fault injection, ends in a safe stop.

Each run is a real `hil run` process on the embedded emulator. From its log we check that
the stop came within the stated number of cycles, that the last torque frames carry zero
torque and disable the drives, that the drives report "switch on disabled" (or fault), that
NMT pre-operational went out last, that the log is complete and names the event — and the
exit code (1 for a trip, 128 + signal for SIGTERM, 2 for a refused --require-rt).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drivers import protocol as p
from hil.config import load_config
from hil.mcapio import DIR_RX, DIR_TX, read_log
from hil.record import FLAG_STOPPING

CONFIG = load_config()
RAMP = CONFIG["loop"]["stop_ramp_cycles"]
MISSED_TRIP = CONFIG["loop"]["missed_frames_trip"]
SYNC, NMT = 0x080, 0x000
TPDO = (0x181, 0x182)
RPDO = (0x201, 0x202)
EMCY = (0x081, 0x082)
HEARTBEAT = (0x701, 0x702)


def hil_run(tmp_path: Path, *args: str, name: str = "run") -> tuple[subprocess.CompletedProcess, Path]:
    log = tmp_path / f"{name}.mcap"
    command = [sys.executable, "-m", "hil.cli", "run", "--controller", "pid", "--no-progress",
               "--log", str(log)]
    out = subprocess.run([*command, *args], capture_output=True, text=True, timeout=300)
    return out, log


def frames_of(frames: np.ndarray, can_ids: tuple[int, ...] | int, direction: int) -> np.ndarray:
    ids = (can_ids,) if isinstance(can_ids, int) else can_ids
    return np.flatnonzero(np.isin(frames["can_id"], ids) & (frames["direction"] == direction))


def rpdo_torque(frame) -> int:
    return int(np.frombuffer(frame["data"][:4].tobytes(), dtype="<i2")[1])


def rpdo_controlword(frame) -> int:
    return int(np.frombuffer(frame["data"][:2].tobytes(), dtype="<u2")[0])


def tpdo_statusword(frame) -> int:
    return int(np.frombuffer(frame["data"][:2].tobytes(), dtype="<u2")[0])


def syncs_until_zero_torque(frames: np.ndarray, start: int) -> int:
    """SYNCs sent after frame `start` until both nodes were sent zero torque for good."""
    rpdo = frames_of(frames, RPDO, DIR_TX)
    nonzero = [i for i in rpdo if i > start and rpdo_torque(frames[i]) != 0]
    last_nonzero = nonzero[-1] if nonzero else start
    syncs = frames_of(frames, SYNC, DIR_TX)
    return int(np.count_nonzero((syncs > start) & (syncs <= last_nonzero))) + 1


def assert_safe_stop(log_path: Path, kind: str, start_frame, max_syncs: int) -> None:
    log = read_log(log_path)
    assert log.complete
    kinds = [e["kind"] for e in log.events]
    assert kind in kinds, kinds
    assert "safe_stop" in kinds
    frames = log.frames
    start = start_frame(frames)
    assert syncs_until_zero_torque(frames, start) <= max_syncs
    for node_rpdo, node_tpdo in zip(RPDO, TPDO, strict=True):
        last_rpdo = frames[frames_of(frames, node_rpdo, DIR_TX)[-1]]
        assert rpdo_torque(last_rpdo) == 0
        assert rpdo_controlword(last_rpdo) == p.CW_DISABLE_VOLTAGE
        tpdos = frames_of(frames, node_tpdo, DIR_RX)
        if len(tpdos) and tpdos[-1] > start:  # a silent drive says nothing more
            status = tpdo_statusword(frames[tpdos[-1]])
            assert p.sw_is(status, p.SW_SWITCH_ON_DISABLED) or p.sw_is(status, p.SW_FAULT), hex(status)
    nmt = frames[frames_of(frames, NMT, DIR_TX)[-1]]
    assert bytes(nmt["data"][:2]) == bytes((p.NMT_PRE_OPERATIONAL, 0))
    assert log.summary is not None and log.summary["exit_code"] == 1


def last_rx(ids):
    return lambda frames: int(frames_of(frames, ids, DIR_RX)[-1])


def first_rx(ids, predicate=lambda f: True):
    def find(frames):
        return next(int(i) for i in frames_of(frames, ids, DIR_RX) if predicate(frames[i]))
    return find


def test_cable_pull_trips_encoder_timeout(tmp_path):
    out, log = hil_run(tmp_path, "--duration", "3", "--set", "faults.silence_at_s=1.0")
    assert out.returncode == 1, out.stderr
    assert_safe_stop(log, "encoder_timeout", last_rx(TPDO), MISSED_TRIP + RAMP + 1)


def test_drive_fault_and_emcy_trip_within_one_cycle(tmp_path):
    out, log = hil_run(tmp_path, "--duration", "3", "--set", "faults.drive_fault_at_s=1.0",
                       "--set", "faults.node=2")
    assert out.returncode == 1, out.stderr
    assert_safe_stop(log, "emcy", first_rx(EMCY), 1 + RAMP + 1)


def test_heartbeat_loss_trips(tmp_path):
    out, log = hil_run(tmp_path, "--duration", "3", "--set", "protocol.producer_heartbeat_ms=0")
    assert out.returncode == 1, out.stderr
    timeout_cycles = round(CONFIG["protocol"]["heartbeat_timeout_ms"] * 1e-3 / CONFIG["loop"]["period_s"])
    assert_safe_stop(log, "heartbeat_lost", last_rx(HEARTBEAT), timeout_cycles + 1 + RAMP + 2)


def _beyond(limit: float, joint: int):
    scale = p.JointScaling.from_config(CONFIG["joints"][joint])

    def check(frame) -> bool:
        position = int(np.frombuffer(frame["data"][2:6].tobytes(), dtype="<i4")[0])
        return scale.counts_to_rad(position) > limit
    return check


def test_position_limit_trips_when_pushed_beyond_the_torque_limit(tmp_path):
    push = "plant.disturbance=[{joint: 2, kind: pulse, start_s: 0.5, duration_s: 5, amplitude_nm: 80}]"
    out, log = hil_run(tmp_path, "--duration", "4", "--set", push)
    assert out.returncode == 1, out.stderr
    limit = CONFIG["joints"][1]["position_limit_rad"][1]
    assert_safe_stop(log, "position_limit", first_rx(TPDO[1], _beyond(limit, 1)), 1 + RAMP + 1)


def test_speed_limit_trips(tmp_path):
    push = "plant.disturbance=[{joint: 2, kind: pulse, start_s: 0.5, duration_s: 5, amplitude_nm: 200}]"
    out, log = hil_run(tmp_path, "--duration", "4", "--set", push)
    assert out.returncode == 1, out.stderr
    records = read_log(log).records
    stopping = (records["flags"] & FLAG_STOPPING) != 0
    trip_cycle = int(np.argmax(stopping))
    dq = np.diff(records["q"][: trip_cycle + 1, 1]) / CONFIG["loop"]["period_s"]
    limit = CONFIG["joints"][1]["speed_limit_rad_s"]
    assert np.abs(dq[:-1]).max() <= limit < abs(dq[-1])  # tripped on the first cycle beyond
    assert stopping[trip_cycle:].all() and len(records) - trip_cycle == 1 + RAMP + 1
    assert_safe_stop(log, "speed_limit", lambda frames: 0, len(records) + RAMP + 50)


def test_persistent_absurd_readings_trip_and_single_glitches_are_ignored(tmp_path):
    out, log = hil_run(tmp_path, "--duration", "3", "--set", "faults.encoder_glitch_rate=0.9", name="bad")
    assert out.returncode == 1, out.stderr
    assert_safe_stop(log, "encoder_timeout", lambda frames: 0, 10_000)
    out, log = hil_run(tmp_path, "--duration", "2", "--set", "faults.encoder_glitch_rate=0.01", name="ok")
    assert out.returncode == 0, out.stderr
    records = read_log(log).records
    assert np.count_nonzero((records["flags"] & FLAG_STOPPING) == 0) == 2000
    assert records["missed"].max() < MISSED_TRIP
    step = np.abs(np.diff(records["q"], axis=0)).max()
    assert step < CONFIG["safety"]["absurd_speed_rad_s"] * CONFIG["loop"]["period_s"]


def test_garbage_and_error_frames_are_counted_and_ignored(tmp_path):
    out, log = hil_run(tmp_path, "--duration", "2", "--set", "faults.malformed_rate=0.05",
                       "--set", "faults.error_frame_rate=0.02")
    assert out.returncode == 0, out.stderr
    data = read_log(log)
    ignored = data.summary["frames_ignored"]
    assert ignored["malformed"] + ignored["unknown"] > 0
    assert ignored["error_frames"] > 0
    assert np.count_nonzero((data.records["flags"] & FLAG_STOPPING) == 0) == 2000
    error_frames = np.count_nonzero(data.frames["flags"] & 1)
    assert error_frames == ignored["error_frames"]


def test_consecutive_overruns_trip(tmp_path):
    out, log = hil_run(tmp_path, "--duration", "2", "--pacing", "realtime",
                       "--set", "loop.period_s=0.00002", "--set", "loop.recv_timeout_s=0.00001",
                       "--set", "loop.startup_timeout_s=5")
    assert out.returncode == 1, out.stdout + out.stderr
    data = read_log(log)
    assert "overruns" in [e["kind"] for e in data.events]
    assert data.records["overruns"].sum() >= CONFIG["loop"]["overruns_trip"]
    assert_safe_stop(log, "overruns", lambda frames: 0, 10**6)


def test_sigterm_stops_orderly_with_exit_143(tmp_path):
    log = tmp_path / "term.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "run", "--controller", "pid", "--no-progress", "--duration", "600",
         "--log", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 200_000):
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    data = read_log(log)
    assert data.complete
    assert "signal" in [e["kind"] for e in data.events]
    assert 0 < np.count_nonzero((data.records["flags"] & FLAG_STOPPING) == 0) < 600_000
    frames = data.frames
    for node_rpdo in RPDO:
        last = frames[frames_of(frames, node_rpdo, DIR_TX)[-1]]
        assert rpdo_torque(last) == 0 and rpdo_controlword(last) == p.CW_DISABLE_VOLTAGE
    assert data.summary["exit_code"] == 128 + signal.SIGTERM


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("setpriv") is None,
                    reason="needs root to drop to an unprivileged user with setpriv")
def test_require_rt_refuses_cleanly_without_privileges(tmp_path):
    os.chmod(tmp_path, 0o777)
    log = tmp_path / "never.mcap"
    out = subprocess.run(
        ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-m", "hil.cli",
         "run", "--pacing", "realtime", "--require-rt", "--duration", "1", "--no-progress",
         "--log", str(log)],
        capture_output=True, text=True, timeout=60, cwd=Path(__file__).resolve().parent.parent,
    )
    assert out.returncode == 2, out.stderr
    assert "FAIL sched_fifo" in out.stderr
    assert "refusing to start" in out.stderr
    assert "Traceback" not in out.stderr
    assert not log.exists()
