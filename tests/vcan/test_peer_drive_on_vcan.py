"""The bridge against drives it did not write, as separate processes on vcan0: `hil run` and
`python -m drivers.peer402.serve` (CiA 402 on the canopen package's LocalNode; its heartbeat
goes through the kernel's broadcast manager). tests/test_peer_drive.py has the same drives
in-process on python-can's `virtual` interface."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from procs import BUS, Emulator, finish, inspect, set_args, start_bridge

pytestmark = pytest.mark.vcan

SAFETY_KINDS = {"safe_stop", "encoder_timeout", "heartbeat_lost", "drive_fault", "bus_off", "emcy"}


class PeerDrives(Emulator):
    """`python -m drivers.peer402.serve` in its own process; stop() as the emulator's."""

    READY = "peer402:"

    @staticmethod
    def command(sets: list[str]) -> list[str]:
        return [sys.executable, "-m", "drivers.peer402.serve", "--bus", BUS, *set_args(sets)]


def test_a_closed_loop_lockstep_run_maps_and_drives_the_canopen_drives(tmp_path: Path) -> None:
    log = tmp_path / "peer.mcap"
    with PeerDrives() as drives:
        out = finish(start_bridge(log, 1.0))
        rc, report = drives.stop()
    assert rc == 0 and report is not None, out
    info = inspect(log)
    assert (info["exit_reason"], info["cycles"], info["pacing"]) == ("done", 1000, "lockstep"), out
    assert not SAFETY_KINDS & {e["kind"] for e in info["events"]}, info["events"]
    assert min(info["max_abs_torque_nm"]) > 0  # the controller drove both joints
    assert report["syncs"] >= 1000
    final = [(d["nmt"], d["state"]) for d in report["drives"]]
    assert final == [("PRE-OPERATIONAL", "switch on disabled")] * 2


def test_a_sync_paced_realtime_run_checks_a_premapped_drive_and_completes(tmp_path: Path) -> None:
    """Real time at a rate User-Mode Linux sustains for these drives (20 Hz: canopen's Python
    per frame costs more there than the emulator's 50 Hz; torque off, overruns counted),
    pdo_mapping: check against drives that power up with the bridge's layout."""
    rate = ["loop.period_s=0.05", "loop.recv_timeout_s=0.04", "loop.overruns_trip=1000000"]
    mapped = ["emulator.tpdo1_map=[0x60410010,0x60640020,0x60770010]",
              "emulator.rpdo1_map=[0x60400010,0x60710010]"]
    log = tmp_path / "peer-rt.mcap"
    with PeerDrives([*rate, *mapped]) as drives:
        out = finish(start_bridge(log, 5.0, pacing="realtime", sets=[*rate, "protocol.pdo_mapping=check"],
                                  extra=["--torque-off"]))
        rc, report = drives.stop()
    assert rc == 0 and report is not None, out
    info = inspect(log)
    assert (info["exit_reason"], info["cycles"], info["pacing"]) == ("done", 100, "realtime"), out
    assert report["syncs"] >= 100
