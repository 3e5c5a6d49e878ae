"""drivers/protocol.py: codecs and scaling, every frame round-trips, wrong lengths give None."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

import configs
from drivers import protocol

u8, u16, u32 = (st.integers(0, 2**n - 1) for n in (8, 16, 32))
i16, i32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)


def wrong_length(good: int) -> st.SearchStrategy[bytes]:
    return st.binary(max_size=12).filter(lambda b: len(b) != good)


@given(st.none() | st.integers(1, 240))
def test_sync_round_trip(counter):
    assert protocol.decode_sync(protocol.encode_sync(counter)) == counter


@given(st.binary(min_size=1, max_size=8))
def test_sync_malformed(data):
    if len(data) == 1 and 1 <= data[0] <= 240:
        return
    assert protocol.decode_sync(data) is False


def test_sync_counter_wraps():
    assert [protocol.next_sync_counter(c) for c in (1, 239, 240)] == [2, 240, 1]


@given(u8, u8)
def test_nmt_round_trip(command, node):
    assert protocol.decode_nmt(protocol.encode_nmt(command, node)) == (command, node)


@given(u8)
def test_heartbeat_round_trip(state):
    assert protocol.decode_heartbeat(protocol.encode_heartbeat(state)) == state


@given(u16, i32, i16)
def test_tpdo1_round_trip(statusword, position, torque):
    data = protocol.encode_tpdo1(statusword, position, torque)
    assert len(data) == 8
    assert protocol.decode_tpdo1(data) == (statusword, position, torque)


@given(u16, i16)
def test_rpdo1_round_trip(controlword, torque):
    data = protocol.encode_rpdo1(controlword, torque)
    assert len(data) == 4
    assert protocol.decode_rpdo1(data) == (controlword, torque)


@given(u16, u8, st.binary(min_size=5, max_size=5))
def test_emcy_round_trip(code, register, vendor):
    assert protocol.decode_emcy(protocol.encode_emcy(code, register, vendor)) == (code, register, vendor)


@given(u16, u8, st.binary(min_size=1, max_size=4))
def test_sdo_expedited_round_trips(index, sub, value):
    for encode, ccs in ((protocol.encode_sdo_download, 1), (protocol.encode_sdo_upload_response, 2)):
        command, i, s, data4 = protocol.decode_sdo(encode(index, sub, value))
        assert (command >> 5, i, s) == (ccs, index, sub)
        assert protocol.sdo_expedited_payload(command, data4) == value


@given(u16, u8, u32)
def test_sdo_upload_download_response_and_abort(index, sub, code):
    assert protocol.decode_sdo(protocol.encode_sdo_upload(index, sub)) == (0x40, index, sub, b"\0" * 4)
    reply = protocol.encode_sdo_download_response(index, sub)
    assert protocol.decode_sdo(reply) == (0x60, index, sub, b"\0" * 4)
    command, i, s, data4 = protocol.decode_sdo(protocol.encode_sdo_abort(index, sub, code))
    assert (command, i, s, int.from_bytes(data4, "little")) == (protocol.SDO_ABORT, index, sub, code)


def test_sdo_download_refuses_non_expedited_sizes():
    for value in (b"", b"12345"):
        with pytest.raises(ValueError):
            protocol.encode_sdo_download(0x6040, 0, value)


@given(wrong_length(8), wrong_length(4), wrong_length(2), wrong_length(1))
def test_wrong_lengths_decode_to_none(eight, four, two, one):
    assert protocol.decode_tpdo1(eight) is None
    assert protocol.decode_emcy(eight) is None
    assert protocol.decode_sdo(eight) is None
    assert protocol.decode_rpdo1(four) is None
    assert protocol.decode_nmt(two) is None
    assert protocol.decode_heartbeat(one) is None


def test_ids_of_the_default_profile():
    ids = protocol.ProtocolIds.from_config(configs.load().protocol)
    assert ids.master_ids() == [0x181, 0x081, 0x701, 0x581, 0x182, 0x082, 0x702, 0x582]
    assert ids.drive_ids() == [0x000, 0x080, 0x201, 0x601, 0x202, 0x602, 0x77F]
    assert ids.master_heartbeat == 0x77F


SCALINGS = [protocol.JointScaling(8192, 50.0, 1, 0, 40.0, 2500),
            protocol.JointScaling(8192, 50.0, -1, 1234, 20.0, 2500),
            protocol.JointScaling(4096, 101.0, 1, -77, 7.5, 3000)]


@pytest.mark.parametrize("sc", SCALINGS)
@given(counts=st.integers(-(2**26), 2**26))
def test_counts_rad_counts_is_exact(sc, counts):
    assert sc.rad_to_counts(sc.counts_to_rad(counts)) == counts


@pytest.mark.parametrize("sc", SCALINGS)
@given(rad=st.floats(-10.0, 10.0))
def test_encoder_floors_to_one_count(sc, rad):
    below = sc.direction * (rad - sc.counts_to_rad(sc.rad_to_counts(rad)))  # what floor cut off
    assert -1e-6 * sc.rad_per_count - 1e-12 <= below < sc.rad_per_count * (1 + 1e-9)


@pytest.mark.parametrize("sc", SCALINGS)
@given(units=st.integers(-2500, 2500))
def test_torque_units_round_trip(sc, units):
    units = max(-sc.max_torque_permille, min(sc.max_torque_permille, units))
    assert sc.nm_to_units(sc.units_to_nm(units)) == units


def test_torque_saturates_and_never_sends_nan():
    sc = SCALINGS[0]
    assert sc.nm_to_units(1e9) == 2500 and sc.nm_to_units(-1e9) == -2500
    assert sc.nm_to_units(math.nan) == 0
    assert sc.units_to_nm(1000) == pytest.approx(40.0)
