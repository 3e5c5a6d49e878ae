"""The emulated drive's object dictionary: every object it serves, its type, how its value is
read and what a download does. One table: the SDO server (drivers/sr800sim/sdo.py) serves it,
the PDOs map from it and drivers/sr800sim/eds.py writes the EDS from it.

A reader takes the drive and gives the value; a writer takes the drive and the value and
gives an SDO abort code (0: taken). Writers name the drive's own methods, so this table holds
no behaviour beyond "store it if in range".
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter
from typing import TYPE_CHECKING, Any

from configs.pdo import OBJ_CONTROLWORD, OBJ_TARGET_TORQUE
from drivers import protocol
from drivers.sr800sim.power import MODE_CST

if TYPE_CHECKING:
    from drivers.sr800sim.drive import Drive

Reader = Callable[["Drive"], Any]   # an int, or bytes for an Octets kind
Writer = Callable[["Drive", Any], int]

DEVICE_TYPE = 0x00020192     # CiA 402 servo drive
SUPPORTED_MODES = 1 << 9     # 0x6502: cyclic synchronous torque only
VENDOR_ID = 0x00000000       # an emulator has no CiA vendor id
PRODUCT_CODE = 0x00000800    # "SR-800"
REVISION = 0x00010000
DEVICE_NAME = b"SR-800 emulated servo amplifier"   # 0x1008: the EDS's ProductName
SOFTWARE_VERSION = b"sr800sim 1.0"                 # 0x100A: revision 1.0
RECORD_LIMIT = 1024          # bytes 0x2001 (the commissioning record) holds at most

_U8, _U16, _U32 = struct.Struct("<B"), struct.Struct("<H"), struct.Struct("<I")
_I8, _I16, _I32 = struct.Struct("<b"), struct.Struct("<h"), struct.Struct("<i")


@dataclass(frozen=True)
class Octets:
    """A string type (CiA 301 VISIBLE_STRING or OCTET_STRING, `format` naming it): its value
    is bytes of any length up to `limit`, so SDO carries it segmented beyond 4 bytes."""

    format: str
    limit: int

    def pack(self, value: bytes) -> bytes:
        return value

    def unpack(self, data: bytes) -> tuple[bytes]:
        return (bytes(data),)


Kind = struct.Struct | Octets


@dataclass(frozen=True)
class Entry:
    """One object (index, sub): its type, its reader, and its writer (None: read-only)."""

    kind: Kind
    read: Reader
    write: Writer | None = None


_TEXT = Octets("VISIBLE_STRING", 255)


def _const(kind: Kind, value: int | bytes) -> Entry:
    return Entry(kind, lambda drive: value)


def _value(kind: Kind, attr: str) -> Entry:
    """A read-only value: the drive's attribute `attr` (a dotted path)."""
    return Entry(kind, attrgetter(attr))


def _parameter(kind: Kind, attr: str, valid: Callable[[Any], bool]) -> Entry:
    """A plain parameter: kept if `valid`, else refused as out of range."""
    def write(drive: Drive, value: Any) -> int:
        if not valid(value):
            return protocol.SDO_ABORT_VALUE_RANGE
        setattr(drive, attr, value)
        return 0
    return Entry(kind, attrgetter(attr), write)


def _pdo(pdo: str, field: str) -> tuple[Reader, Writer]:
    """A PDO parameter: the PDO checks it (CiA 301's rules), then the drive remaps."""
    return (lambda drive: getattr(drive, pdo).get(field),
            lambda drive, value: drive.write_pdo(getattr(drive, pdo), field, value))


def _pdo_objects(comm: int, mapping: int, pdo: str) -> dict[tuple[int, int], Entry]:
    """A PDO's communication (COB-ID, transmission type) and mapping (count, 8 entries) objects."""
    fields = {(comm, 1): (_U32, "cob"), (comm, 2): (_U8, "type"), (mapping, 0): (_U8, "count"),
              **{(mapping, i): (_U32, f"entries.{i}") for i in range(1, 9)}}
    return {(comm, 0): _const(_U8, 2),
            **{key: Entry(kind, *_pdo(pdo, field)) for key, (kind, field) in fields.items()}}


# The attributes behind the objects a PDO may carry (sub 0 of each): the PDO codecs read and
# write them by name, once per frame.
TX_ATTRS = {0x603F: "emcy.error_code", 0x6041: "statusword", 0x6061: "mode", 0x6064: "position",
            0x606C: "velocity", 0x6077: "torque_actual"}
RX_ATTRS = {OBJ_CONTROLWORD: "controlword", OBJ_TARGET_TORQUE: "target_torque"}

OBJECTS: dict[tuple[int, int], Entry] = {
    (0x1000, 0): _const(_U32, DEVICE_TYPE),
    (0x1001, 0): _value(_U8, "emcy.error_register"),
    (0x1006, 0): _parameter(_U32, "cycle_period_us", lambda value: value != 0),
    (0x1008, 0): _const(_TEXT, DEVICE_NAME),
    (0x100A, 0): _const(_TEXT, SOFTWARE_VERSION),
    (0x1016, 0): _const(_U8, 1),
    (0x1016, 1): Entry(_U32, attrgetter("heartbeat.consumer"),
                       lambda drive, value: drive.heartbeat.write_consumer(value)),
    (0x1017, 0): Entry(_U16, attrgetter("heartbeat.producer_ms"),
                       lambda drive, value: drive.heartbeat.write_producer(value, drive.now_us)),
    (0x1018, 0): _const(_U8, 4),
    (0x1018, 1): _const(_U32, VENDOR_ID),
    (0x1018, 2): _const(_U32, PRODUCT_CODE),
    (0x1018, 3): _const(_U32, REVISION),
    (0x1018, 4): _value(_U32, "node"),  # serial number
    (0x2001, 0): _parameter(Octets("OCTET_STRING", RECORD_LIMIT), "commissioning_record", lambda value: True),
    (0x603F, 0): _value(_U16, TX_ATTRS[0x603F]),
    (0x6007, 0): _parameter(_I16, "abort_connection_option", lambda value: 1 <= value <= 3),
    (0x6040, 0): Entry(_U16, attrgetter("controlword"), lambda drive, value: drive.write_controlword(value)),
    (0x6041, 0): _value(_U16, TX_ATTRS[0x6041]),
    (0x6060, 0): _parameter(_I8, "mode", lambda value: value == MODE_CST),
    (0x6061, 0): _value(_I8, TX_ATTRS[0x6061]),
    (0x6064, 0): _value(_I32, TX_ATTRS[0x6064]),
    (0x606C, 0): _value(_I32, TX_ATTRS[0x606C]),
    # a target torque written acts from the next SYNC, like RPDO1's
    (0x6071, 0): _parameter(_I16, "target_torque", lambda value: True),
    (0x6072, 0): _parameter(_U16, "max_torque", lambda value: value <= 0x7FFF),
    (0x6076, 0): _value(_U32, "rated_torque_mnm"),
    (0x6077, 0): _value(_I16, TX_ATTRS[0x6077]),
    (0x6502, 0): _const(_U32, SUPPORTED_MODES),
    **_pdo_objects(0x1400, 0x1600, "rpdo"),
    **_pdo_objects(0x1800, 0x1A00, "tpdo"),
}
INDICES = frozenset(index for index, _ in OBJECTS)
# Names as the EDS gives them.
OBJECT_NAMES = {
    0x1000: "Device type", 0x1001: "Error register", 0x1006: "Communication cycle period",
    0x1008: "Manufacturer device name", 0x100A: "Manufacturer software version",
    0x2001: "Commissioning record",
    0x1016: "Consumer heartbeat time", 0x1017: "Producer heartbeat time", 0x1018: "Identity object",
    0x1400: "RPDO1 communication parameter", 0x1600: "RPDO1 mapping parameter",
    0x1800: "TPDO1 communication parameter", 0x1A00: "TPDO1 mapping parameter",
    0x603F: "Error code", 0x6007: "Abort connection option code", 0x6040: "Controlword",
    0x6041: "Statusword", 0x6060: "Modes of operation", 0x6061: "Modes of operation display",
    0x6064: "Position actual value", 0x606C: "Velocity actual value", 0x6071: "Target torque",
    0x6072: "Max torque", 0x6076: "Motor rated torque", 0x6077: "Torque actual value",
    0x6502: "Supported drive modes",
}
# What TPDO1 and RPDO1 may carry (sub 0 of these objects), with their types.
TX_MAPPABLE = {i: OBJECTS[(i, 0)].kind for i in TX_ATTRS}
RX_MAPPABLE = {i: OBJECTS[(i, 0)].kind for i in RX_ATTRS}
