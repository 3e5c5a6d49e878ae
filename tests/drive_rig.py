"""One emulated drive (drivers/sr800sim/drive.py's Drive) on a test bench: its frames, SDO
reads and writes, RPDO1 and SYNC, and its clock in integer µs. Shared by the tests of the drive,
of the master's CiA 402 profile against it, and of PDO mapping."""

from __future__ import annotations

import struct

import configs
from drivers import cia402, protocol
from drivers.sr800sim.drive import Drive, DriveSettings
from drivers.sr800sim.power import OPERATION_ENABLED


class Rig:
    """One drive, its frames, and its clock in integer µs (1 ms SYNC period)."""

    def __init__(self, **proto) -> None:
        self.cfg = configs.from_mapping({"protocol": proto})
        self.tx: list[tuple[int, int, bytes]] = []
        self.drive = Drive(DriveSettings.commissioned(self.cfg.protocol, self.cfg.joints[0], 0,
                                                      self.cfg.loop.period_s), self.tx)
        self.now_us = 0
        self.drive.boot(0)

    def frames(self) -> list[tuple[int, bytes]]:
        out = [(cob, data) for _, cob, data in self.tx]
        self.tx.clear()
        return out

    def sync(self, heard: bool = True, position: int = 0) -> list[tuple[int, bytes]]:
        self.now_us += 1000
        self.drive.on_sync(self.now_us, position, 0, heard)
        return self.frames()

    def sdo(self, request: bytes) -> tuple[int, int, int, bytes]:
        self.frames()
        assert self.drive.on_sdo(request)
        (cob, data), = self.frames()
        assert cob == 0x581
        return protocol.decode_sdo(data)

    def write(self, index: int, sub: int, fmt: str, value: int) -> int:
        """0 if the drive accepted it, else the abort code."""
        command, i, s, data4 = self.sdo(protocol.encode_sdo_download(index, sub, struct.pack(fmt, value)))
        assert (i, s) == (index, sub)
        if command == protocol.SDO_ABORT:
            return struct.unpack("<I", data4)[0]
        return 0 if command == 0x60 else -1

    def read(self, index: int, sub: int, fmt: str) -> int:
        command, i, s, data4 = self.sdo(protocol.encode_sdo_upload(index, sub))
        assert command != protocol.SDO_ABORT, hex(struct.unpack("<I", data4)[0])
        assert (i, s) == (index, sub)
        value = protocol.sdo_expedited_payload(command, data4)
        assert len(value) == struct.calcsize(fmt)
        return struct.unpack(fmt, value)[0]

    def abort(self, request: bytes) -> int:
        command, _, _, data4 = self.sdo(request)
        assert command == protocol.SDO_ABORT
        return struct.unpack("<I", data4)[0]

    def rpdo(self, controlword: int, torque: int = 0) -> None:
        assert self.drive.on_rpdo(protocol.encode_rpdo1(controlword, torque))

    def start(self) -> None:
        self.drive.on_nmt(protocol.NMT_START, self.now_us)
        self.frames()

    def enable(self, torque: int = 0) -> None:
        """CST, NMT start, shutdown -> switch on -> enable, each through RPDO1 + SYNC."""
        assert self.write(0x6060, 0, "<b", cia402.MODE_CST) == 0
        self.start()
        for controlword in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
            self.rpdo(controlword, torque)
            self.sync()
        assert self.drive.state == OPERATION_ENABLED
