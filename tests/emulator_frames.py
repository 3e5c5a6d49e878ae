"""Frames to and from the emulator core (drivers/sr800sim/emulator.py) without a bus: a message,
SYNC, draining the outbox, and bringing both drives to Operation enabled over SDO, NMT and RPDO1.
Shared by the tests of the emulator and of its fault injection."""

from __future__ import annotations

import can

from drivers import cia402, protocol
from drivers.sr800sim.emulator import Emulator


def msg(cob: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


SYNC = msg(0x080, b"\x01")


def drain(emu: Emulator) -> list[tuple[float, int, bytes]]:
    out = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in emu.outbox]
    emu.outbox.clear()
    return out


def ready(emu: Emulator, torque: tuple[int, int] = (0, 0)) -> None:
    """CST over SDO, NMT start, then shutdown / switch on / enable through RPDO1 + SYNC."""
    for node in (1, 2):
        emu.receive(msg(0x600 + node, protocol.encode_sdo_download(0x6060, 0, b"\x0a")))
    emu.receive(msg(0x000, protocol.encode_nmt(protocol.NMT_START)))
    for controlword in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
        emu.receive(SYNC)
        rpdos(emu, controlword, torque)
    emu.receive(SYNC)
    assert all(cia402.state_of(d.statusword) is cia402.OPERATION_ENABLED for d in emu.drives)


def rpdos(emu: Emulator, controlword: int, torque: tuple[int, int]) -> None:
    emu.receive(msg(0x201, protocol.encode_rpdo1(controlword, torque[0])))
    emu.receive(msg(0x202, protocol.encode_rpdo1(controlword, torque[1])))
