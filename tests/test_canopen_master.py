"""drivers/canopen_master.py (DriveLink): DriveLink.handle takes any frame a bus can deliver: it
books it or counts it, never raises."""

from __future__ import annotations

import can
from hypothesis import given
from hypothesis import strategies as st

from drivers.canopen_master import DriveLink
from drivers.protocol import ProtocolIds


def make_link() -> DriveLink:
    # handle() never touches the bus: a python-can virtual bus stands for one
    return DriveLink(can.Bus(interface="virtual", channel="test-drives"), ProtocolIds())


@st.composite
def frames(draw) -> can.Message:
    fd = draw(st.booleans())
    extended = draw(st.booleans())
    data = draw(st.binary(max_size=64 if fd else 8))
    can_id = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    return can.Message(arbitration_id=can_id, data=data, is_fd=fd, is_extended_id=extended,
                       is_remote_frame=draw(st.booleans()) and not fd,
                       is_error_frame=draw(st.booleans()), check=False)


@given(st.lists(frames(), max_size=20))
def test_any_frame_is_booked_or_counted(msgs: list[can.Message]) -> None:
    link = make_link()
    try:
        for msg in msgs:
            before = sum(link.counters.as_dict().values())
            fresh = link.handle(msg)
            counted = sum(link.counters.as_dict().values()) - before
            assert fresh in (0, 1, 2)
            assert counted <= 1
    finally:
        link.bus.shutdown()


def test_an_fd_frame_on_an_encoder_id_is_malformed_not_a_crash() -> None:
    link = make_link()
    try:
        tpdo1 = link.ids.tpdo1(link.drives[0].node)
        assert link.handle(can.Message(arbitration_id=tpdo1, data=bytes(64), is_fd=True,
                                       is_extended_id=False)) == 0
        assert link.counters.malformed == 1
        assert not link.drives[0].fresh
    finally:
        link.bus.shutdown()
