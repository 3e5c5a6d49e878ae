"""configs/sr800.dbc and drivers/protocol.py agree: cantools decodes codec frames to the same values."""

from __future__ import annotations

import struct
from pathlib import Path

import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

import configs
from drivers import cia402, protocol

DBC = Path(__file__).resolve().parent.parent / "configs" / "sr800.dbc"
db = cantools.database.load_file(str(DBC))
cfg = configs.load()
ids = protocol.ProtocolIds.from_config(cfg.protocol)
scalings = [protocol.JointScaling.from_config(j) for j in cfg.joints]

u8, u16, u32 = (st.integers(0, 2**n - 1) for n in (8, 16, 32))
i16, i32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)
joint = st.sampled_from([0, 1])


def raw(cob: int, data: bytes) -> dict:
    return db.decode_message(cob, data, decode_choices=False, scaling=False)


def test_every_profile_frame_is_in_the_dbc_with_the_codec_length():
    lengths = {ids.nmt_id: 2, ids.sync_id: 1, ids.master_heartbeat: 1}
    for node in ids.nodes:
        lengths |= {ids.tpdo1(node): 8, ids.rpdo1(node): 4, ids.emcy(node): 8, ids.heartbeat(node): 1,
                    ids.sdo_request(node): 8, ids.sdo_response(node): 8}
    assert {m.frame_id: m.length for m in db.messages} == lengths


@given(joint, u16, i32, i16)
def test_tpdo1(j, statusword, position, torque):
    cob = ids.tpdo1(ids.nodes[j])
    data = protocol.encode_tpdo1(statusword, position, torque)
    name = f"J{j + 1}"
    assert raw(cob, data) == {f"Statusword_{name}": statusword, f"PositionActual_{name}": position,
                              f"TorqueActual_{name}": torque}
    physical = db.decode_message(cob, data)
    sc = scalings[j]
    rad = sc.counts_to_rad(position)
    assert physical[f"PositionActual_{name}"] == pytest.approx(rad, rel=1e-12, abs=1e-12)
    assert physical[f"TorqueActual_{name}"] == pytest.approx(sc.units_to_nm(torque), rel=1e-12, abs=1e-12)


@given(joint, u16, i16)
def test_rpdo1(j, controlword, torque):
    cob = ids.rpdo1(ids.nodes[j])
    name = f"J{j + 1}"
    data = protocol.encode_rpdo1(controlword, torque)
    assert raw(cob, data) == {f"Controlword_{name}": controlword, f"TargetTorque_{name}": torque}
    nm = db.decode_message(cob, data)[f"TargetTorque_{name}"]
    assert nm == pytest.approx(scalings[j].units_to_nm(torque), rel=1e-12, abs=1e-12)
    assert db.encode_message(cob, {f"Controlword_{name}": controlword, f"TargetTorque_{name}": nm},
                             strict=False) == data


@given(joint, u16, u8, st.binary(min_size=5, max_size=5))
def test_emcy(j, code, register, vendor):
    cob = ids.emcy(ids.nodes[j])
    name = f"J{j + 1}"
    assert raw(cob, protocol.encode_emcy(code, register, vendor)) == {
        f"ErrorCode_{name}": code, f"ErrorRegister_{name}": register,
        f"Vendor_{name}": int.from_bytes(vendor, "little")}


@given(u8, u8, st.integers(1, 240), st.sampled_from([0x00, 0x04, 0x05, 0x7F]))
def test_nmt_sync_heartbeat(command, node, counter, state):
    assert raw(ids.nmt_id, protocol.encode_nmt(command, node)) == {"NMT_Command": command, "NMT_Node": node}
    assert raw(ids.sync_id, protocol.encode_sync(counter)) == {"SYNC_Counter": counter}
    assert raw(ids.master_heartbeat, protocol.encode_heartbeat(state)) == {"NMT_State_Master": state}
    for j, n in enumerate(ids.nodes):
        assert raw(ids.heartbeat(n), protocol.encode_heartbeat(state)) == {f"NMT_State_J{j + 1}": state}


@given(joint, u16, u8, st.binary(min_size=1, max_size=4), u32)
def test_sdo(j, index, sub, value, code):
    n, name = ids.nodes[j], f"J{j + 1}"
    data = protocol.encode_sdo_download(index, sub, value)
    assert raw(ids.sdo_request(n), data) == {
        f"SDOReq_Command_{name}": data[0], f"SDOReq_Index_{name}": index, f"SDOReq_Subindex_{name}": sub,
        f"SDOReq_Data_{name}": int.from_bytes(value.ljust(4, b"\0"), "little")}
    decoded = raw(ids.sdo_response(n), protocol.encode_sdo_abort(index, sub, code))
    assert decoded[f"SDORsp_Command_{name}"] == protocol.SDO_ABORT and decoded[f"SDORsp_Data_{name}"] == code


def test_value_tables_name_the_protocol_constants():
    rpdo = db.get_message_by_frame_id(ids.rpdo1(1))
    choices = {str(v): k for k, v in rpdo.get_signal_by_name("Controlword_J1").choices.items()}
    assert choices == {"DisableVoltage": cia402.CW_DISABLE_VOLTAGE, "QuickStop": cia402.CW_QUICK_STOP,
                       "Shutdown": cia402.CW_SHUTDOWN, "SwitchOn": cia402.CW_SWITCH_ON,
                       "EnableOperation": cia402.CW_ENABLE_OPERATION, "FaultReset": cia402.CW_FAULT_RESET}
    hb = db.get_message_by_frame_id(ids.heartbeat(1)).get_signal_by_name("NMT_State_J1").choices
    assert {str(v): k for k, v in hb.items()} == {
        "BootUp": protocol.HB_BOOTUP, "Stopped": protocol.HB_STOPPED,
                                                   "Operational": protocol.HB_OPERATIONAL,
                                                   "PreOperational": protocol.HB_PRE_OPERATIONAL}
    emcy = db.get_message_by_frame_id(ids.emcy(1)).get_signal_by_name("ErrorCode_J1").choices
    codes = {protocol.EMCY_RPDO_TIMEOUT, protocol.EMCY_HEARTBEAT, protocol.EMCY_MOTOR, protocol.EMCY_NO_ERROR}
    assert codes <= set(emcy)


def test_the_shipped_dbc_is_the_one_generated_from_the_default_config(tmp_path):
    from drivers.dbcgen import SHIPPED, dbc_text, main

    assert SHIPPED == DBC and DBC.read_text() == dbc_text(cfg)
    out = tmp_path / "d.dbc"
    assert main(["--out", str(out)]) == 0 and out.read_text() == DBC.read_text()
    assert main(["--set", "loop.period_s=0"]) == 2


@given(i32, i16, u16)
def test_a_dbc_generated_for_another_mapping_and_scaling_decodes_that_codec(position, torque, statusword):
    from drivers.dbcgen import dbc_text

    joints = configs.to_dict(cfg)["joints"]
    joints[1].update(direction=-1, zero_offset_counts=1000)
    other = configs.from_mapping({"joints": joints, "protocol": {
        "tpdo1_map": [0x60770010, 0x60640020, 0x60410010], "rpdo1_map": [0x60710010, 0x60400010]}})
    other_db = cantools.database.load_string(dbc_text(other), database_format="dbc")
    codec = protocol.PdoCodec.of(other.protocol.tpdo1_map, other.protocol.rpdo1_map)
    data = struct.pack("<hiH", torque, position, statusword)
    assert codec.unpack(data) == (statusword, position, torque)
    decoded = other_db.decode_message(ids.tpdo1(2), data)
    sc = protocol.JointScaling.from_config(other.joints[1])
    assert decoded["PositionActual_J2"] == pytest.approx(sc.counts_to_rad(position), rel=1e-12, abs=1e-12)
    assert decoded["TorqueActual_J2"] == pytest.approx(sc.units_to_nm(torque), rel=1e-12, abs=1e-12)
    assert decoded["Statusword_J2"] == statusword
