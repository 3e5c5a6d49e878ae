"""drivers/busowner.py through `hil run` and `hil doctor`: a second master on the bus: before it
sends anything, the bridge listens, and refuses (exit 1, one line, no frame sent, no log file)
when it hears another master's SYNC, heartbeat, NMT, RPDO or SDO, or drives already
operational.

The other master here is the `canopen` package's Network on python-can's `virtual`
interface (a third-party master), and `hil emulate`'s drives left operational by a master
that died; the embedded emulator's own bus passes without a wait and without losing a frame.
The vcan lane runs a second `hil run` against a running one.
"""

from __future__ import annotations

import re
from pathlib import Path

import can
import canopen
import pytest
from virtual_drives import emulated_drives

from configs import load as load_config
from drivers import protocol
from drivers.busowner import BusOwned, listen_window_s, tally, verdict
from drivers.sr800sim.bus import SR800SimBus
from hil.runtime.doctor import Probes, check_bus_free
from hil.runtime.run import assemble, ensure_bus_free, run

IDS = protocol.ProtocolIds()
QUIET = ["loop.progress=false", "loop.duration_s=0.5"]


def frame(cob: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def test_what_counts_as_another_master_and_the_line_that_names_it() -> None:
    frames = [frame(0x080, b"\x01"), frame(0x080, b"\x02"), frame(0x77F, b"\x05"),
              frame(0x701, b"\x7f"), frame(0x702, b"\x05"), frame(0x201, bytes(4)), frame(0x602, bytes(8)),
              frame(0x000, b"\x81\x00"), frame(0x181, bytes(8)), frame(0x701, b"\x00"),
              can.Message(arbitration_id=0x080, is_extended_id=True)]
    seen = tally(frames, IDS)
    assert seen == {"SYNC 0x080": 2, "heartbeat 0x77F of node 127, not a drive": 1,
                    "node 2 operational (heartbeat 0x702)": 1, "RPDO1 0x201 to node 1": 1,
                    "SDO request 0x602 to node 2": 1, "NMT 0x000": 1}
    assert verdict({"SYNC 0x080": 12}, 0.15) == ("another master owns the bus: SYNC 0x080 seen 12 times "
                                                 "in 0.15 s; nothing was sent")
    # drives in boot-up or pre-operational, and their encoder frames, are no master's sign
    assert tally([frame(0x701, b"\x00"), frame(0x702, b"\x7f"), frame(0x181, bytes(8))], IDS) == {}
    assert verdict({}, 0.15) is None


def test_the_window_covers_a_few_sync_periods_and_one_and_a_half_heartbeats() -> None:
    assert listen_window_s(0.001, 100) == pytest.approx(0.15)
    assert listen_window_s(0.02, 100) == pytest.approx(0.2)   # a slow loop: 10 of its SYNCs
    assert listen_window_s(0.001, 0) == pytest.approx(0.01)


def test_the_embedded_bus_is_looked_at_not_waited_for_and_keeps_its_frames() -> None:
    config = load_config(None, QUIET)
    bus = SR800SimBus(config=config)
    before = bus.on_wire()
    assert [m.arbitration_id for m in before] == [0x701, 0x702]   # the drives' boot-up at power-on
    ensure_bus_free(config, bus)
    assert bus.on_wire() == before and bus.emulator.stats["rx"] == 0
    bus.emulator.outbox.append(frame(0x080, b"\x05"))   # another node's SYNC on the wire
    with pytest.raises(BusOwned, match=re.escape("another master owns the bus: SYNC 0x080 seen 1 time "
                                                 "in 0.00 s; nothing was sent")):
        ensure_bus_free(config, bus)
    assert bus.emulator.stats["rx"] == 0
    bus.shutdown()


def test_a_refused_assembly_leaves_no_log(tmp_path: Path) -> None:
    log = tmp_path / "refused.mcap"
    config = load_config(None, [*QUIET, f"log.path={log}"])
    bus = SR800SimBus(config=config)
    bus.emulator.outbox.append(frame(0x77F, b"\x05"))
    with pytest.raises(BusOwned), assemble(config, bus=bus):
        pass
    assert not log.exists()


@pytest.fixture
def canopen_master():
    """The `canopen` package as another master on a virtual bus: SYNC every 1 ms, its
    heartbeat (node 127, operational) every 20 ms."""
    network = canopen.Network()
    network.connect(interface="virtual", channel="t_other_master", receive_own_messages=False)
    network.sync.start(0.001)
    heartbeat = network.send_periodic(0x77F, b"\x05", 0.02)
    yield network
    heartbeat.stop()
    network.sync.stop()
    network.disconnect()


def test_hil_run_refuses_a_bus_a_canopen_master_owns_and_sends_nothing(tmp_path: Path, canopen_master,
                                                                       capsys) -> None:
    log = tmp_path / "second.mcap"
    witness = can.Bus(interface="virtual", channel="t_other_master")
    summary = run(load_config(None, [*QUIET, "bus.interface=virtual", "bus.channel=t_other_master",
                                     f"log.path={log}"]))
    heard = set()
    while (m := witness.recv(0.0)) is not None:
        heard.add(m.arbitration_id)
    witness.shutdown()
    assert summary["exit_code"] == 1 and summary["log"] is None
    line = re.compile(r"another master owns the bus: SYNC 0x080 seen \d+ times, heartbeat 0x77F of node "
                      r"127, not a drive seen \d+ times? in 0\.15 s; nothing was sent")
    assert line.fullmatch(summary["exit_reason"].removeprefix("bus_owned: ")), summary["exit_reason"]
    assert capsys.readouterr().err == f"hil run: {summary['exit_reason'].removeprefix('bus_owned: ')}\n"
    assert heard == {0x080, 0x77F}   # the bridge put nothing on the bus
    assert not log.exists()


def test_hil_doctor_says_whether_the_bus_is_free(canopen_master) -> None:
    config = load_config(None, QUIET)
    owned = check_bus_free(Probes(), config, "virtual", "t_other_master")
    assert owned.status == "fail" and owned.detail.startswith("another master owns the bus: SYNC 0x080")
    free = check_bus_free(Probes(), config, "virtual", "t_nobody_here")
    assert (free.status, free.detail) == ("ok", "virtual:t_nobody_here: no other master heard in 0.15 s "
                                                "(nothing sent)")


def test_drives_left_operational_by_a_master_that_died_are_not_taken_over(tmp_path: Path) -> None:
    """`hil emulate`'s drives after a master started them, sent a few SYNCs and died (kill -9:
    no NMT pre-operational): their clock follows the wall clock once the SYNCs stop, their
    heartbeats (every 100 ms) say operational, and the run refuses."""
    sets = [*QUIET, "bus.interface=virtual", "bus.channel=t_left_operational"]
    with emulated_drives("t_left_operational", sets):
        dead = can.Bus(interface="virtual", channel="t_left_operational")
        dead.send(frame(0x000, protocol.encode_nmt(protocol.NMT_START)))   # the master that died
        for _ in range(5):
            dead.send(frame(0x080, b""))
        try:
            summary = run(load_config(None, [*sets, f"log.path={tmp_path / 'x.mcap'}"]))
        finally:
            dead.shutdown()
    assert summary["exit_code"] == 1
    assert "node 1 operational (heartbeat 0x701) seen" in summary["exit_reason"]
    assert "node 2 operational (heartbeat 0x702) seen" in summary["exit_reason"]
