"""`hil run`: the bus going away mid-run (`ip link set can0 down`, the adapter unplugged, the
socket closed, a transmit queue that never drains): a safe stop named `bus_down`, with the
cycle numbers right everywhere — the summary's cycles are the log's control records, the stop
ramp's records continue k after the last of them, the events are stamped at that k.

On the embedded bus through a real path: the sr800sim interface raises python-can's
CanOperationError with the errno SocketCAN gives (faults.bus_down_at_s: ENETDOWN; a closed
bus: EBADF). The vcan lane does the same with `ip link set vcan0 down`.
"""

from __future__ import annotations

import errno
from pathlib import Path

import can
import numpy as np
import pytest

from configs import load as load_config
from drivers import protocol
from drivers.canopen_master import DriveLink
from drivers.frames import DIR_TX
from drivers.sr800sim.bus import SR800SimBus
from hil.log.mcapio import read_log
from hil.log.record import FLAG_STOPPING
from hil.runtime.run import run

SYNC = 0x080
IDS = protocol.ProtocolIds()


def test_the_interface_going_down_mid_run_is_bus_down_with_the_right_cycle_numbers(tmp_path: Path) -> None:
    log = tmp_path / "down.mcap"
    config = load_config(None, ["controller.kind=pid", "loop.duration_s=2", "faults.bus_down_at_s=1.0",
                                f"log.path={log}", "loop.progress=false", "log.raw_frames=true"])
    summary = run(config)
    assert summary["exit_code"] == 1
    assert summary["exit_reason"] == ("bus_down: cannot receive: sr800sim: Network is down "
                                      "(faults.bus_down_at_s) (ENETDOWN)")
    data = read_log(log)
    rec = data.records
    stopping = (rec["flags"] & FLAG_STOPPING) != 0
    cycles = summary["cycles"]
    ramp = config.loop.stop_ramp_cycles
    # the control records, then the cycle that saw the bus gone, then the whole ramp: one k each
    assert rec["k"].tolist() == list(range(cycles + 1 + ramp + 1))
    assert int(np.count_nonzero(~stopping)) == cycles and stopping[cycles:].all()
    assert data.summary["cycles"] == cycles
    # the SYNC the 1000th emulated period starts with went out; nothing after it did
    tx = data.frames[data.frames["direction"] == DIR_TX]
    assert int(np.count_nonzero(tx["can_id"] == SYNC)) == 1000
    assert tx["can_id"][-1] == SYNC
    events = {e["kind"]: e for e in data.events}
    t_stop = (cycles + 1) * config.loop.period_s
    assert events["bus_down"]["t"] == events["safe_stop"]["t"] == pytest.approx(t_stop, abs=1e-9)
    assert events["safe_stop"]["detail"].startswith(f"after cycle {cycles}:")
    assert summary["frames_ignored"]["send_errors"] > 0


class _Failing(can.BusABC):
    """A bus whose every send raises as a full SocketCAN transmit queue does."""

    def __init__(self) -> None:
        super().__init__(channel="failing")
        self.ok = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self.ok:
            raise can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False


def test_enobufs_is_the_bus_lost_only_once_it_outlasts_the_grace() -> None:
    bus = _Failing()
    patient = DriveLink(bus, IDS, send_grace_s=3600.0)
    for _ in range(50):
        assert not patient.send_sync()
    assert patient.bus_down is None and patient.counters.send_errors == 50
    bus.ok = True
    assert patient.send_sync()            # the queue drained: the run of errors is over
    bus.ok = False
    strict = DriveLink(bus, IDS, send_grace_s=0.0)
    assert not strict.send_sync() and strict.bus_down is None   # the first error starts the run
    assert not strict.send_sync()
    assert strict.bus_down.startswith("send failing for ")
    assert strict.bus_down.endswith(": Failed to transmit: No buffer space available (ENOBUFS)")


def test_a_closed_bus_is_down_at_once_and_the_cycle_does_not_wait() -> None:
    bus = SR800SimBus(config=load_config(None))
    link = DriveLink(bus, IDS)
    bus.shutdown()
    assert not link.send_sync()   # its drain found the socket closed, then its send did
    assert link.bus_down == "cannot receive: sr800sim: bus is shut down (EBADF)"
    assert link.counters.send_errors == 1
    assert link.collect(3600.0) == 0   # nothing can come: no wait
    assert not link.wait_for(lambda: False, 3600.0)
