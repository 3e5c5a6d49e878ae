"""Two things a real bus does that an embedded one cannot: another master on it, and the
interface going away under the bridge.

- A second `hil run` against a bus where a `hil run` is in progress listens first and
  refuses (exit 1, one line, no log), and the first run ends `done`.
- `ip link set vcan0 down` mid-run: a `bus_down` safe stop, the summary's cycles equal to
  the log's control records, the stop ramp's records continuing k after them.
"""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import can
import numpy as np
import pytest
from procs import BUS, SLOW_BUS_SETS, Emulator, hil, inspect, start_bridge, wait_for_control

from hil.log.mcapio import read_log
from hil.log.record import FLAG_STOPPING

pytestmark = pytest.mark.vcan

RPDO1_NODE1 = 0x201


def _finish(bridge: subprocess.Popen[str], timeout_s: float = 600) -> str:
    try:
        out, _ = bridge.communicate(timeout=timeout_s)
    finally:
        if bridge.poll() is None:
            bridge.kill()
    return out


def _wait_for_torque_frames(bridge: subprocess.Popen[str], frames: int = 5, timeout_s: float = 120.0) -> None:
    """Block until the bridge sends torque frames (any controlword): its loop is running."""
    with can.Bus(interface="socketcan", channel="vcan0",
                 can_filters=[{"can_id": RPDO1_NODE1, "can_mask": 0x7FF, "extended": False}]) as bus:
        deadline = time.monotonic() + timeout_s
        seen = 0
        while seen < frames:
            assert time.monotonic() < deadline and bridge.poll() is None, _finish(bridge)
            if bus.recv(1.0) is not None:
                seen += 1


def test_a_second_hil_run_refuses_the_bus_the_first_one_drives(tmp_path: Path) -> None:
    rate = ["loop.period_s=0.02", "loop.recv_timeout_s=0.015", "loop.overruns_trip=1000000"]
    # UML's one CPU starts the second Python for seconds: the first run's frames may then miss
    # their window for many cycles in a row (torque off: nothing is controlled meanwhile)
    patient = ["loop.missed_frames_trip=10000"]
    first_log, second_log = tmp_path / "first.mcap", tmp_path / "second.mcap"
    with Emulator(rate) as emu:
        first = start_bridge(first_log, 30.0, pacing="realtime", sets=[*rate, *patient],
                             extra=["--torque-off"])
        _wait_for_torque_frames(first)
        args = hil("run", "--bus", BUS, "--duration", "1", "--log", str(second_log), "--no-progress",
                   *[a for s in SLOW_BUS_SETS for a in ("--set", s)])
        second = subprocess.run(args, capture_output=True, text=True, timeout=300)
        assert first.poll() is None, f"the first run ended before the second had listened: {_finish(first)}"
        out = _finish(first)
        emu.stop()
    assert second.returncode == 1, second.stderr
    last = second.stderr.splitlines()[-1]
    assert re.fullmatch(r"hil run: another master owns the bus: .* in 0\.15 s; nothing was sent", last), last
    # what was seen, in the order first seen: the first run's SYNC, heartbeat and torque frames
    for seen in ("SYNC 0x080 seen", "heartbeat 0x77F of node 127, not a drive seen", "RPDO1 0x201 to node 1"):
        assert seen in last, last
    assert second.stdout == "" and not second_log.exists()
    assert first.returncode == 0, out
    info = inspect(first_log)
    assert info["exit_reason"] == "done" and info["cycles"] == 1500
    assert "emcy" not in [e["kind"] for e in info["events"]]


def test_vcan0_going_down_mid_run_is_a_bus_down_stop_with_the_right_cycle_numbers(tmp_path: Path) -> None:
    log = tmp_path / "down.mcap"
    with Emulator() as emu:
        bridge = start_bridge(log, duration_s=600.0)
        try:
            wait_for_control(bridge)
            subprocess.run(["ip", "link", "set", "vcan0", "down"], check=True)
            out = _finish(bridge)
        finally:
            subprocess.run(["ip", "link", "set", "vcan0", "up"], check=True)
        emu.kill()
    assert bridge.returncode == 1, out
    info = inspect(log)
    assert info["complete"]
    assert info["exit_reason"].startswith("bus_down: "), info["exit_reason"]
    assert "(ENETDOWN)" in info["exit_reason"]
    rec = read_log(log).records
    stopping = (rec["flags"] & FLAG_STOPPING) != 0
    cycles = info["cycles"]
    assert cycles > 0 and int(np.count_nonzero(~stopping)) == cycles
    assert read_log(log).summary["cycles"] == cycles
    ramp = 20  # configs/default.yaml loop.stop_ramp_cycles
    assert rec["k"].tolist() == list(range(cycles + 1 + ramp + 1))   # the ramp continues k
    events = {e["kind"]: e for e in info["events"]}
    assert events["bus_down"]["t"] == pytest.approx((cycles + 1) * 0.001, abs=1e-9)
    assert events["safe_stop"]["detail"].startswith(f"after cycle {cycles}:")
