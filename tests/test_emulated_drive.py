"""drivers/sr800sim/drive.py (Drive): one emulated drive's state machine, SDO objects, NMT,
heartbeats, comm loss."""

from __future__ import annotations

import pytest
from drive_rig import Rig

from drivers import cia402, protocol
from drivers.sr800sim.power import (
    FAULT,
    OPERATION_ENABLED,
    QUICK_STOP_ACTIVE,
    READY_TO_SWITCH_ON,
    SWITCH_ON_DISABLED,
    SWITCHED_ON,
    next_state,
)

SOD, RTSO, SO = SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON
OE, QSA = OPERATION_ENABLED, QUICK_STOP_ACTIVE

# (CiA 402 transition, state, controlword, previous controlword, next state)
TABLE = [
    ("2 shutdown", SOD, 0x06, 0x00, RTSO),
    ("3 switch on", RTSO, 0x07, 0x06, SO),
    ("3+4 switch on + enable", RTSO, 0x0F, 0x06, OE),
    ("4 enable operation", SO, 0x0F, 0x07, OE),
    ("5 disable operation", OE, 0x07, 0x0F, SO),
    ("6 shutdown", SO, 0x06, 0x07, RTSO),
    ("7 disable voltage", RTSO, 0x00, 0x06, SOD),
    ("7 quick stop", RTSO, 0x02, 0x06, SOD),
    ("8 shutdown", OE, 0x06, 0x0F, RTSO),
    ("8 shutdown, bit 3 set", OE, 0x0E, 0x0F, RTSO),
    ("9 disable voltage", OE, 0x00, 0x0F, SOD),
    ("10 disable voltage", SO, 0x00, 0x07, SOD),
    ("10 quick stop", SO, 0x02, 0x07, SOD),
    ("11 quick stop", OE, 0x02, 0x0F, QSA),
    ("12 disable voltage", QSA, 0x00, 0x02, SOD),
    ("15 fault reset, rising edge", FAULT, 0x80, 0x00, SOD),
    ("15 fault reset held: no edge", FAULT, 0x80, 0x80, FAULT),
    ("fault ignores enable", FAULT, 0x0F, 0x00, FAULT),
    ("16 enable from quick stop", QSA, 0x0F, 0x02, OE),
    ("quick stop stays", QSA, 0x02, 0x02, QSA),
    ("quick stop ignores shutdown", QSA, 0x06, 0x02, QSA),
    ("quick stop ignores switch on", QSA, 0x07, 0x02, QSA),
    ("disabled ignores switch on", SOD, 0x07, 0x00, SOD),
    ("disabled ignores enable", SOD, 0x0F, 0x00, SOD),
    ("disabled stays on quick stop", SOD, 0x02, 0x00, SOD),
    ("enabled stays enabled", OE, 0x0F, 0x0F, OE),
    ("halt bit keeps the state", OE, 0x10F, 0x0F, OE),
    ("bit 7 outside fault: no command", OE, 0x86, 0x0F, OE),
]


@pytest.mark.parametrize("row", TABLE, ids=[r[0] for r in TABLE])
def test_transition_table(row):
    _, state, controlword, previous, expected = row
    assert next_state(state, controlword, previous) == expected


def tpdo(frames: list[tuple[int, bytes]]) -> tuple[int, int, int]:
    (data,) = [data for cob, data in frames if cob == 0x181]
    return protocol.decode_tpdo1(data)


def test_statusword_bits_beside_the_state():
    """The state bits are held to the master's table in tests/test_cia402_profile.py."""
    d = Rig().drive
    for state in (SOD, RTSO, SO, OE, QSA, FAULT):
        d.state = state
        assert d.statusword & 0x0200  # remote
    d.state = OE
    assert not d.statusword & 0x1000  # mode 0: not following a torque target
    d.mode = cia402.MODE_CST
    assert d.statusword == 0x1237


def test_controlword_over_sdo_walks_the_state_machine():
    rig = Rig()
    states = []
    for controlword in (0x06, 0x07, 0x0F, 0x02, 0x00):
        assert rig.write(0x6040, 0, "<H", controlword) == 0
        states.append(rig.read(0x6041, 0, "<H") & 0x6F)
    assert states == [0x21, 0x23, 0x27, 0x07, 0x40]
    assert rig.read(0x6040, 0, "<H") == 0


def test_sdo_reads_every_object():
    rig = Rig()
    reads = {
        (0x1000, 0, "<I"): 0x00020192, (0x1001, 0, "<B"): 0, (0x1006, 0, "<I"): 1000,
        (0x1016, 0, "<B"): 1, (0x1016, 1, "<I"): (127 << 16) | 50, (0x1017, 0, "<H"): 100,
        (0x1018, 0, "<B"): 4, (0x1018, 4, "<I"): 1, (0x603F, 0, "<H"): 0, (0x6007, 0, "<h"): 2,
        (0x6040, 0, "<H"): 0, (0x6041, 0, "<H"): 0x0240, (0x6060, 0, "<b"): 0, (0x6061, 0, "<b"): 0,
        (0x6064, 0, "<i"): 0, (0x606C, 0, "<i"): 0, (0x6071, 0, "<h"): 0, (0x6072, 0, "<H"): 2500,
        (0x6076, 0, "<I"): 40000, (0x6077, 0, "<h"): 0, (0x6502, 0, "<I"): 1 << 9,
    }
    for (index, sub, fmt), value in reads.items():
        assert rig.read(index, sub, fmt) == value, hex(index)
    rig.start()
    rig.sync(position=-123456)
    assert rig.read(0x6064, 0, "<i") == -123456


def test_sdo_writes_are_stored():
    rig = Rig()
    writes = [(0x6060, 0, "<b", 10), (0x1006, 0, "<I", 500), (0x1017, 0, "<H", 20),
              (0x1016, 1, "<I", (100 << 16) | 30), (0x6007, 0, "<h", 3), (0x6072, 0, "<H", 1200),
              (0x6071, 0, "<h", -345)]
    for index, sub, fmt, value in writes:
        assert rig.write(index, sub, fmt, value) == 0, hex(index)
        read_index = 0x6061 if index == 0x6060 else index
        assert rig.read(read_index, sub, fmt) == value, hex(index)


def test_sdo_aborts():
    rig = Rig()
    assert rig.abort(protocol.encode_sdo_upload(0x2000, 0)) == protocol.SDO_ABORT_NO_OBJECT
    assert rig.abort(protocol.encode_sdo_upload(0x6040, 1)) == protocol.SDO_ABORT_NO_SUBINDEX
    assert rig.abort(protocol.encode_sdo_download(0x2000, 0, b"\x01")) == protocol.SDO_ABORT_NO_OBJECT
    for index, fmt, value in ((0x6041, "<H", 0), (0x6061, "<b", 10), (0x6064, "<i", 0), (0x6076, "<I", 1),
                              (0x6077, "<h", 0), (0x1000, "<I", 0)):
        assert rig.write(index, 0, fmt, value) == protocol.SDO_ABORT_READ_ONLY, hex(index)
    for index, fmt, value in ((0x6060, "<b", 1), (0x6060, "<b", 0), (0x6060, "<b", -1), (0x6007, "<h", 0),
                              (0x6007, "<h", 4), (0x6072, "<H", 40000), (0x1006, "<I", 0)):
        assert rig.write(index, 0, fmt, value) == protocol.SDO_ABORT_VALUE_RANGE, (hex(index), value)
    assert rig.write(0x6040, 0, "<B", 6) == protocol.SDO_ABORT_LENGTH
    assert rig.write(0x6060, 0, "<H", 10) == protocol.SDO_ABORT_LENGTH
    # block upload (ccs 5), an upload segment without a transfer, a download segment without one,
    # a segmented download announcing more than the object's length, and one without a size
    for command in (0xA0, 0x60, 0x00):
        assert rig.abort(bytes((command, 0x41, 0x60, 0, 0, 0, 0, 0))) == protocol.SDO_ABORT_COMMAND
    assert rig.abort(bytes((0x21, 0x40, 0x60, 0, 3, 0, 0, 0))) == 0x06070012
    assert rig.abort(bytes((0x20, 0x40, 0x60, 0, 0, 0, 0, 0))) == protocol.SDO_ABORT_LENGTH
    assert rig.read(0x6061, 0, "<b") == 0  # a refused mode leaves the mode alone
    assert not rig.drive.on_sdo(b"\x40\x41\x60\x00")  # malformed: no answer
    assert rig.frames() == []


def test_expedited_download_without_size_indicated():
    rig = Rig()
    command, _, _, _ = rig.sdo(bytes((0x22, 0x60, 0x60, 0, 10, 0, 0, 0)))
    assert command == 0x60
    assert rig.read(0x6061, 0, "<b") == 10


def test_nmt_states_gate_sdo_and_pdo():
    rig = Rig()
    d = rig.drive
    assert rig.frames() == [(0x701, b"\x00")]  # boot-up
    assert rig.sync() == []  # pre-operational: no TPDO
    assert d.on_rpdo(protocol.encode_rpdo1(0x06, 0)) and rig.sync() == [] and d.state == SOD  # RPDO ignored
    d.on_nmt(protocol.NMT_START, rig.now_us)
    assert rig.frames() == [(0x701, b"\x05")]  # heartbeat on the state change
    assert tpdo(rig.sync())[0] == 0x0240
    d.on_nmt(protocol.NMT_STOP, rig.now_us)
    assert rig.frames() == [(0x701, b"\x04")]
    assert rig.sync() == []
    assert d.on_sdo(protocol.encode_sdo_upload(0x6041, 0)) and rig.frames() == []  # stopped: no SDO
    d.on_nmt(protocol.NMT_PRE_OPERATIONAL, rig.now_us)
    assert rig.frames() == [(0x701, b"\x7f")]
    assert rig.read(0x6041, 0, "<H") == 0x0240
    d.on_nmt(protocol.NMT_PRE_OPERATIONAL, rig.now_us)
    assert rig.frames() == []  # no change, no heartbeat


def test_reset_node_and_reset_communication():
    rig = Rig()
    assert rig.frames() == [(0x701, b"\x00")]  # boot-up
    assert rig.write(0x6060, 0, "<b", 10) == 0
    assert rig.write(0x1017, 0, "<H", 20) == 0
    rig.drive.on_nmt(protocol.NMT_RESET_COMMUNICATION, rig.now_us)
    assert rig.frames() == [(0x701, b"\x00")]
    assert rig.drive.nmt.state == protocol.HB_PRE_OPERATIONAL
    assert rig.read(0x1017, 0, "<H") == 100  # communication area back to power-on values
    assert rig.read(0x6061, 0, "<b") == 10  # application area kept
    rig.drive.on_nmt(protocol.NMT_RESET_NODE, rig.now_us)
    assert rig.frames() == [(0x701, b"\x00")]
    assert rig.read(0x6061, 0, "<b") == 0


def test_rpdo_applies_from_the_next_sync():
    rig = Rig()
    rig.enable()
    d = rig.drive
    rig.rpdo(cia402.CW_ENABLE_OPERATION, 500)
    assert d.torque_actual == 0 and d.torque_nm == 0.0  # stored, not yet applied
    assert tpdo(rig.sync()) == (0x1237, 0, 500)
    assert d.torque_nm == pytest.approx(500 * 40.0 / 1000)
    rig.rpdo(cia402.CW_ENABLE_OPERATION, 100)
    rig.rpdo(cia402.CW_ENABLE_OPERATION, -200)  # the last one before SYNC wins
    assert tpdo(rig.sync())[2] == -200
    assert tpdo(rig.sync())[2] == -200  # one missed RPDO: the target holds


def test_torque_saturates_at_max_torque_and_halt_and_mode():
    rig = Rig()
    rig.enable()
    assert rig.write(0x6072, 0, "<H", 300) == 0
    rig.rpdo(cia402.CW_ENABLE_OPERATION, -800)
    sw, _, torque = tpdo(rig.sync())
    assert torque == -300 and sw & 0x0800  # internal limit active
    assert rig.read(0x6077, 0, "<h") == -300
    rig.rpdo(cia402.CW_ENABLE_OPERATION | 0x100, 200)  # halt
    sw, _, torque = tpdo(rig.sync())
    assert torque == 0 and cia402.state_of(sw) is cia402.OPERATION_ENABLED and not sw & 0x0800
    rig2 = Rig()
    rig2.start()
    enable = cia402.CW_ENABLE_OPERATION
    for controlword in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, enable, enable):
        rig2.rpdo(controlword, 200)
        sw, _, torque = tpdo(rig2.sync())
    # mode 0: no torque
    assert cia402.state_of(sw) is cia402.OPERATION_ENABLED and torque == 0 and not sw & 0x1000


def test_heartbeat_producer_period():
    rig = Rig()
    rig.start()
    beats = []
    for _ in range(1000):
        if (0x701, b"\x05") in rig.sync():
            beats.append(rig.now_us)
    assert beats == list(range(100_000, 1_000_001, 100_000))
    assert rig.write(0x1017, 0, "<H", 30) == 0  # restarts the timer
    start = rig.now_us
    beats = [rig.now_us - start for _ in range(100) if (0x701, b"\x05") in rig.sync()]
    assert beats == [30_000, 60_000, 90_000]
    assert rig.write(0x1017, 0, "<H", 0) == 0
    assert all((0x701, b"\x05") not in rig.sync() for _ in range(500))


def emcy(frames: list[tuple[int, bytes]]) -> list[int]:
    return [protocol.decode_emcy(data)[0] for cob, data in frames if cob == 0x081]


@pytest.mark.parametrize("option, state", [(1, FAULT), (2, SOD), (3, QSA)])
def test_rpdo_loss_reaction_counted_in_syncs(option, state):
    rig = Rig(abort_connection_option=option, rpdo_loss_syncs=10)
    rig.enable()
    rig.rpdo(cia402.CW_ENABLE_OPERATION, 400)  # the last RPDO
    assert tpdo(rig.sync())[2] == 400  # applied at this SYNC
    for _ in range(9):  # nine SYNCs without RPDO: still enabled, torque held
        frames = rig.sync()
        assert tpdo(frames) == (0x1237, 0, 400) and emcy(frames) == []
    frames = rig.sync()  # the tenth
    assert emcy(frames) == [protocol.EMCY_RPDO_TIMEOUT]
    sw, _, torque = tpdo(frames)
    assert torque == 0 and cia402.state_of(sw) is not cia402.OPERATION_ENABLED
    assert rig.drive.state == state and rig.drive.torque_nm == 0.0
    assert [cob for cob, _ in frames] == [0x081, 0x181]
    assert rig.read(0x1001, 0, "<B") == 0x11  # generic + communication


def test_rpdo_loss_only_while_enabled():
    rig = Rig(rpdo_loss_syncs=3)
    rig.start()
    assert all(emcy(rig.sync()) == [] for _ in range(20))  # switch on disabled: nothing to lose


def test_fault_reset_on_rising_edge_and_error_reset_emcy():
    rig = Rig(abort_connection_option=1, rpdo_loss_syncs=2)
    rig.enable()
    rig.sync()
    assert emcy(rig.sync()) == [protocol.EMCY_RPDO_TIMEOUT]
    assert rig.drive.state == FAULT and rig.read(0x603F, 0, "<H") == protocol.EMCY_RPDO_TIMEOUT
    rig.rpdo(cia402.CW_ENABLE_OPERATION)
    assert cia402.state_of(tpdo(rig.sync())[0]) is cia402.FAULT  # enable does nothing in fault
    rig.rpdo(cia402.CW_FAULT_RESET)
    frames = rig.sync()
    assert cia402.state_of(tpdo(frames)[0]) is cia402.SWITCH_ON_DISABLED
    assert emcy(frames) == [protocol.EMCY_NO_ERROR]
    assert rig.read(0x603F, 0, "<H") == 0 and rig.read(0x1001, 0, "<B") == 0
    rig.drive.inject_fault(protocol.EMCY_MOTOR)
    assert emcy(rig.frames()) == [protocol.EMCY_MOTOR]
    rig.rpdo(cia402.CW_FAULT_RESET)  # bit 7 still set from before: no edge
    assert cia402.state_of(tpdo(rig.sync())[0]) is cia402.FAULT
    rig.rpdo(cia402.CW_DISABLE_VOLTAGE)
    rig.sync()
    rig.rpdo(cia402.CW_FAULT_RESET)
    assert cia402.state_of(tpdo(rig.sync())[0]) is cia402.SWITCH_ON_DISABLED


def test_master_heartbeat_loss():
    rig = Rig(consumer_heartbeat_ms=50, abort_connection_option=2)
    rig.enable(torque=100)
    for _ in range(200):  # no master heartbeat yet: not supervised
        rig.rpdo(cia402.CW_ENABLE_OPERATION, 100)
        assert emcy(rig.sync()) == []
    for _ in range(5):
        rig.drive.on_heartbeat(127, rig.now_us)
        for _ in range(20):
            rig.rpdo(cia402.CW_ENABLE_OPERATION, 100)
            assert emcy(rig.sync()) == []
    last = rig.now_us - 20_000  # the last heartbeat was 20 SYNCs ago
    rig.drive.on_heartbeat(5, rig.now_us)  # another node's heartbeat does not count
    lost_at = None
    for _ in range(60):
        rig.rpdo(cia402.CW_ENABLE_OPERATION, 100)
        frames = rig.sync()
        if emcy(frames):
            lost_at = rig.now_us
            break
    assert emcy(frames) == [protocol.EMCY_HEARTBEAT]
    assert lost_at - last == 51_000  # first SYNC more than 50 ms after the last heartbeat
    assert tpdo(frames)[2] == 0 and rig.drive.state == SOD
    assert all(emcy(rig.sync()) == [] for _ in range(100))  # reported once


def test_leaving_operational_takes_torque_off():
    rig = Rig(abort_connection_option=2)
    rig.enable(torque=100)
    rig.drive.on_nmt(protocol.NMT_PRE_OPERATIONAL, rig.now_us)
    frames = rig.frames()
    assert emcy(frames) == [0x8100] and (0x701, b"\x7f") in frames
    assert rig.drive.state == SOD and rig.drive.torque_nm == 0.0


def test_no_emcy_in_stopped():
    rig = Rig()
    rig.drive.on_nmt(protocol.NMT_STOP, rig.now_us)
    rig.frames()
    rig.drive.inject_fault(protocol.EMCY_MOTOR)
    assert rig.frames() == [] and rig.drive.state == FAULT
    assert rig.drive.emcy.error_code == protocol.EMCY_MOTOR


def test_a_tpdo_mapping_of_one_object_still_packs_a_tuple_of_values() -> None:
    """attrgetter of a single name returns the bare value; the TPDO packer needs a tuple."""
    from types import SimpleNamespace

    from drivers.sr800sim.drive import _values_of

    drive = SimpleNamespace(statusword=0x1237, position=-5)
    assert _values_of(("statusword",))(drive) == (0x1237,)
    assert _values_of(("statusword", "position"))(drive) == (0x1237, -5)
