"""python-can's socketcan interface on a real vcan0: the ground the bridge tests stand on."""

from __future__ import annotations

import select
import socket
import struct
import subprocess

import can
import pytest
from candump import Candump

pytestmark = pytest.mark.vcan

_FRAME = struct.Struct("=IB3x8s")  # struct can_frame


def _msg(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def test_two_buses_exchange_frames(open_bus) -> None:
    a, b = open_bus(), open_bus()
    a.send(_msg(0x080))
    a.send(_msg(0x181, bytes(range(8))))
    got = [b.recv(2.0), b.recv(2.0)]
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x080, b""), (0x181, bytes(range(8)))]
    b.send(_msg(0x201, b"\x0f\x00\x10\x00"))
    back = a.recv(2.0)
    assert back is not None and back.arbitration_id == 0x201 and back.channel == "vcan0"


def test_receive_filters_are_applied_in_the_kernel(open_bus) -> None:
    sender = open_bus()
    filtered = open_bus(can_filters=[{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    assert filtered._is_filtered, "python-can fell back to filtering in Python"
    raw = filtered.socket.getsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, 8)
    can_id, can_mask = struct.unpack("=II", raw)
    assert (can_id, can_mask & 0x7FF) == (0x181, 0x7FF)
    for can_id in (0x180, 0x182, 0x181, 0x281):
        sender.send(_msg(can_id, b"\x01"))
    # read the socket itself, below python-can: only what the kernel let through arrives
    ids = []
    while select.select([filtered.socket], [], [], 0.5)[0]:
        ids.append(_FRAME.unpack(filtered.socket.recv(_FRAME.size))[0])
    assert ids == [0x181]


def test_candump_captures_every_frame(open_bus, tmp_path) -> None:
    sent = [_msg(0x080), _msg(0x181, bytes(8)), _msg(0x201, b"\x0f\x00\xe8\x03"), _msg(0x701, b"\x05")]
    bus = open_bus()
    with Candump(tmp_path / "dump.log") as dump:
        for m in sent:
            bus.send(m)
        got = dump.stop()
    def pairs(frames: list[can.Message]) -> list[tuple[int, bytes]]:
        return [(m.arbitration_id, bytes(m.data)) for m in frames]

    assert pairs(got) == pairs(sent)


def test_error_frames_cross_vcan(open_bus) -> None:
    """vcan carries frames with CAN_ERR_FLAG (cansend's `20000040#...`): that is how the
    lane injects bus-off and other error frames. python-can receives them unless told not to."""
    listener, deaf = open_bus(), open_bus(ignore_rx_error_frames=True)
    subprocess.run(["cansend", "vcan0", "20000040#0000000000000000"], check=True)
    err = listener.recv(2.0)
    assert err is not None and err.is_error_frame and err.arbitration_id == 0x040  # CAN_ERR_BUSOFF
    assert deaf.recv(0.3) is None
