"""drivers/hardware.py (JointHardware), the joints' hardware interface: SI units in and out, the
sample kinds, the drives' facts, the life cycle.

The unit tests script the drives' side of the bus (each SYNC the master sends releases the
frames queued for it) with scalings chosen so every value is exact in binary: 2^18 counts
per joint revolution, torque units of 1/8 and 1/16 N·m. The life cycle runs against the
real emulator (sr800sim).
"""

from __future__ import annotations

import math
import struct
import time
from collections import deque

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from configs import load as load_config
from drivers import cia402, protocol
from drivers.canopen_startup import DriveParameters
from drivers.cia402 import Cia402State, state_of
from drivers.encoder_gate import EncoderGate
from drivers.hardware import JointHardware
from drivers.protocol import JointScaling, ProtocolIds
from hil.runtime.pacing import LockstepPacer
from hil.runtime.run import build_hardware
from hil.runtime.safety import (
    TRIP_BUS_OFF,
    TRIP_DRIVE_DISABLED,
    TRIP_DRIVE_FAULT,
    TRIP_EMCY,
    TRIP_HEARTBEAT,
    SafetyLimits,
    SafetyMonitor,
)
from numeric.samples import FRESH, LATE, MISSING, REJECTED

IDS = ProtocolIds()
PERIOD = 1e-3
# joint 1: 4096 counts × 64 = 2^18 counts per turn, 125 N·m rated (1 unit = 1/8 N·m);
# joint 2: the same encoder turned around with an offset, 62.5 N·m rated (1 unit = 1/16 N·m)
J1 = JointScaling(4096, 64.0, 1, 0, 125.0, 2500)
J2 = JointScaling(4096, 64.0, -1, 1000, 62.5, 2500)
COUNT = 2 * math.pi / 2**18
OP = 0x0627  # operation enabled, with vendor bits set


class ScriptedDrives(can.BusABC):
    """The drives' side of the bus as a script: each SYNC releases the next list of `replies`."""

    def __init__(self) -> None:
        super().__init__(channel="scripted")
        self.replies: deque[list[can.Message]] = deque()
        self.inbox: deque[can.Message] = deque()
        self.sent: list[tuple[int, bytes]] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((msg.arbitration_id, bytes(msg.data)))  # the master rewrites its frames
        if msg.arbitration_id == IDS.sync_id and self.replies:
            self.inbox.extend(self.replies.popleft())

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.inbox.popleft() if self.inbox else None), False


def frame(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def tpdo(node: int, statusword: int, counts: int, units: int) -> can.Message:
    return frame(IDS.tpdo1(node), protocol.encode_tpdo1(statusword, counts, units))


def make_hardware(bus: can.BusABC, simulated_bus: bool = True) -> JointHardware:
    gate = EncoderGate(PERIOD, [200.0, 200.0], [3.0, 3.0], [30 * COUNT, 30 * COUNT], 50.0)
    drives = DriveParameters(period_s=PERIOD, producer_heartbeat_ms=100, consumer_heartbeat_ms=50,
                             abort_connection_option=2)
    return JointHardware(bus, IDS, [J1, J2], gate, drives, sync_counter=True, master_heartbeat_ms=20.0,
                         recv_timeout_s=1e-4, sync_clock=True, simulated_bus=simulated_bus, bitrate_bps=1e6)


def settled(bus: ScriptedDrives) -> JointHardware:
    """Hardware whose start pose is both joints at their zero (four agreeing frames)."""
    hw = make_hardware(bus)
    bus.replies.extend([[tpdo(1, OP, 0, 0), tpdo(2, OP, 1000, 0)]] * 4)
    assert hw.settle_pose(3, 4 * PERIOD) == (0.0, 0.0)
    return hw


@pytest.fixture
def rig():
    bus = ScriptedDrives()
    yield bus, settled(bus)
    bus.shutdown()


def cycle(bus: ScriptedDrives, hw: JointHardware, *frames: can.Message, gap: int = 1) -> None:
    bus.replies.append(list(frames))
    hw.read(gap, False)


# --- SI values from exact frames -----------------------------------------------------------


def test_exact_frames_read_as_exact_radians_and_newton_metres(rig) -> None:
    bus, hw = rig
    cycle(bus, hw, tpdo(1, OP, 20, 80), tpdo(2, OP, 1000 - 10, -16))
    s = hw.state
    assert s.q.tolist() == [20 * COUNT, 10 * COUNT]          # joint 2 counts the other way
    assert s.torque == [10.0, 1.0]                           # 80 × 1/8, −(−16) × 1/16 N·m
    assert s.dq == [20 * COUNT * 1000.0, 10 * COUNT * 1000.0]  # from the start pose at rest
    assert s.kind.tolist() == [FRESH] * 2 and s.age.tolist() == [0, 0]
    assert s.drive_state == [Cia402State.OPERATION_ENABLED] * 2
    assert s.statusword == [OP, OP] and s.fresh == [True, True] and s.missed == [0, 0]


def test_write_quantises_to_drive_units_and_reports_the_torque_sent(rig) -> None:
    bus, hw = rig
    hw.write(10.03, -0.9)
    assert hw.state.tau_sent.tolist() == [10.0, -0.875]      # 80 and 14 units
    assert bus.sent[-2:] == [(IDS.rpdo1(1), struct.pack("<Hh", cia402.CW_SHUTDOWN, 80)),
                             (IDS.rpdo1(2), struct.pack("<Hh", cia402.CW_SHUTDOWN, 14))]
    hw.write(1e6, float("nan"))                              # saturated at 250 %; NaN sends nothing
    assert hw.state.tau_sent.tolist() == [312.5, 0.0]
    assert bus.sent[-2:] == [(IDS.rpdo1(1), struct.pack("<Hh", cia402.CW_SHUTDOWN, 2500)),
                             (IDS.rpdo1(2), struct.pack("<Hh", cia402.CW_SHUTDOWN, 0))]


def test_bus_load_is_the_share_of_the_period_the_cycles_frames_take(rig) -> None:
    bus, hw = rig
    cycle(bus, hw, tpdo(1, OP, 0, 0), tpdo(2, OP, 1000, 0))
    assert hw.bus_load == pytest.approx((65 + 2 * 135) * 1e-6 / PERIOD)  # SYNC + 2 TPDO1 at 1 Mbit/s
    hw.write(1.0, 1.0)
    assert hw.bus_load == pytest.approx(0.525)                            # + 2 RPDO1: docs/design.md §3


@given(st.floats(-400.0, 400.0), st.floats(-200.0, 200.0))
def test_the_torque_sent_is_the_nearest_drive_unit_within_the_drive_limit(tau0: float, tau1: float) -> None:
    bus = ScriptedDrives()
    hw = make_hardware(bus)
    hw.write(tau0, tau1)
    sent = hw.state.tau_sent.tolist()
    for want, got, unit in ((tau0, sent[0], 0.125), (tau1, sent[1], 0.0625)):
        limit = 2500 * unit
        assert abs(got) <= limit
        assert abs(got - want) <= unit / 2 or abs(got) == limit
    bus.shutdown()


# --- what became of each sample ------------------------------------------------------------


def test_missing_late_and_rejected_samples_keep_the_last_accepted_one(rig) -> None:
    bus, hw = rig
    s = hw.state
    cycle(bus, hw, tpdo(1, OP, 20, 0), tpdo(2, OP, 1000, 0))
    bus.inbox.append(tpdo(2, OP, 1000, 0))                    # before the next SYNC: late
    cycle(bus, hw, tpdo(1, 0x1234, 21, 0))                   # no CiA 402 state: garbage
    assert s.kind.tolist() == [REJECTED, LATE]
    assert s.q.tolist() == [20 * COUNT, 0.0] and s.age.tolist() == [1, 1] and s.missed == [1, 1]
    cycle(bus, hw, tpdo(1, OP, 20 + 5000, 0))                # 5000 counts in 2 ms: a glitch
    assert s.kind.tolist() == [REJECTED, MISSING]
    assert s.q.tolist() == [20 * COUNT, 0.0] and s.age.tolist() == [2, 2] and s.fresh == [False, False]
    cycle(bus, hw, frame(IDS.tpdo1(1), bytes(7)), tpdo(2, OP, 1000 - 3, 0))  # malformed: counted
    assert s.kind.tolist() == [MISSING, FRESH] and s.age.tolist() == [3, 0]
    assert s.dq[1] == 3 * COUNT * 1000.0 / 3                 # over the 3 periods since the last
    assert (s.glitches, s.missed_frames) == (2, 3)
    assert (hw.counters.late, hw.counters.malformed) == (1, 1)


def test_after_an_overrun_the_gap_counts_in_the_age_and_the_speed(rig) -> None:
    bus, hw = rig
    cycle(bus, hw, tpdo(1, OP, 0, 0), tpdo(2, OP, 1000, 0))
    cycle(bus, hw, tpdo(1, OP, 30, 0), gap=3)
    assert hw.state.age.tolist() == [0, 3]
    assert hw.state.dq[0] == 30 * COUNT * 1000.0 / 3


@settings(max_examples=200)
@given(st.lists(st.tuples(st.binary(min_size=0, max_size=8), st.binary(min_size=0, max_size=8)),
                max_size=12))
def test_any_encoder_payload_gives_a_sample_kind_and_never_a_wrong_position(payloads) -> None:
    bus = ScriptedDrives()
    hw = settled(bus)
    s = hw.state
    for pair in payloads:
        before = s.q.tolist()
        cycle(bus, hw, *(frame(IDS.tpdo1(n), data) for n, data in zip((1, 2), pair, strict=True)))
        for j, data in enumerate(pair):
            tpdo1 = protocol.decode_tpdo1(data)
            accepted = s.kind[j] == FRESH
            assert s.kind[j] in (FRESH, MISSING, REJECTED)
            assert (s.kind[j] == MISSING) == (tpdo1 is None)
            assert accepted == s.fresh[j] and (s.age[j] == 0) == accepted
            if accepted:
                assert state_of(tpdo1[0]) is not Cia402State.UNKNOWN
                assert s.q[j] == (J1, J2)[j].counts_to_rad(tpdo1[1])
            else:
                assert s.q[j] == before[j]
    bus.shutdown()


# --- the drives' facts, and the trips the safety monitor makes of them ---------------------


MONITOR = SafetyMonitor(SafetyLimits.of(load_config()))


@pytest.mark.parametrize(("statusword", "kind", "detail"), [
    (0x0008, TRIP_DRIVE_FAULT, "node 2: drive in 'fault'"),
    (0x0007, TRIP_DRIVE_DISABLED, "node 2: drive in 'quick stop active'"),
    (0x0023, TRIP_DRIVE_DISABLED, "node 2: drive in 'switched on'"),
])
def test_a_drive_leaving_operation_enabled_is_a_fact_the_monitor_trips_on(rig, statusword: int, kind: str,
                                                                         detail: str) -> None:
    bus, hw = rig
    cycle(bus, hw, tpdo(1, OP, 0, 0), tpdo(2, statusword, 1000, 0))
    trip = MONITOR.check_drives(hw.state, Cia402State.OPERATION_ENABLED)
    assert (trip.kind, trip.detail) == (kind, detail)
    cycle(bus, hw, tpdo(1, OP, 0, 0))                        # drive 2 silent: its last state is old news
    assert hw.state.drive_state[1] == state_of(statusword)
    assert MONITOR.check_drives(hw.state, Cia402State.OPERATION_ENABLED) is None


def test_an_error_emcy_bus_off_and_a_lost_heartbeat_are_facts_too(rig) -> None:
    bus, hw = rig
    emcy = frame(IDS.emcy(2), protocol.encode_emcy(protocol.EMCY_NO_ERROR, 0))
    cycle(bus, hw, emcy, tpdo(1, OP, 0, 0), tpdo(2, OP, 1000, 0))
    assert hw.state.emcy is None                             # an error reset is no error
    assert MONITOR.check_drives(hw.state, Cia402State.OPERATION_ENABLED) is None
    cycle(bus, hw, emcy, frame(IDS.emcy(1), protocol.encode_emcy(protocol.EMCY_MOTOR, 0x81)))
    assert hw.state.emcy == (1, protocol.EMCY_MOTOR, 0x81)          # not hidden behind the reset before it
    trip = MONITOR.check_drives(hw.state, Cia402State.OPERATION_ENABLED)
    assert (trip.kind, trip.detail) == (TRIP_EMCY, "node 1: EMCY 0x7120, error register 0x81")
    cycle(bus, hw, can.Message(arbitration_id=0x40, is_error_frame=True))
    assert hw.state.bus_off
    assert MONITOR.check_drives(hw.state, Cia402State.OPERATION_ENABLED).kind == TRIP_BUS_OFF


def test_heartbeat_ages_are_counted_in_periods_on_the_sync_clock(rig) -> None:
    bus, hw = rig
    for _ in range(5):
        cycle(bus, hw, frame(IDS.heartbeat(1), protocol.encode_heartbeat(protocol.HB_OPERATIONAL)),
              frame(IDS.heartbeat(2), protocol.encode_heartbeat(protocol.HB_OPERATIONAL)))
    assert hw.state.heartbeat_age == [0.0, 0.0]
    for _ in range(299):
        cycle(bus, hw, frame(IDS.heartbeat(1), protocol.encode_heartbeat(protocol.HB_OPERATIONAL)))
    assert hw.state.heartbeat_age == [0.0, pytest.approx(299 * PERIOD, abs=1e-12)]
    assert MONITOR.check_drives(hw.state, Cia402State.OPERATION_ENABLED) is None   # within 300 ms
    for _ in range(2):
        cycle(bus, hw, frame(IDS.heartbeat(1), protocol.encode_heartbeat(protocol.HB_OPERATIONAL)))
    trip = MONITOR.check_drives(hw.state, Cia402State.OPERATION_ENABLED)
    assert (trip.kind, trip.detail) == (TRIP_HEARTBEAT, "node 2: no heartbeat for 301 ms")


def test_in_lockstep_on_a_real_bus_a_heartbeat_is_as_old_as_the_younger_of_its_two_ages() -> None:
    """A drive with a clock of its own (any but the emulator) beats on wall time: the SYNCs of
    a lockstep run faster than real time are not that much of its time (drivers/peer402's
    heartbeat read as lost after 300 SYNCs). The age is the smaller of robot and monotonic."""
    bus = ScriptedDrives()
    hw = make_hardware(bus, simulated_bus=False)
    start = time.monotonic()
    cycle(bus, hw, *(frame(IDS.heartbeat(n), protocol.encode_heartbeat(protocol.HB_OPERATIONAL))
                     for n in IDS.nodes))
    for _ in range(400):
        cycle(bus, hw)
    wall = time.monotonic() - start
    assert all(0.0 < age <= min(400 * PERIOD, wall) + 1e-12 for age in hw.state.heartbeat_age)
    bus.shutdown()


def test_the_start_pose_needs_consecutive_consistent_frames() -> None:
    bus = ScriptedDrives()
    hw = make_hardware(bus)
    pose = [(100, 1000 - 200), (100, 1000 - 200), (100 + 5000, 1000 - 200), (100, 1000 - 200),
            (100, 1000 - 200), (101, 1000 - 200), (101, 1000 - 201)]
    bus.replies.extend([tpdo(1, OP, c1, 0), tpdo(2, OP, c2, 0)] for c1, c2 in pose)
    # no previous frame at the first; the jump (5000 counts in 1 ms) and the jump back break the streak
    assert hw.settle_pose(3, 20 * PERIOD) == (101 * COUNT, 201 * COUNT)
    assert hw.link.syncs_sent == len(pose)
    assert hw.state.q.tolist() == [101 * COUNT, 201 * COUNT] and hw.state.kind.tolist() == [FRESH] * 2
    assert hw.state.drive_state == [Cia402State.OPERATION_ENABLED] * 2
    # zero torque, not enabled
    assert bus.sent[-1] == (IDS.rpdo1(2), struct.pack("<Hh", cia402.CW_SHUTDOWN, 0))
    bus.shutdown()


# --- the life cycle against the emulated drives ------------------------------------------


@pytest.mark.parametrize("torque_off", [False, True])
def test_configure_activate_control_and_deactivate_the_emulated_drives(torque_off: bool) -> None:
    config = load_config(None, ["log.raw_frames=true"])
    frames: list[tuple[int, bytes, int]] = []
    bus = can.Bus(interface="sr800sim", channel="hardware", config=config)
    try:
        hw = build_hardware(config, bus, LockstepPacer(PERIOD),
                            lambda t, i, n, direction, f, d: frames.append((i, bytes(d[:n]), direction)))
        drives = bus.emulator.drives
        assert hw.configure(2.0) == []
        assert all(d.nmt.state == protocol.HB_OPERATIONAL for d in drives)
        hw.activate(torque_off, 2.0)
        wanted = Cia402State.SWITCHED_ON if torque_off else Cia402State.OPERATION_ENABLED
        assert hw.holding_state == wanted
        assert all(state_of(d.statusword) == wanted for d in drives)
        pose = hw.settle_pose(3, 0.1)
        scales = hw.scaling
        assert pose == tuple(sc.counts_to_rad(sc.rad_to_counts(q)) for sc, q in
                             zip(scales, config.plant.q0_rad, strict=True))
        for k in range(3):
            hw.read(1, k == 0)
            hw.write(2.0, -1.0)
        hw.read(1, False)
        assert hw.state.tau_sent.tolist() == [2.0, -1.0]
        assert hw.state.drive_state == [wanted, wanted] and hw.state.kind.tolist() == [FRESH] * 2
        applied = [0.0, 0.0] if torque_off else [2.0, -1.0]   # only an enabled drive applies torque
        assert [d.torque_nm for d in drives] == applied == hw.state.torque  # and reports it back
        hw.deactivate()
        assert all(state_of(d.statusword) == Cia402State.SWITCH_ON_DISABLED for d in drives)
        assert all(d.nmt.state == protocol.HB_PRE_OPERATIONAL for d in drives)
        assert hw.state.tau_sent.tolist() == [0.0, 0.0]
        rpdo1 = [data for i, data, _ in frames if i == IDS.rpdo1(1)]
        holding = cia402.CW_SWITCH_ON if torque_off else cia402.CW_ENABLE_OPERATION
        assert [protocol.decode_rpdo1(d) for d in rpdo1[-4:]] == [
            (holding, 0), (cia402.CW_SHUTDOWN, 0), (cia402.CW_DISABLE_VOLTAGE, 0),
            (cia402.CW_DISABLE_VOLTAGE, 0)]
        assert frames[-1][:2] == (IDS.nmt_id, protocol.encode_nmt(protocol.NMT_PRE_OPERATIONAL))
    finally:
        bus.shutdown()


def test_the_start_pose_waits_for_a_coasting_arm_to_come_to_rest() -> None:
    """An arm still moving after the last run's safe stop (drives enabled at zero torque) is
    not taken as at rest: the pose is believed once three frames agree within the noise
    margin (30 counts a period here), and an arm that never stops gives no pose."""
    bus = ScriptedDrives()
    hw = make_hardware(bus)
    coasting = [(1000 + s, 1000 - 200) for s in (0, 200, 350, 450, 500, 520, 530, 535, 537)]
    bus.replies.extend([tpdo(1, OP, c1, 0), tpdo(2, OP, c2, 0)] for c1, c2 in coasting)
    # steps 200, 150, 100, 50 are motion; 20, 10, 5, 2 are within the margin: the 3rd of those ends it
    assert hw.settle_pose(3, 20 * PERIOD) == (1535 * COUNT, 200 * COUNT)
    assert hw.link.syncs_sent == 8
    moving = ScriptedDrives()
    hw = make_hardware(moving)
    moving.replies.extend([tpdo(1, OP, 1000 + 40 * k, 0), tpdo(2, OP, 800, 0)] for k in range(20))
    assert hw.settle_pose(3, 20 * PERIOD) is None
