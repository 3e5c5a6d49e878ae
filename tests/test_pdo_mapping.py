"""configs/pdo.py, drivers/canopen_startup.py and drivers/sr800sim/pdo.py: PDO mapping (issue 17):
the emulated drive keeps CiA 301's rules, the bridge maps it at bring-up and reads every object
back, and a drive left unmapped stops the bring-up by name."""

from __future__ import annotations

import struct

import can
import pytest
from drive_rig import Rig
from hypothesis import given, settings
from hypothesis import strategies as st

import configs
from configs import ConfigError
from configs.pdo import OBJ_TORQUE_ACTUAL
from drivers import cia402, protocol
from drivers.canopen_startup import StartupError
from drivers.sr800sim.drive import Drive, DriveSettings
from drivers.sr800sim.emulator import Emulator
from drivers.sr800sim.errors import EmulatorError
from hil.runtime.pacing import LockstepPacer
from hil.runtime.run import build_hardware

CFG = configs.load()
SW_POS_TQ = list(protocol.TPDO1_LAYOUT)


def emulator_rig() -> Rig:
    """One drive as the emulator powers it up: its own mapping, not the bridge's."""
    rig = Rig()
    s = rig.drive.settings
    rig.drive = Drive(
        DriveSettings.commissioned(rig.cfg.protocol, rig.cfg.joints[0], 0, 0.001, CFG.emulator), rig.tx
    )
    rig.drive.boot(0)
    assert s.node == rig.drive.node
    return rig


def enable_factory_mapped(rig: Rig) -> None:
    """The CiA 402 enable sequence in the factory RPDO1 layout: target torque, controlword."""
    assert rig.write(0x6060, 0, "<b", cia402.MODE_CST) == 0
    rig.start()
    for controlword in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
        assert rig.drive.on_rpdo(struct.pack("<hH", 40, controlword))
        rig.sync()


def test_a_factory_mapped_drive_sends_and_takes_its_own_layout() -> None:
    rig = emulator_rig()
    enable_factory_mapped(rig)
    assert rig.drive.on_rpdo(struct.pack("<hH", 40, cia402.CW_ENABLE_OPERATION))
    (data,) = [d for cob, d in rig.sync(position=123456) if cob == 0x181]
    assert struct.unpack("<HhI", data) == (rig.drive.statusword, 40, 123456)  # statusword, torque, position
    assert rig.read(0x1A00, 0, "<B") == 3 and rig.read(0x1A00, 3, "<I") == 0x60640020


def test_cia301_mapping_sequence_and_its_refusals() -> None:
    rig = emulator_rig()
    d = rig.drive
    assert rig.write(0x1A00, 0, "<B", 0) == protocol.SDO_ABORT_UNSUPPORTED  # PDO still exists
    assert rig.write(0x1800, 1, "<I", 0x185) == protocol.SDO_ABORT_VALUE_RANGE  # id change while valid
    assert rig.write(0x1800, 1, "<I", 0x181 | 0x20000000) == protocol.SDO_ABORT_VALUE_RANGE  # 29-bit
    assert rig.write(0x1800, 1, "<I", 0x181 | protocol.PDO_INVALID) == 0
    assert rig.write(0x1A00, 1, "<I", 0x60640020) == protocol.SDO_ABORT_UNSUPPORTED  # sub 0 not 0 yet
    assert rig.write(0x1A00, 0, "<B", 0) == 0
    assert (
        rig.write(0x1A00, 1, "<I", 0x60400010) == protocol.SDO_ABORT_NOT_MAPPABLE
    )  # controlword into a TPDO
    assert rig.write(0x1A00, 1, "<I", 0x60640010) == protocol.SDO_ABORT_NOT_MAPPABLE  # wrong length
    assert rig.write(0x1A00, 1, "<I", 0x60640020) == 0
    assert rig.write(0x1A00, 2, "<I", 0x60640020) == 0
    assert rig.write(0x1A00, 3, "<I", 0x60640020) == 0
    assert rig.write(0x1A00, 0, "<B", 3) == protocol.SDO_ABORT_PDO_LENGTH  # 96 bits
    assert rig.write(0x1A00, 0, "<B", 9) == protocol.SDO_ABORT_PDO_LENGTH
    for sub, entry in enumerate(SW_POS_TQ, 1):
        assert rig.write(0x1A00, sub, "<I", entry) == 0
    assert rig.write(0x1A00, 0, "<B", 3) == 0
    assert rig.write(0x1800, 2, "<B", 0) == protocol.SDO_ABORT_VALUE_RANGE  # SYNC-driven types only
    assert rig.write(0x1800, 2, "<B", 2) == 0  # every 2nd SYNC
    enable_factory_mapped(rig)
    assert not [c for c, _ in rig.sync() if c == 0x181]  # still invalid
    assert rig.write(0x1800, 1, "<I", 0x181) == 0
    sent = [[data for cob, data in rig.sync(position=-7) if cob == 0x181] for _ in range(4)]
    assert [len(s) for s in sent] == [0, 1, 0, 1]
    assert protocol.decode_tpdo1(sent[1][0]) == (d.statusword, -7, 40)
    d.on_nmt(protocol.NMT_RESET_COMMUNICATION, rig.now_us)  # back to the factory mapping
    assert rig.read(0x1A00, 2, "<I") == 0x60770010 and rig.read(0x1800, 2, "<B") == 1


@settings(max_examples=150)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(
                [
                    (0x1400, 1, "<I"),
                    (0x1400, 2, "<B"),
                    (0x1600, 0, "<B"),
                    (0x1600, 1, "<I"),
                    (0x1600, 2, "<I"),
                    (0x1800, 1, "<I"),
                    (0x1A00, 0, "<B"),
                    (0x1A00, 1, "<I"),
                ]
            ),
            st.integers(0, 2**32 - 1),
        ),
        max_size=12,
    )
)
def test_any_sdo_writes_leave_a_mapping_the_drive_can_send(writes) -> None:
    rig = emulator_rig()
    for (index, sub, fmt), value in writes:
        rig.write(index, sub, fmt, value & (0xFF if fmt == "<B" else 0xFFFFFFFF))
    rig.start()
    rig.sync()
    for pdo in (rig.drive.tpdo, rig.drive.rpdo):
        if pdo.codec is not None:
            assert pdo.codec[0].size * 8 <= 64
    assert rig.drive.on_rpdo(bytes(8)) in (True, False)


def _bus_and_hardware(*sets: str):
    config = configs.load(None, ["log.raw_frames=false", *sets])
    bus = can.Bus(interface="sr800sim", channel="pdo", config=config)
    return config, bus, build_hardware(config, bus, LockstepPacer(config.loop.period_s), None)


def test_the_bridge_maps_a_factory_mapped_emulator_and_reads_positions_right() -> None:
    config, bus, hw = _bus_and_hardware()
    try:
        assert hw.configure(2.0) == []
        for d in bus.emulator.drives:
            assert d.tpdo.entries[1:4] == SW_POS_TQ and d.rpdo.entries[1:3] == list(protocol.RPDO1_LAYOUT)
        hw.activate(False, 2.0)
        pose = hw.settle_pose(3, 0.1)
        truth = bus.emulator.plant.q.tolist()
        scaling = hw.scaling
        assert pose == tuple(
            sc.counts_to_rad(sc.rad_to_counts(q)) for sc, q in zip(scaling, truth, strict=True)
        )
    finally:
        bus.shutdown()


def test_with_mapping_only_checked_an_unmapped_drive_stops_bring_up_naming_the_object() -> None:
    _, bus, hw = _bus_and_hardware("protocol.pdo_mapping=check")
    try:
        with pytest.raises(
            StartupError,
            match=r"node 1: PDO object 0x1600:1 reads 0x60710010, expected "
            r"0x60400010 \(protocol.rpdo1_map\[0\]\)",
        ):
            hw.configure(2.0)
        assert bus.emulator.stats["syncs"] == 0  # nothing cyclic ever ran
    finally:
        bus.shutdown()


def test_a_drive_refusing_the_mapping_stops_bring_up_with_its_abort_code() -> None:
    _, bus, hw = _bus_and_hardware()
    tpdo = bus.emulator.drives[1].tpdo  # node 2 cannot put its torque actual into a PDO
    tpdo.mappable = {i: kind for i, kind in tpdo.mappable.items() if i != OBJ_TORQUE_ACTUAL}
    try:
        with pytest.raises(
            StartupError,
            match=r"^node 2: SDO 0x1A00:3 aborted, code 0x06040041 "
            r"\(object cannot be mapped to the PDO\)$",
        ):
            hw.configure(2.0)
    finally:
        bus.shutdown()


def test_a_reordered_mapping_with_an_extra_object_is_decoded_by_its_own_codec() -> None:
    tpdo = "[0x60640020, 0x606C0020]"  # needs statusword and torque too: refused by the config
    with pytest.raises(ConfigError, match="protocol.tpdo1_map"):
        configs.load(None, [f"protocol.tpdo1_map={tpdo}"])
    codec = protocol.PdoCodec.of((0x60770010, 0x60640020, 0x60410010), (0x60710010, 0x60400010))
    assert codec.unpack(struct.pack("<hiH", -5, 70000, 0x1237)) == (0x1237, 70000, -5)
    buf = bytearray(4)
    codec.pack_rpdo_into(buf, 0, 0x000F, -300)
    assert struct.unpack("<hH", buf) == (-300, 0x000F)
    sets = [
        "protocol.tpdo1_map=[0x60770010, 0x60640020, 0x60410010]",
        "protocol.rpdo1_map=[0x60710010, 0x60400010]",
    ]
    _, bus, hw = _bus_and_hardware(*sets)
    try:
        hw.configure(2.0)
        hw.activate(False, 2.0)
        assert hw.settle_pose(3, 0.1) is not None and min(hw.state.q) > 0.99
    finally:
        bus.shutdown()


def test_a_bad_emulator_factory_mapping_is_a_config_error_naming_the_key() -> None:
    with pytest.raises(can.CanInitializationError, match="emulator.tpdo1_map"):
        can.Bus(interface="sr800sim", config={"emulator": {"tpdo1_map": [0x60400010]}})
    cfg = configs.from_mapping({"emulator": {"rpdo1_map": [0x60400010] * 9}})
    with pytest.raises(EmulatorError) as refused:  # the emulator's own error, a ConfigError
        Emulator(cfg)
    assert isinstance(refused.value, ConfigError)
    assert str(refused.value) == ("config key 'emulator.rpdo1_map': the emulated drive refuses this "
                                  "mapping (more than 8 entries)")
