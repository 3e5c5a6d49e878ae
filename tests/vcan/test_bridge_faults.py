"""Faults across the process boundary: a peer killed, garbage and error frames on vcan0."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import can
import pytest
from procs import Emulator, finish, inspect, start_bridge, wait_for_control

from drivers.bus import drop_queued_frames
from hil.log.mcapio import read_log

pytestmark = pytest.mark.vcan

MISSED_FRAMES_TRIP = 5  # configs/default.yaml loop.missed_frames_trip
EMCY = {0x081, 0x082}
TORQUE_OFF_STATES = {"fault", "switch on disabled", "ready to switch on", "switched on", "not ready"}


def frames_ignored(log: Path) -> dict[str, int]:
    """The bridge's counts of frames it ignored, by reason, from the log's final summary."""
    summary = read_log(log).summary
    assert summary is not None, "the log has no final summary"
    return summary["frames_ignored"]


def test_emulator_killed_midrun_bridge_safe_stops(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    with Emulator() as emu:
        bridge = start_bridge(log, duration_s=600.0)
        wait_for_control(bridge)
        emu.kill()
        out = finish(bridge)
    assert bridge.returncode == 1, out
    info = inspect(log)
    assert info["complete"], "the log must be closed properly after a safe stop"
    kinds = [e["kind"] for e in info["events"]]
    assert "safe_stop" in kinds, info["events"]
    # the trip came after exactly the stated number of silent cycles
    trip = next(e for e in info["events"] if e["kind"] == "encoder_timeout")
    assert f"no encoder frame for {MISSED_FRAMES_TRIP} cycles" in trip["detail"], trip
    assert max(info["missed_frames_per_node"]) <= MISSED_FRAMES_TRIP
    assert info["cycles"] < 600 / 0.001


def test_bridge_killed_drives_take_their_torque_off(tmp_path: Path) -> None:
    """kill -9 of the master: the drives' communication-loss reaction (0x6007) disables them."""
    with Emulator() as emu, can.Bus(interface="socketcan", channel="vcan0", can_filters=[
            {"can_id": i, "can_mask": 0x7FF, "extended": False} for i in EMCY]) as listener:
        drop_queued_frames(listener)   # frames from before its filter was installed
        bridge = start_bridge(tmp_path / "run.mcap", duration_s=600.0)
        wait_for_control(bridge)
        bridge.send_signal(signal.SIGKILL)
        finish(bridge)
        emcy: set[int] = set()
        deadline = time.monotonic() + 30
        while emcy != EMCY and time.monotonic() < deadline:
            msg = listener.recv(1.0)
            if msg is not None:
                emcy.add(msg.arbitration_id)
        rc, stats = emu.stop()
    assert emcy == EMCY, "each drive must signal the communication loss with an EMCY frame"
    assert rc == 128 + signal.SIGTERM
    assert stats is not None, "hil emulate must print its final JSON line"
    drives = {d["node"]: d for d in stats["drives"]}
    assert set(drives) == {1, 2}
    for d in drives.values():
        assert d["state"] in TORQUE_OFF_STATES, d
        assert d["torque_actual"] == 0, d


def test_garbage_and_error_frames_are_ignored_and_counted(tmp_path: Path) -> None:
    """cangen on the same bus: frames outside the bridge's filters never reach it (kernel);
    frames inside them but malformed are counted and ignored; error frames are counted."""
    log = tmp_path / "run.mcap"
    n_short, n_unknown, n_err = 40, 40, 5
    cangen = ["cangen", "vcan0", "-g", "5"]
    with Emulator() as emu:
        bridge = start_bridge(log, duration_s=3.0)
        wait_for_control(bridge)
        gens = [
            # an encoder id with a 2-byte payload: passes the filter, must be counted as malformed
            subprocess.Popen([*cangen, "-I", "181", "-L", "2", "-D", "r", "-n", str(n_short)]),
            # ids nobody uses, standard and extended: dropped by the kernel filter
            subprocess.Popen([*cangen, "-I", "123", "-L", "r", "-n", str(n_unknown)]),
            subprocess.Popen([*cangen, "-e", "-I", "r", "-n", str(n_unknown)]),
        ]
        for _ in range(n_err):  # CAN_ERR_CRTL (controller warning): not fatal, counted
            subprocess.run(["cansend", "vcan0", "20000004#0004000000000000"], check=True)
        for g in gens:
            assert g.wait(120) == 0
        out = finish(bridge)
        emu.stop()
    assert bridge.returncode == 0, out
    info = inspect(log)
    assert info["complete"] and info["missed_frames"] == 0
    ignored = frames_ignored(log)
    assert ignored["malformed"] == n_short
    assert ignored["error_frames"] == n_err
    assert ignored["unknown"] == 0  # the kernel kept the unknown ids away


def test_bus_off_error_frame_safe_stops_the_bridge(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    with Emulator() as emu:
        bridge = start_bridge(log, duration_s=600.0)
        wait_for_control(bridge)
        subprocess.run(["cansend", "vcan0", "20000040#0000000000000000"], check=True)  # CAN_ERR_BUSOFF
        out = finish(bridge)
        emu.stop()
    assert bridge.returncode == 1, out
    info = inspect(log)
    assert info["complete"]
    assert "bus_off" in [e["kind"] for e in info["events"]], info["events"]
    assert frames_ignored(log)["error_frames"] >= 1
