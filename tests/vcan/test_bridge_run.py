"""A complete run with `hil emulate` and `hil run` as separate processes over vcan0.

One run (module fixture) is witnessed three ways: the bridge's own log, the kernel's
receive lists while it runs, and an independent candump of the whole bus.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import can
import pytest
from candump import Candump
from dbc import decoder, is_slice, split
from procs import PERIOD_S, Emulator, export_candump, inspect, start_bridge, wait_for_control
from rcvlist import receive_list

pytestmark = pytest.mark.vcan

DURATION_S = 2.0  # robot time; lockstep, so wall time is whatever the bus takes
DRIVE_TO_MASTER = {0x181, 0x182, 0x081, 0x082, 0x581, 0x582, 0x701, 0x702}
SAFETY_KINDS = {"safe_stop", "encoder_timeout", "heartbeat_lost", "drive_fault", "bus_off", "emcy"}


@dataclass
class Run:
    rc: int
    output: str
    log: Path
    info: dict
    capture: list[can.Message]
    filtered: dict[str, list[tuple[int, int, int]]]
    take_all: dict[str, list[tuple[int, int, int]]]
    emulator_rc: int
    emulator_stats: dict | None


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    d = tmp_path_factory.mktemp("complete")
    log = d / "run.mcap"
    with Candump(d / "bus.log") as dump, Emulator() as emu:
        bridge = start_bridge(log, DURATION_S)
        try:
            wait_for_control(bridge)
            filtered, take_all = receive_list("rcvlist_fil"), receive_list("rcvlist_all")
            out, _ = bridge.communicate(timeout=600)
        finally:
            if bridge.poll() is None:
                bridge.kill()
        emu_rc, stats = emu.stop()
        capture = dump.stop()
    return Run(bridge.returncode, out, log, inspect(log), capture, filtered, take_all, emu_rc, stats)


def test_run_completes_and_its_log_is_whole(run: Run) -> None:
    assert run.rc == 0, run.output
    info = run.info
    assert info["complete"] and info["pacing"] == "lockstep"
    assert info["cycles"] == round(DURATION_S / PERIOD_S)
    assert info["missed_frames"] == 0 and info["dropped_records"] == 0 and info["dropped_frames"] == 0
    kinds = [e["kind"] for e in info["events"]]
    assert {"drives_operational", "drives_enabled", "control_start"} <= set(kinds)
    assert not SAFETY_KINDS & set(kinds), info["events"]
    assert info["max_abs_torque_nm"][0] > 0  # the controller did drive the arm
    assert run.emulator_rc == 128 + 15  # SIGTERM


def test_bridge_receives_through_kernel_filters(run: Run) -> None:
    """The bridge's socket filters in the kernel: only drive->master ids, exact masks."""
    bridge = [s for s, fl in run.filtered.items() if {0x181, 0x182} <= {i for i, _, _ in fl}]
    assert len(bridge) == 1, run.filtered
    filters = run.filtered[bridge[0]]
    assert {i for i, _, _ in filters} <= DRIVE_TO_MASTER
    assert all(mask & 0x7FF == 0x7FF for _, mask, _ in filters)
    assert sum(matches for i, _, matches in filters if i in (0x181, 0x182)) > 0  # the kernel delivered them
    assert bridge[0] not in run.take_all


def test_candump_of_the_bus_decodes_to_the_logged_frames(run: Run, tmp_path: Path) -> None:
    decode = decoder()
    logged = export_candump(run.log, tmp_path / "export.log")
    log_tx, log_rx = split(logged)
    bus_tx, bus_rx = split(run.capture)
    assert len(log_tx) > 2 * run.info["cycles"]  # SYNC and torque frames, every cycle
    # everything the master sent is the bridge's: the same frames, in the same order
    assert [decode(m) for m in log_tx] == [decode(m) for m in bus_tx]
    # the bridge heard the drives from its start to its end: one unbroken stretch of the bus
    assert is_slice([decode(m) for m in log_rx], [decode(m) for m in bus_rx])
    assert len(log_rx) >= 2 * run.info["cycles"]
    # and the comparison is of decoded signals: the DBC knows the encoder frames
    assert all(isinstance(decode(m)[1], dict) for m in bus_rx if m.arbitration_id in (0x181, 0x182))



def test_sync_paced_realtime_run_completes(tmp_path: Path) -> None:
    """Real-time pacing (the drives follow the bridge's SYNCs in wall time) at a rate UML's
    slow system calls sustain: 50 Hz, torque off (the controllers are tuned for T0 = 1 ms),
    overruns and encoder frames that miss their window counted but not tripped on (timing is
    not what this lane checks: on a slow moment of the host, UML's emulator once missed 5
    windows in a row, which tripped encoder_timeout)."""
    rate = ["loop.period_s=0.02", "loop.recv_timeout_s=0.015", "loop.overruns_trip=1000000",
            "loop.missed_frames_trip=1000"]
    log = tmp_path / "rt.mcap"
    with Emulator(rate) as emu:
        bridge = start_bridge(log, 4.0, pacing="realtime", sets=[*rate], extra=["--torque-off"])
        out, _ = bridge.communicate(timeout=300)
        _, stats = emu.stop()
    assert bridge.returncode == 0, out
    info = inspect(log)
    assert info["complete"] and info["pacing"] == "realtime" and info["exit_reason"] == "done"
    assert info["cycles"] == 200
    assert stats is not None and stats["syncs"] >= 200
