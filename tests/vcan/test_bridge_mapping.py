"""Issue 17 on a real bus: `hil emulate`'s drives power up with their own PDO mapping
(emulator.*_map), so `hil run` over vcan0 works only because it maps them at bring-up; with
the mapping only checked it stops at bring-up, exit 1, naming the object, before any SYNC."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from candump import Candump
from procs import Emulator, inspect, start_bridge

pytestmark = pytest.mark.vcan


def test_the_bridge_runs_against_factory_mapped_drives_because_it_maps_them(tmp_path: Path) -> None:
    log = tmp_path / "mapped.mcap"
    with Candump(tmp_path / "bus.log") as dump, Emulator() as emu:
        bridge = start_bridge(log, 0.5)
        out, _ = bridge.communicate(timeout=600)
        emu.stop()
        capture = dump.stop()
    assert bridge.returncode == 0, out
    info = inspect(log)
    assert info["complete"] and info["exit_reason"] == "done"
    (start,) = [e for e in info["events"] if e["kind"] == "control_start"]
    q0 = json.loads(start["detail"])["q0_rad"]  # the right positions: the emulated arm powers up at 1 rad
    assert max(abs(q - 1.0) for q in q0) < 1e-3
    writes = [(m.data[3], int.from_bytes(m.data[4:8], "little")) for m in capture
              if m.arbitration_id == 0x601 and m.data[0] & 0xE0 == 0x20 and m.data[1:3] == b"\x00\x1a"]
    # CiA 301's sequence on 0x1A00, seen by an independent candump: sub 0 = 0, the entries, sub 0 = 3
    assert writes == [(0, 0), (1, 0x60410010), (2, 0x60640020), (3, 0x60770010), (0, 3)]


def test_with_mapping_only_checked_it_stops_at_bring_up_naming_the_object(tmp_path: Path) -> None:
    log = tmp_path / "checked.mcap"
    with Emulator() as emu:
        bridge = start_bridge(log, 0.5, sets=["protocol.pdo_mapping=check"])
        out, _ = bridge.communicate(timeout=600)
        emu.stop()
    assert bridge.returncode == 1, out
    assert "node 1: PDO object 0x1600:1 reads 0x60710010, expected 0x60400010 (protocol.rpdo1_map[0])" in out
    info = inspect(log)
    assert info["cycles"] == 0 and info["exit_reason"].startswith("startup_failed")  # no control cycle ran
