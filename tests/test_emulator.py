"""drivers/sr800sim/emulator.py, bus.py and serve.py: the emulator core, its python-can plugin
(sr800sim) and its node loop."""

from __future__ import annotations

import struct
import threading

import can
import pytest
import yaml
from design_map import design_mapped
from emulator_frames import SYNC, drain, msg, ready, rpdos
from hypothesis import given
from hypothesis import strategies as st

import configs
from configs import Config
from drivers import cia402, protocol
from drivers.sr800sim.bus import SR800SimBus
from drivers.sr800sim.emulator import Emulator
from drivers.sr800sim.plant import SR800Plant
from drivers.sr800sim.serve import serve

US = 1e-6


def counts(cfg: Config, plant: SR800Plant) -> tuple[int, int]:
    sc = [protocol.JointScaling.from_config(j) for j in cfg.joints]
    return sc[0].rad_to_counts(float(plant.q[0])), sc[1].rad_to_counts(float(plant.q[1]))


def test_power_on_nmt_and_sync_frames_with_wire_timing():
    cfg = design_mapped()
    emu = Emulator(cfg)
    assert drain(emu) == [(65 * US, 0x701, b"\x00"), (130 * US, 0x702, b"\x00")]  # boot-up
    emu.receive(msg(0x000, protocol.encode_nmt(protocol.NMT_START)))  # 75 bits on the wire
    assert drain(emu) == [(270 * US, 0x701, b"\x05"), (335 * US, 0x702, b"\x05")]
    emu.receive(SYNC)
    plant = SR800Plant.of(cfg)
    plant.step((0.0, 0.0), 0.001)
    c1, c2 = counts(cfg, plant)
    frames = drain(emu)
    assert [cob for _, cob, _ in frames] == [0x181, 0x182]  # arbitration: lower id first
    assert [t for t, _, _ in frames] == pytest.approx([1200 * US, 1335 * US])  # SYNC 65 + 135 each
    assert frames[0][2] == protocol.encode_tpdo1(0x0240, c1, 0)
    assert frames[1][2] == protocol.encode_tpdo1(0x0240, c2, 0)
    assert emu.time_s == pytest.approx(0.001) and emu.k == 1
    rpdos(emu, cia402.CW_SHUTDOWN, (0, 0))
    emu.receive(SYNC)
    assert emu.bus_load == pytest.approx(0.525)  # SYNC + 2 TPDO + 2 RPDO
    assert [t for t, _, _ in drain(emu)] == pytest.approx([2200 * US, 2335 * US])


def test_sync_without_counter_and_a_busy_bus_delays_the_sync():
    emu = Emulator(design_mapped())
    drain(emu)
    emu.receive(msg(0x000, protocol.encode_nmt(protocol.NMT_START)))
    for _ in range(4):  # four SDO round trips: 8 x 135 us after the NMT + heartbeats
        emu.receive(msg(0x601, protocol.encode_sdo_upload(0x6041, 0)))
    assert drain(emu)[-1][0] == pytest.approx((335 + 8 * 135) * US)
    emu.receive(msg(0x080, b""))  # 55 bits, and it waits for the bus
    assert [t for t, _, _ in drain(emu)] == pytest.approx([(1415 + 55 + 135) * US, (1415 + 55 + 270) * US])


def test_torque_acts_from_the_sync_after_the_rpdo():
    """Positions equal a plant stepped directly with the same torques, one period late."""
    cfg = design_mapped()
    emu = Emulator(cfg)
    ready(emu)
    plant = SR800Plant.of(cfg)
    for _ in range(emu.k):
        plant.step((0.0, 0.0), 0.001)
    sc = [protocol.JointScaling.from_config(j) for j in cfg.joints]
    drain(emu)
    active = (0.0, 0.0)
    for k in range(300):
        units = (200 + k, -150)
        rpdos(emu, cia402.CW_ENABLE_OPERATION, units)
        emu.receive(SYNC)
        plant.step(active, 0.001)
        active = (sc[0].units_to_nm(units[0]), sc[1].units_to_nm(units[1]))
        (_, _, f1), (_, _, f2) = [f for f in drain(emu) if f[1] in (0x181, 0x182)]
        assert (protocol.decode_tpdo1(f1)[1:], protocol.decode_tpdo1(f2)[1:]) == (
            (counts(cfg, plant)[0], units[0]), (counts(cfg, plant)[1], units[1]))
    assert emu.plant.q.tolist() == plant.q.tolist()
    assert emu.plant.q[0] > 1.0 and emu.plant.q[1] < 1.0  # moved in the commanded directions


def test_lockstep_runs_are_bit_for_bit_identical():
    cfg = design_mapped({
        "plant": {"encoder_noise_counts": 2.0},
        "faults": dict(drop_rate=0.05, jitter_us=20.0, malformed_rate=0.02, encoder_glitch_rate=0.01,
                       error_frame_rate=0.02)})

    def run() -> list:
        emu = Emulator(cfg)
        ready(emu, (100, 50))
        for k in range(500):
            rpdos(emu, cia402.CW_ENABLE_OPERATION, (300 - k, 100))
            emu.receive(SYNC)
            while emu.release(None):  # jitter holds frames until the master listens
                pass
        return [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_error_frame) for m in emu.outbox]

    first = run()
    assert first == run()
    assert len(first) > 900


def test_heartbeats_every_producer_period_of_emulated_time():
    emu = Emulator(design_mapped())
    emu.receive(msg(0x000, protocol.encode_nmt(protocol.NMT_START)))
    drain(emu)
    beats = []
    for _ in range(1000):
        emu.receive(SYNC)
        beats += [(emu.k, cob) for _, cob, data in drain(emu) if cob in (0x701, 0x702)]
    assert beats == [(k, cob) for k in range(100, 1001, 100) for cob in (0x701, 0x702)]


def test_ignored_and_malformed_frames_are_counted():
    emu = Emulator(design_mapped())
    emu.receive(msg(0x000, protocol.encode_nmt(protocol.NMT_START)))
    emu.receive(can.Message(arbitration_id=0x201, data=bytes(4), is_extended_id=True))
    emu.receive(can.Message(arbitration_id=0x201, is_remote_frame=True, is_extended_id=False))
    emu.receive(can.Message(arbitration_id=0x88, is_error_frame=True))
    emu.receive(msg(0x123, b"\x01"))
    assert emu.stats["rx_ignored"] == 4
    emu.receive(msg(0x201, b"\x0f\x00\x00"))
    emu.receive(msg(0x080, b"\x00"))  # counter 0 is not a valid SYNC
    emu.receive(msg(0x601, b"\x40"))
    emu.receive(msg(0x000, b"\x01"))
    assert emu.stats["rx_malformed"] == 4 and emu.stats["syncs"] == 0


def test_master_heartbeat_supervision_through_the_emulator():
    cfg = design_mapped()
    emu = Emulator(cfg)
    ready(emu, (100, 100))
    emu.receive(msg(0x77F, b"\x05"))
    drain(emu)
    for _ in range(51):
        rpdos(emu, cia402.CW_ENABLE_OPERATION, (100, 100))
        emu.receive(SYNC)
    emcy = [(cob, protocol.decode_emcy(data)[0]) for _, cob, data in drain(emu) if cob in (0x81, 0x82)]
    assert emcy == [(0x81, protocol.EMCY_HEARTBEAT), (0x82, protocol.EMCY_HEARTBEAT)]
    assert all(d.torque_nm == 0.0 for d in emu.drives)


def test_wallclock_supervision_takes_torque_off_when_syncs_stop():
    emu = Emulator(design_mapped())
    emu.supervise_wallclock(100.0)  # before the first SYNC: nothing runs
    assert emu.k == 0
    ready(emu, (300, 300))
    drain(emu)
    k = emu.k
    for i in range(100):  # SYNCs keep coming (slowly): wall time does not matter
        rpdos(emu, cia402.CW_ENABLE_OPERATION, (300, 300))
        emu.receive(SYNC)
        emu.supervise_wallclock(200.0 + 0.01 * i)
    assert emu.k == k + 100 and emu.stats["free_run_ticks"] == 0
    drain(emu)
    wall = 200.99  # the last SYNC was seen at this wall time
    emu.supervise_wallclock(wall + 0.049)  # quiet for less than free_run_after_s (50 ms)
    assert emu.stats["free_run_ticks"] == 0
    emu.supervise_wallclock(wall + 0.0605)
    assert emu.stats["free_run_ticks"] == 60  # the drives' clock caught up with the wall clock
    frames = drain(emu)
    assert [cob for _, cob, _ in frames if cob in (0x81, 0x82)] == [0x81, 0x82]  # RPDO timeout
    assert not any(cob in (0x181, 0x182) for _, cob, _ in frames)  # no SYNC, no TPDO
    assert all(d.torque_nm == 0.0 for d in emu.drives)


def test_report_is_json_ready():
    emu = Emulator(design_mapped())
    report = emu.report()
    assert report["drives"][0] == {"node": 1, "nmt": protocol.HB_PRE_OPERATIONAL,
                                   "state": "switch on disabled",
                                   "statusword": 0x0240, "position": report["drives"][0]["position"],
                                   "torque_actual": 0, "error_code": 0}
    assert report["tx"] == 2 and "dropped" in report


# --- sr800sim: the emulator as a python-can interface -------------------------------------

def test_can_bus_sr800sim_from_dict_path_and_defaults(tmp_path):
    profile = tmp_path / "fast.yaml"
    profile.write_text(yaml.safe_dump({"protocol": {"producer_heartbeat_ms": 10}}))
    for config, beat_ms in ((None, 100), (str(profile), 10), (configs.load(profile), 10)):
        with can.Bus(interface="sr800sim", channel="sr800", config=config) as bus:
            assert isinstance(bus, SR800SimBus)
            assert bus.emulator.drives[0].heartbeat.producer_ms == beat_ms
            assert "sr800sim" in bus.channel_info
            got = bus.recv(0.0)
            assert (got.arbitration_id, bytes(got.data), got.channel) == (0x701, b"\x00", "sr800")


def test_sr800sim_filters_timeout_and_lockstep():
    cfg = design_mapped()
    with can.Bus(interface="sr800sim", config=cfg,
                 can_filters=[{"can_id": 0x182, "can_mask": 0x7FF, "extended": False}]) as bus:
        assert bus.recv(0.01) is None  # boot-ups filtered out, then nothing: None after the timeout
        bus.send(msg(0x000, protocol.encode_nmt(protocol.NMT_START)))
        bus.send(SYNC)
        got = bus.recv(0.0)
        assert got.arbitration_id == 0x182 and bus.recv(0.0) is None
    with pytest.raises(can.CanInitializationError):
        SR800SimBus(config={"loop": {"period_s": "fast"}})


def test_sr800sim_serves_a_receiver_thread():
    """A Notifier-style thread blocks in recv(); frames sent from another thread wake it."""
    bus = can.Bus(interface="sr800sim", config=design_mapped())
    got: list[int] = []
    done = threading.Event()

    def listen() -> None:
        while not done.is_set():
            m = bus.recv(1.0)
            if m is not None:
                got.append(m.arbitration_id)
                if len(got) == 6:
                    done.set()

    thread = threading.Thread(target=listen)
    thread.start()
    bus.send(msg(0x000, protocol.encode_nmt(protocol.NMT_START)))
    bus.send(SYNC)
    assert done.wait(5.0)
    thread.join(5.0)
    bus.shutdown()
    assert got == [0x701, 0x702, 0x701, 0x702, 0x181, 0x182]
    with pytest.raises(can.CanOperationError):
        bus.send(SYNC)


def test_shutdown_wakes_a_blocked_recv():
    bus = can.Bus(interface="sr800sim", config=design_mapped())
    while bus.recv(0.0) is not None:
        pass
    result: list = []

    def wait() -> None:
        try:
            bus.recv(None)
        except can.CanOperationError as err:
            result.append(err)

    thread = threading.Thread(target=wait)
    thread.start()
    bus.shutdown()
    thread.join(5.0)
    assert not thread.is_alive() and len(result) == 1


# --- the emulator as its own node on a bus ------------------------------------------------

def test_serve_on_a_virtual_bus():
    cfg = design_mapped()
    drives = can.Bus(interface="virtual", channel="t_serve")
    master = can.Bus(interface="virtual", channel="t_serve")
    stop = threading.Event()
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(serve(drives, Emulator(cfg), stop)))
    thread.start()
    try:
        assert [master.recv(5.0).arbitration_id for _ in range(2)] == [0x701, 0x702]
        master.send(msg(0x601, protocol.encode_sdo_upload(0x1000, 0)))
        reply = master.recv(5.0)
        assert reply.arbitration_id == 0x581
        command, _, _, data4 = protocol.decode_sdo(bytes(reply.data))
        assert struct.unpack("<I", protocol.sdo_expedited_payload(command, data4))[0] == 0x20192
        master.send(msg(0x000, protocol.encode_nmt(protocol.NMT_START)))
        master.send(SYNC)
        ids = sorted(master.recv(5.0).arbitration_id for _ in range(4))
        assert ids == [0x181, 0x182, 0x701, 0x702]
    finally:
        stop.set()
        thread.join(5.0)
        drives.shutdown()
        master.shutdown()
    assert result["syncs"] == 1 and result["send_errors"] == 0 and result["sent"] == 7


class FullQueueBus:
    """A bus whose transmit queue is always full (ENOBUFS)."""

    def __init__(self) -> None:
        self.calls = 0

    def send(self, msg: can.Message) -> None:
        raise can.CanOperationError("Transmit buffer full", error_code=105)

    def recv(self, timeout: float) -> can.Message | None:
        self.calls += 1
        return SYNC if self.calls == 1 else None


def test_serve_counts_send_errors_and_stops_on_a_callable():
    bus = FullQueueBus()
    result = serve(bus, Emulator(design_mapped()), lambda: bus.calls >= 3, poll_s=0.0)
    assert result["send_errors"] == 2 and result["sent"] == 0 and result["syncs"] == 1


@given(st.floats(allow_nan=False), st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans())
def test_emulated_frames_are_the_keyword_built_message(stamp, cob, data, as_bytearray):
    """The emulator fills its replies' slots itself instead of calling can.Message(...)
    (cheaper): every attribute must be what the keyword form gives, a bytearray taken as it
    is (as the constructor takes it) and bytes copied into one."""
    from drivers.sr800sim.emulator import _frame

    given_data = bytearray(data) if as_bytearray else data
    fast = _frame(stamp, cob, given_data)
    slow = can.Message(timestamp=stamp, arbitration_id=cob, data=given_data, is_extended_id=False)
    assert type(fast) is can.Message
    assert {a: getattr(fast, a) for a in can.Message.__slots__ if a != "__weakref__"} == \
        {a: getattr(slow, a) for a in can.Message.__slots__ if a != "__weakref__"}
    assert type(fast.data) is bytearray and fast.dlc == len(data)
    assert (fast.data is given_data) == as_bytearray == (slow.data is given_data)
    assert fast.equals(slow, timestamp_delta=None)


def test_recv_waits_out_its_timeout_and_filters():
    """sr800sim's recv (BusABC.recv's retry loop left out): a frame no filter wants is never
    returned, an empty bus returns None after the timeout, None waits until a frame comes."""
    cfg = configs.load(None)
    bus = SR800SimBus(config=cfg, can_filters=[{"can_id": 0x701, "can_mask": 0x7FF, "extended": False}])
    try:
        assert bus.recv(0.0) is not None          # node 1's boot-up (0x701) passes
        assert bus.recv(0.01) is None              # node 2's (0x702) is filtered out, then empty
        got = []
        t = threading.Thread(target=lambda: got.append(bus.recv(None)))
        t.start()
        bus.send(msg(0x000, b"\x81\x01"))          # NMT reset node 1: it boots again
        t.join(5.0)
        assert got and got[0].arbitration_id == 0x701 and got[0].channel == bus.channel
    finally:
        bus.shutdown()
