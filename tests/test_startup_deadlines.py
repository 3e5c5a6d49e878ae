"""drivers/canopen_startup.py and hil/runtime/run.py: every start-up bound is seconds
(loop.startup_timeout_s), never a count of cycles: a cycle that waits out a long receive window
(1 s in User-Mode Linux) must not stretch a 60 s bound into 60 000 cycles, about 17 hours.

The cyclic steps run on a clock they are given: here a fake one that a cycle advances by its
receive window, so the counts are exact. The waits without SYNC (boot-up, SDO) are monotonic;
a bus where nobody answers ends them with the frames counted.
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest
from virtual_drives import emulated_drives

from configs import load as load_config
from drivers import cia402, protocol
from drivers.canopen_master import DriveLink
from drivers.canopen_startup import (
    DriveParameters,
    StartupError,
    configure_drives,
    enable_drives,
    start_operation,
)
from drivers.frames import DIR_TX
from hil.log.mcapio import read_log
from hil.runtime.run import run

IDS = protocol.ProtocolIds()
PARAMS = DriveParameters(period_s=1e-3, producer_heartbeat_ms=100, consumer_heartbeat_ms=50,
                         abort_connection_option=2)
JOINTS = [protocol.JointScaling(8192, 50.0, 1, 0, 40.0, 2500)] * 2


class SlowCycles:
    """Idle cycles on a fake clock: each costs `window_s` (drives that never answer make a
    cycle wait out its whole receive window)."""

    def __init__(self, window_s: float) -> None:
        self.now = 0.0
        self.window_s = window_s
        self.cycles: list[int] = []

    def clock(self) -> float:
        return self.now

    def idle(self, controlword: int) -> None:
        self.cycles.append(controlword)
        self.now += self.window_s


def test_drives_that_never_go_operational_end_the_start_up_after_the_seconds_not_the_cycles() -> None:
    link = DriveLink(can.Bus(interface="virtual", channel="deadline-op"), IDS)
    fake = SlowCycles(1.0)
    with pytest.raises(StartupError, match=r"^node\(s\) \[1, 2\] did not report operational within 60 s"):
        start_operation(link, fake.idle, 60.0, fake.clock)
    assert len(fake.cycles) == 60 and fake.now == 60.0
    link.bus.shutdown()


def test_drives_that_never_enable_end_each_step_after_its_seconds() -> None:
    link = DriveLink(can.Bus(interface="virtual", channel="deadline-enable"), IDS)
    fake = SlowCycles(0.25)
    with pytest.raises(StartupError, match=r"did not reach 'ready to switch on' within 2 s"):
        enable_drives(link, fake.idle, 2.0, fake.clock)
    # one shutdown to start the sequence, then 2 s of 0.25 s cycles
    assert fake.cycles == [cia402.CW_SHUTDOWN] * (1 + 8)
    link.bus.shutdown()


class BootsButNeverAnswersSdo(can.BusABC):
    """Drives that answer NMT reset communication with their boot-up, then nothing."""

    def __init__(self) -> None:
        super().__init__(channel="mute")
        self.sent: list[int] = []
        self.queue: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg.arbitration_id)
        if msg.arbitration_id == IDS.nmt_id:
            self.queue += [can.Message(arbitration_id=IDS.heartbeat(n), data=b"\x00", is_extended_id=False)
                           for n in IDS.nodes]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop(0) if self.queue else None), False


def test_an_sdo_that_never_answers_ends_the_configuration_at_its_deadline() -> None:
    bus = BootsButNeverAnswersSdo()
    link = DriveLink(bus, IDS)
    with pytest.raises(StartupError, match=r"^node 1: no SDO response to 0x1018:1 \(1 try\)$"):
        configure_drives(link, JOINTS, PARAMS, 0.2)
    # the first transfer waited out the bound (no time left for a retry), then aborted it
    assert bus.sent == [IDS.nmt_id, IDS.sdo_request(1), IDS.sdo_request(1)]
    assert link.sdo_deadline is None


def test_a_run_whose_drives_go_silent_after_nmt_start_fails_its_start_up_in_seconds(tmp_path: Path) -> None:
    """Drives on another bus (python-can `virtual`, `hil emulate`'s serve loop) that boot and
    answer SDO, then lose their cable with the first SYNC: with a 0.2 s receive window, the
    old bound of 500 cycles would have taken 100 s of each step; in seconds it is over after
    a handful of SYNCs, a startup_failed stop."""
    sets = ["bus.interface=virtual", "bus.channel=t_deadline", "loop.recv_timeout_s=0.2",
            "loop.startup_timeout_s=0.5", "loop.stop_ramp_cycles=0", "loop.progress=false",
            "log.raw_frames=true", "faults.silence_at_s=0.001"]
    with emulated_drives("t_deadline", sets):
        summary = run(load_config(None, [*sets, f"log.path={tmp_path / 'silent.mcap'}"]))
    assert summary["exit_code"] == 1
    assert summary["exit_reason"].startswith("startup_failed: drives did not reach 'ready to switch on' "
                                             "within 0.5 s")
    frames = read_log(tmp_path / "silent.mcap").frames
    syncs = int(np.count_nonzero((frames["can_id"] == IDS.sync_id) & (frames["direction"] == DIR_TX)))
    # each SYNC of the bring-up waits 0.2 s for frames that never come: 0.5 s holds at most
    # 4 of them per step (2 steps), plus the safe stop's 1 + 4
    assert syncs <= 2 * 4 + 5
