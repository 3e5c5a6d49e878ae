"""drivers/bustiming.py and drivers/bus.py: bus arithmetic, and bus opening with role filters."""

from __future__ import annotations

import can
import pytest

import configs
from drivers import protocol
from drivers.bus import BusOpenError, drop_queued_frames, open_bus, receive_filters
from drivers.bustiming import BusLoad, bus_load, frame_bits, frame_time_s
from drivers.sr800sim.bus import SR800SimBus


def test_frame_bits_worst_case_stuffing():
    assert [frame_bits(n) for n in (0, 1, 4, 8)] == [55, 65, 95, 135]
    assert all(frame_bits(n) == 34 + 8 * n + 13 + (34 + 8 * n - 1) // 4 for n in range(9))
    for bad in (-1, 9):
        with pytest.raises(ValueError):
            frame_bits(bad)


def test_frame_time_and_cycle_load():
    assert frame_time_s(8, 1_000_000) == pytest.approx(135e-6)
    assert frame_time_s(8, 500_000) == pytest.approx(270e-6)
    # SYNC(1) + 2 TPDO(8) + 2 RPDO(4) at 1 kHz and 1 Mbit/s
    load = BusLoad(0.001, 1_000_000)
    for dlc in (1, 8, 8, 4, 4):
        load.add(dlc)
    assert load.bits == 525
    assert load.end_cycle() == pytest.approx(0.525)
    assert load.bits == 0 and load.end_cycle() == 0.0
    assert bus_load(525, 0.001, 1_000_000) == pytest.approx(0.525)


def test_filters_per_role():
    ids = protocol.ProtocolIds.from_config(configs.load().protocol)
    master = receive_filters(ids, "master")
    assert [f["can_id"] for f in master] == ids.master_ids()
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in master)
    assert [f["can_id"] for f in receive_filters(ids, "drives")] == ids.drive_ids()
    with pytest.raises(ValueError):
        receive_filters(ids, "sniffer")


def test_open_bus_sr800sim_master_filters_and_error_frames():
    cfg = configs.load(sets=["faults.error_frame_rate=1.0"])  # an error frame every cycle
    bus = open_bus(cfg, role="master")
    try:
        assert isinstance(bus, SR800SimBus)
        assert bus.emulator.faults.settings.error_frame_rate == 1.0  # the config went through
        # A frame the master does not receive: SDO response of a node not in the profile.
        bus.emulator.outbox.append(can.Message(arbitration_id=0x585, data=bytes(8), is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x080, data=b"\x01", is_extended_id=False))
        got = []
        while (msg := bus.recv(0.0)) is not None:
            got.append(msg)
        # boot-ups at power-on, then the error frame of the SYNC cycle; no 0x585, no TPDO (pre-op)
        assert [m.arbitration_id for m in got if not m.is_error_frame] == [0x701, 0x702]
        assert sum(m.is_error_frame for m in got) == 1
    finally:
        bus.shutdown()


def test_open_bus_overrides_and_virtual_interface():
    cfg = configs.load()
    drives = open_bus(cfg, role="drives", interface="virtual", channel="t_bus")
    master = open_bus(cfg, role="master", interface="virtual", channel="t_bus")
    try:
        master.send(can.Message(arbitration_id=0x201, data=bytes(4), is_extended_id=False))
        master.send(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False))  # not for drives
        assert drives.recv(1.0).arbitration_id == 0x201
        assert drives.recv(0.0) is None
        drives.send(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False))
        drives.send(can.Message(arbitration_id=0x201, data=bytes(4), is_extended_id=False))  # not for master
        assert master.recv(1.0).arbitration_id == 0x181
        assert master.recv(0.0) is None
    finally:
        drives.shutdown()
        master.shutdown()


def test_open_bus_errors_are_one_line():
    cfg = configs.load()
    with pytest.raises(BusOpenError, match=r"^cannot open CAN bus nosuch:x: .+") as err:
        open_bus(cfg, interface="nosuch", channel="x")
    assert "\n" not in str(err.value)
    with pytest.raises(BusOpenError, match=r"^cannot open CAN bus socketcan:nocan9: "):
        open_bus(cfg, interface="socketcan", channel="nocan9")  # no such device, or no SocketCAN at all
    with pytest.raises(can.CanInitializationError, match=r"sr800sim: bad emulator config .*'joints'"):
        can.Bus(interface="sr800sim", channel="sr800", config={"joints": []})


def test_drop_queued_frames_empties_what_a_bus_holds_and_nothing_more():
    with can.Bus(interface="virtual", channel="drop-q") as rx, \
            can.Bus(interface="virtual", channel="drop-q") as tx:
        for i in range(3):
            tx.send(can.Message(arbitration_id=0x700 + i, data=[5], is_extended_id=False))
        assert drop_queued_frames(rx) == 3
        assert rx.recv(0.0) is None
        tx.send(can.Message(arbitration_id=0x81, data=[0] * 8, is_extended_id=False))
        assert rx.recv(0.0).arbitration_id == 0x81   # later frames are delivered as usual
