"""hil/runtime/safety.py in a run: every safety trip, driven by the emulator's fault injection or
plant scenario (or a destabilising gain), ends in a safe stop.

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

from configs import load as load_config
from drivers import cia402, protocol
from drivers.frames import DIR_RX, DIR_TX
from hil.log.mcapio import read_log
from hil.log.record import FLAG_STOPPING
from hil.runtime.safety import SafetyLimits, SafetyMonitor

CONFIG = load_config()
RAMP = CONFIG.loop.stop_ramp_cycles
MISSED_TRIP = CONFIG.loop.missed_frames_trip
T0 = CONFIG.loop.period_s
CLAMP = np.array(CONFIG.safety.torque_limit_nm)
SYNC, NMT = 0x080, 0x000
TPDO = (0x181, 0x182)
RPDO = (0x201, 0x202)
EMCY = (0x081, 0x082)
HEARTBEAT = (0x701, 0x702)
# An arm pushed away trips tracking_error (or torque_saturated) long before it reaches a joint
# or speed limit; the tests of those limits switch these two off.
LIMITS_ONLY = ("--set", "safety.tracking_error_trip_rad=[.inf, .inf]",
               "--set", "safety.saturation_trip_s=100")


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
        assert rpdo_controlword(last_rpdo) == cia402.CW_DISABLE_VOLTAGE
        tpdos = frames_of(frames, node_tpdo, DIR_RX)
        if len(tpdos) and tpdos[-1] > start:  # a silent drive says nothing more
            status = tpdo_statusword(frames[tpdos[-1]])
            stopped = (cia402.state_of(status) is cia402.SWITCH_ON_DISABLED
                       or cia402.state_of(status) is cia402.FAULT)
            assert stopped, hex(status)
    nmt = frames[frames_of(frames, NMT, DIR_TX)[-1]]
    assert bytes(nmt["data"][:2]) == bytes((protocol.NMT_PRE_OPERATIONAL, 0))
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
    timeout_cycles = round(CONFIG.protocol.heartbeat_timeout_ms * 1e-3 / CONFIG.loop.period_s)
    assert_safe_stop(log, "heartbeat_lost", last_rx(HEARTBEAT), timeout_cycles + 1 + RAMP + 2)


def _beyond(limit: float, joint: int):
    scale = protocol.JointScaling.from_config(CONFIG.joints[joint])

    def check(frame) -> bool:
        position = int(np.frombuffer(frame["data"][2:6].tobytes(), dtype="<i4")[0])
        return scale.counts_to_rad(position) > limit
    return check


def test_position_limit_trips_when_pushed_beyond_the_torque_limit(tmp_path):
    push = "plant.disturbance=[{joint: 2, kind: pulse, start_s: 0.5, duration_s: 5, amplitude_nm: 80}]"
    out, log = hil_run(tmp_path, "--duration", "4", "--set", push, *LIMITS_ONLY)
    assert out.returncode == 1, out.stderr
    limit = CONFIG.joints[1].position_limit_rad[1]
    assert_safe_stop(log, "position_limit", first_rx(TPDO[1], _beyond(limit, 1)), 1 + RAMP + 1)


def test_speed_limit_trips(tmp_path):
    push = "plant.disturbance=[{joint: 2, kind: pulse, start_s: 0.5, duration_s: 5, amplitude_nm: 200}]"
    out, log = hil_run(tmp_path, "--duration", "4", "--set", push, *LIMITS_ONLY)
    assert out.returncode == 1, out.stderr
    records = read_log(log).records
    stopping = (records["flags"] & FLAG_STOPPING) != 0
    trip_cycle = int(np.argmax(stopping))
    dq = np.diff(records["q"][: trip_cycle + 1, 1]) / CONFIG.loop.period_s
    limit = CONFIG.joints[1].speed_limit_rad_s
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
    assert step < CONFIG.safety.absurd_speed_rad_s * CONFIG.loop.period_s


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
    assert data.records["overruns"].sum() >= CONFIG.loop.overruns_trip
    assert_safe_stop(log, "overruns", lambda frames: 0, 10**6)


def sync_of_cycle(records: np.ndarray, k: int):
    """The SYNC frame of control cycle k: records and frames share the loop's monotonic clock."""
    def find(frames):
        syncs = frames_of(frames, SYNC, DIR_TX)
        return int(syncs[np.searchsorted(frames["t_ns"][syncs], records["mono_ns"][k])])
    return find


def trip_cycle(records: np.ndarray) -> int:
    """The cycle that tripped: the first one logged as stopping."""
    return int(np.argmax((records["flags"] & FLAG_STOPPING) != 0))


def tripped_joint(detail: str) -> int:
    """The joint index a control trip's detail names ("joint 2: ..." -> 1)."""
    return int(detail.split(":")[0].removeprefix("joint ")) - 1


def replayed_trip(records: np.ndarray, *sets: str):
    """(cycle, trip) of a fresh SafetyMonitor fed the logged cycles as the loop feeds it: the
    tracking error, the controller's wish and the torque in force (sent the cycle before)."""
    monitor = SafetyMonitor(SafetyLimits.of(load_config(sets=list(sets))))
    monitor.reset_control()
    e, want = records["e"].tolist(), records["tau_ctrl"].tolist()
    sent = [[0.0, 0.0], *records["tau_cmd"].tolist()]
    for k in range(trip_cycle(records) + 1):
        trip = monitor.check_control(*e[k], *want[k], *sent[k])
        if trip is not None:
            return k, trip
    return None


def test_blocked_arm_trips_torque_saturated_within_half_a_second_of_the_clamp(tmp_path):
    """An arm that cannot move (infinite payload) while the reference leaves: the wish sits at
    the clamp. The growing tracking error would trip first, so its bound is off here."""
    no_tracking = "safety.tracking_error_trip_rad=[.inf, .inf]"
    out, log = hil_run(tmp_path, "--duration", "2", "--set", "plant.payload_kg=.inf", "--set", no_tracking)
    assert out.returncode == 1, out.stderr
    data = read_log(log)
    records = data.records
    assert np.ptp(records["q"], axis=0).max() < 1e-4              # it really did not move
    k_trip = trip_cycle(records)
    at_clamp = np.abs(records["tau_ctrl"][:k_trip]) >= CLAMP
    first_clamp = int(np.argmax(at_clamp.any(axis=1)))
    zero_for_good = int(np.flatnonzero((records["tau_cmd"] != 0).any(axis=1))[-1]) + 1
    assert (zero_for_good - first_clamp) * T0 <= 0.5              # robot time from the clamp to zero torque
    # tripped on the 250th cycle at the clamp (the tripping cycle logs no wish: 249 are seen)
    joint = tripped_joint(next(e["detail"] for e in data.events if e["kind"] == "torque_saturated"))
    held = round(CONFIG.safety.saturation_trip_s / T0)
    assert at_clamp[k_trip - held + 1:, joint].all() and not at_clamp[k_trip - held, joint]
    assert_safe_stop(log, "torque_saturated", sync_of_cycle(records, first_clamp), round(0.5 / T0))


def test_tracking_error_trips_on_the_first_cycle_beyond_its_bound(tmp_path):
    bound = "safety.tracking_error_trip_rad=[1e-4, 1e-4]"   # PID's default run reaches 0.46 mrad
    out, log = hil_run(tmp_path, "--duration", "2", "--set", bound)
    assert out.returncode == 1, out.stderr
    records = read_log(log).records
    k_trip = trip_cycle(records)
    error = np.abs(records["e"]).max(axis=1)
    assert error[:k_trip].max() <= 1e-4 < error[k_trip]
    assert replayed_trip(records, bound)[0] == k_trip
    assert_safe_stop(log, "tracking_error", sync_of_cycle(records, k_trip), RAMP + 1)


@pytest.mark.parametrize(
    ("gain", "others_off"),
    [
        # kd 10x the tuned value: a 14 Hz limit cycle, the wish bang-bang at the clamp, the torque
        # in force a slew-limited triangle of about ±65 N·m, |e| < 4 mrad: only this trip sees it
        ("controller.pid.kd=[2585, 1430]", []),
        # kp 10x: a 4.7 Hz bang-bang at the clamp with ±70 mrad; the tracking error would trip
        # first (0.3 s), so it and the saturation trip are off here
        ("controller.pid.kp=[163890, 87810]",
         ["safety.tracking_error_trip_rad=[.inf, .inf]", "safety.saturation_trip_s=100"]),
    ],
)
def test_a_destabilising_gain_trips_oscillation_within_a_second(tmp_path, gain, others_off):
    sets = [gain, *others_off]
    out, log = hil_run(tmp_path, "--duration", "3", *(a for s in sets for a in ("--set", s)))
    assert out.returncode == 1, out.stderr
    records = read_log(log).records
    k_trip = trip_cycle(records)
    cycle, trip = replayed_trip(records, *sets)
    assert (cycle, trip.kind) == (k_trip, "oscillation")      # no other trip came first
    # a real limit cycle: the tripping joint's wish at the clamp most of the time, its torque in
    # force through both ±half the clamp, the trip within a second of the first such swing
    joint = tripped_joint(trip.detail)
    clamp = CLAMP[joint]
    torque = records["tau_cmd"][:k_trip, joint]
    first_swing = int(np.argmax(np.abs(torque) >= 0.5 * clamp))
    assert (k_trip - first_swing) * T0 < 1.0
    assert torque[first_swing:].max() >= 0.5 * clamp and torque[first_swing:].min() <= -0.5 * clamp
    assert np.mean(np.abs(records["tau_ctrl"][first_swing:k_trip, joint]) >= clamp) > 0.5
    assert_safe_stop(log, "oscillation", sync_of_cycle(records, k_trip), RAMP + 1)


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
        assert rpdo_torque(last) == 0 and rpdo_controlword(last) == cia402.CW_DISABLE_VOLTAGE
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
