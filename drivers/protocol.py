"""The CiA 301 side of docs/design.md §3: COB-IDs, the NMT, SYNC, heartbeat, PDO, EMCY and
SDO codecs, and per-joint scaling. CiA 402's states and controlwords are drivers/cia402.py's.

Pure functions over bytes and numbers, no I/O. Decoders never raise on wire data: they
return None for a frame of the wrong length, so the caller can count it and move on.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from operator import itemgetter

from configs.pdo import ENTRY_BITS, RPDO_ROLES, TPDO_ROLES, layout_problem, split_entry
from configs.schema import JointConfig, ProtocolConfig

# NMT commands (CiA 301)
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82

# NMT states as carried by heartbeat frames
HB_BOOTUP = 0x00
HB_STOPPED = 0x04
HB_OPERATIONAL = 0x05
HB_PRE_OPERATIONAL = 0x7F

_TPDO1_S = struct.Struct("<Hih")
_RPDO1 = struct.Struct("<Hh")    # controlword u16, target torque i16
_EMCY = struct.Struct("<HB5s")
_SDO = struct.Struct("<BHB4s")   # command, index, subindex, data


@dataclass(frozen=True)
class ProtocolIds:
    """COB-IDs of the profile; all configurable (config key `protocol`)."""

    nodes: tuple[int, int] = (1, 2)
    master_node_id: int = 127
    sync_id: int = 0x080
    tpdo1_base: int = 0x180
    rpdo1_base: int = 0x200
    emcy_base: int = 0x080
    sdo_response_base: int = 0x580
    sdo_request_base: int = 0x600
    heartbeat_base: int = 0x700
    nmt_id: int = 0x000

    @classmethod
    def from_config(cls, protocol: ProtocolConfig) -> ProtocolIds:
        return cls(
            nodes=protocol.nodes,
            master_node_id=protocol.master_node_id,
            sync_id=protocol.sync_id,
            tpdo1_base=protocol.tpdo1_base,
            rpdo1_base=protocol.rpdo1_base,
            emcy_base=protocol.emcy_base,
            sdo_response_base=protocol.sdo_response_base,
            sdo_request_base=protocol.sdo_request_base,
            heartbeat_base=protocol.heartbeat_base,
        )

    def tpdo1(self, node: int) -> int:
        return self.tpdo1_base + node

    def rpdo1(self, node: int) -> int:
        return self.rpdo1_base + node

    def emcy(self, node: int) -> int:
        return self.emcy_base + node

    def heartbeat(self, node: int) -> int:
        return self.heartbeat_base + node

    def sdo_request(self, node: int) -> int:
        return self.sdo_request_base + node

    def sdo_response(self, node: int) -> int:
        return self.sdo_response_base + node

    @property
    def master_heartbeat(self) -> int:
        """COB-ID of the master's own heartbeat (the drives' 0x1016 consumer watches it)."""
        return self.heartbeat(self.master_node_id)

    def master_ids(self) -> list[int]:
        """Ids the bridge receives: TPDO1, EMCY, heartbeat and SDO responses of its drives."""
        ids = []
        for node in self.nodes:
            ids += [self.tpdo1(node), self.emcy(node), self.heartbeat(node), self.sdo_response(node)]
        return ids

    def drive_ids(self) -> list[int]:
        """Ids the drives receive: NMT, SYNC, their RPDO1 and SDO requests, the master heartbeat."""
        ids = [self.nmt_id, self.sync_id]
        for node in self.nodes:
            ids += [self.rpdo1(node), self.sdo_request(node)]
        return ids + [self.master_heartbeat]


# --- SYNC, NMT, heartbeat ---------------------------------------------------------------

def encode_sync(counter: int | None) -> bytes:
    return b"" if counter is None else bytes((counter,))


def decode_sync(data: bytes) -> int | None | bool:
    """Counter (1..240), None for a SYNC without counter, False if malformed."""
    n = len(data)
    if n == 0:
        return None
    if n == 1 and 1 <= data[0] <= 240:
        return data[0]
    return False


def next_sync_counter(counter: int) -> int:
    return 1 if counter >= 240 else counter + 1


def encode_nmt(command: int, node: int = 0) -> bytes:
    return bytes((command, node))


def decode_nmt(data: bytes) -> tuple[int, int] | None:
    return (data[0], data[1]) if len(data) == 2 else None


def encode_heartbeat(state: int) -> bytes:
    return bytes((state,))


def decode_heartbeat(data: bytes) -> int | None:
    return data[0] if len(data) == 1 else None


# --- PDOs -------------------------------------------------------------------------------

def encode_tpdo1(statusword: int, position: int, torque: int) -> bytes:
    return _TPDO1_S.pack(statusword, position, torque)


def decode_tpdo1(data: bytes) -> tuple[int, int, int] | None:
    """(statusword, position actual in counts, torque actual in 0.1 % of rated) or None."""
    if len(data) != 8:
        return None
    return _TPDO1_S.unpack(data)


def encode_rpdo1(controlword: int, torque: int) -> bytes:
    return _RPDO1.pack(controlword, torque)


def decode_rpdo1(data: bytes) -> tuple[int, int] | None:
    """(controlword, target torque in 0.1 % of rated) or None."""
    if len(data) != 4:
        return None
    return _RPDO1.unpack(data)


# --- PDO mapping (CiA 301 0x1600 / 0x1A00 entries: index << 16 | sub << 8 | bits) ---------

PDO_INVALID = 0x80000000        # COB-ID bit 31: the PDO does not exist (while it is mapped)
PDO_NO_RTR = 0x40000000         # COB-ID bit 30: no remote request (a drive may set it on its own)
PDO_SYNC_EVERY = 1              # transmission type 1: every SYNC
# The layouts of the table above (docs/design.md §3): the codec a DriveLink starts with.
TPDO1_LAYOUT = (0x60410010, 0x60640020, 0x60770010)  # statusword, position actual, torque actual
RPDO1_LAYOUT = (0x60400010, 0x60710010)              # controlword, target torque
_UNSIGNED = dict(zip(ENTRY_BITS, "BHI", strict=True))


def _layout(entries: Sequence[int],
            roles: Sequence[tuple[int, str]]) -> tuple[struct.Struct, tuple[int, ...]]:
    """The frame's struct (other objects as unsigned fields) and where each role sits in it."""
    codes = dict(roles)
    fmt = "<" + "".join(codes.get(split_entry(e)[0], _UNSIGNED[split_entry(e)[2]]) for e in entries)
    where = [split_entry(e)[0] for e in entries]
    return struct.Struct(fmt), tuple(where.index(index) for index, _ in roles)


@dataclass(frozen=True)
class PdoCodec:
    """TPDO1 decoder and RPDO1 encoder for one mapping, built once (the bridge chooses it
    when it configures the drives; per frame it is one struct call, as the fixed layout was).

    `unpack(data)` gives (statusword, position, torque actual) of a TPDO1 of `tpdo_length`
    bytes; `pack_rpdo_into(buffer, offset, controlword, torque)` rewrites an RPDO1 of
    `rpdo_length`. In the table's layouts both are the struct's own methods (no Python call
    around them: the cycle packs and unpacks two frames each)."""

    tpdo_length: int
    rpdo_length: int
    unpack: Callable[[bytes], tuple[int, ...]]
    pack_rpdo_into: Callable[[bytearray, int, int, int], None]

    @classmethod
    def of(cls, tpdo: Sequence[int] = TPDO1_LAYOUT, rpdo: Sequence[int] = RPDO1_LAYOUT) -> PdoCodec:
        for entries, roles, name, rx in ((tpdo, TPDO_ROLES, "TPDO1", False),
                                         (rpdo, RPDO_ROLES, "RPDO1", True)):
            problem = layout_problem(entries, roles, rx)
            if problem is not None:
                raise ValueError(f"{name} mapping {problem}")
        t_struct, t_where = _layout(tpdo, TPDO_ROLES)
        r_struct, r_where = _layout(rpdo, RPDO_ROLES)
        unpack = t_struct.unpack
        if t_where != (0, 1, 2) or len(tpdo) != 3:
            pick, raw_unpack = itemgetter(*t_where), t_struct.unpack

            def unpack(data: bytes) -> tuple[int, ...]:
                return pick(raw_unpack(data))
        pack_rpdo_into = pack_into = r_struct.pack_into
        if r_where != (0, 1):
            def pack_rpdo_into(buffer: bytearray, offset: int, controlword: int, torque: int) -> None:
                pack_into(buffer, offset, torque, controlword)
        return cls(t_struct.size, r_struct.size, unpack, pack_rpdo_into)


# --- EMCY -------------------------------------------------------------------------------

EMCY_NO_ERROR = 0x0000
EMCY_GENERIC = 0x1000
EMCY_HEARTBEAT = 0x8130          # life guard / heartbeat error
EMCY_RPDO_TIMEOUT = 0x8250       # RPDO timeout
EMCY_DEVICE_SPECIFIC = 0xFF00
EMCY_MOTOR = 0x7120              # drive fault (motor)


def encode_emcy(code: int, register: int, vendor: bytes = b"\0" * 5) -> bytes:
    return _EMCY.pack(code, register, vendor[:5].ljust(5, b"\0"))


def decode_emcy(data: bytes) -> tuple[int, int, bytes] | None:
    if len(data) != 8:
        return None
    return _EMCY.unpack(data)


# --- SDO (CiA 301 §7.2.4.3: expedited and segmented transfers) ---------------------------

SDO_ABORT = 0x80
SDO_ABORT_TOGGLE = 0x05030000          # toggle bit not alternated
SDO_ABORT_TIMEOUT = 0x05040000         # SDO protocol timed out
SDO_ABORT_COMMAND = 0x05040001         # command specifier not valid
SDO_ABORT_MEMORY = 0x05040005          # out of memory
SDO_ABORT_UNSUPPORTED = 0x06010000     # unsupported access to an object
SDO_ABORT_READ_ONLY = 0x06010002
SDO_ABORT_NO_OBJECT = 0x06020000
SDO_ABORT_NOT_MAPPABLE = 0x06040041    # object cannot be mapped to the PDO
SDO_ABORT_PDO_LENGTH = 0x06040042      # number and length of mapped objects exceed the PDO length
SDO_ABORT_LENGTH = 0x06070010          # data type / length of service parameter does not match
SDO_ABORT_NO_SUBINDEX = 0x06090011
SDO_ABORT_VALUE_RANGE = 0x06090030     # value range of parameter exceeded
SDO_ABORT_GENERAL = 0x08000000
SDO_ABORT_STATE = 0x08000022           # cannot transfer because of present device state
# CiA 301 table 22, every code it defines: an abort is named in every message that reports it.
SDO_ABORT_MEANING = {
    SDO_ABORT_TOGGLE: "toggle bit not alternated",
    SDO_ABORT_TIMEOUT: "SDO protocol timed out",
    SDO_ABORT_COMMAND: "command specifier not valid",
    0x05040002: "invalid block size",
    0x05040003: "invalid sequence number",
    0x05040004: "CRC error",
    SDO_ABORT_MEMORY: "out of memory",
    SDO_ABORT_UNSUPPORTED: "unsupported access to an object",
    0x06010001: "attempt to read a write-only object",
    SDO_ABORT_READ_ONLY: "attempt to write a read-only object",
    SDO_ABORT_NO_OBJECT: "object does not exist in the object dictionary",
    SDO_ABORT_NOT_MAPPABLE: "object cannot be mapped to the PDO",
    SDO_ABORT_PDO_LENGTH: "mapped objects exceed the PDO length",
    0x06040043: "general parameter incompatibility",
    0x06040047: "general internal incompatibility in the device",
    0x06060000: "access failed due to a hardware error",
    SDO_ABORT_LENGTH: "data type or length does not match",
    0x06070012: "data type does not match, length too high",
    0x06070013: "data type does not match, length too low",
    SDO_ABORT_NO_SUBINDEX: "sub-index does not exist",
    SDO_ABORT_VALUE_RANGE: "value range of parameter exceeded",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x06090036: "maximum value is less than minimum value",
    0x060A0023: "resource not available: SDO connection",
    SDO_ABORT_GENERAL: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred or stored because of local control",
    SDO_ABORT_STATE: "not possible in the present device state",
    0x08000023: "no object dictionary present",
    0x08000024: "no data available",
}
SDO_EXPEDITED_MAX = 4     # bytes an initiate frame carries itself
SDO_SEGMENT_BYTES = 7     # bytes a segment carries
SDO_TOGGLE = 0x10         # the segment's toggle bit t
_SDO_SEGMENT = struct.Struct("<B7s")


def abort_text(code: int) -> str:
    """An abort code as messages give it: 'code 0x06020000 (object does not exist ...)'."""
    meaning = SDO_ABORT_MEANING.get(code)
    return f"code 0x{code:08X}" + (f" ({meaning})" if meaning else "")


def encode_sdo_download(index: int, sub: int, value: bytes) -> bytes:
    """Expedited download request (1..4 bytes, size indicated)."""
    n = len(value)
    if not 1 <= n <= 4:
        raise ValueError("expedited SDO carries 1 to 4 bytes")
    command = 0x23 | ((4 - n) << 2)
    return _SDO.pack(command, index, sub, value.ljust(4, b"\0"))


def encode_sdo_upload(index: int, sub: int) -> bytes:
    return _SDO.pack(0x40, index, sub, b"\0" * 4)


def encode_sdo_upload_response(index: int, sub: int, value: bytes) -> bytes:
    n = len(value)
    command = 0x43 | ((4 - n) << 2)
    return _SDO.pack(command, index, sub, value.ljust(4, b"\0"))


def encode_sdo_download_response(index: int, sub: int) -> bytes:
    return _SDO.pack(0x60, index, sub, b"\0" * 4)


def encode_sdo_abort(index: int, sub: int, code: int) -> bytes:
    return _SDO.pack(SDO_ABORT, index, sub, struct.pack("<I", code))


def encode_sdo_initiate_download(index: int, sub: int, size: int) -> bytes:
    """Initiate a segmented download of `size` bytes (e = 0, s = 1: the size indicated)."""
    return _SDO.pack(0x21, index, sub, struct.pack("<I", size))


def encode_sdo_initiate_upload_response(index: int, sub: int, size: int) -> bytes:
    """The server's answer to an upload of `size` bytes, more than 4: segments follow."""
    return _SDO.pack(0x41, index, sub, struct.pack("<I", size))


def encode_sdo_segment(toggle: int, chunk: bytes, last: bool) -> bytes:
    """A segment (download request or upload response, command specifier 0): up to 7 bytes,
    n = the unused bytes, c = this is the last (only the one segment of an empty value carries
    none)."""
    n = SDO_SEGMENT_BYTES - len(chunk)
    if not 0 <= n <= SDO_SEGMENT_BYTES:
        raise ValueError("an SDO segment carries 0 to 7 bytes")
    return _SDO_SEGMENT.pack((toggle & SDO_TOGGLE) | (n << 1) | int(last), chunk.ljust(7, b"\0"))


def decode_sdo_segment(data: bytes) -> tuple[int, bytes, bool] | None:
    """(toggle bit, the bytes carried, last) of a segment frame, None if it is none (wrong
    length, another command specifier)."""
    if len(data) != 8 or data[0] & 0xE0:
        return None
    n = (data[0] >> 1) & 0x07
    return data[0] & SDO_TOGGLE, bytes(data[1:8 - n]), bool(data[0] & 0x01)


def encode_sdo_segment_request(toggle: int) -> bytes:
    """The client's request for the next upload segment (ccs 3)."""
    return _SDO_SEGMENT.pack(0x60 | (toggle & SDO_TOGGLE), b"")


def encode_sdo_segment_ack(toggle: int) -> bytes:
    """The server's answer to a download segment (scs 1)."""
    return _SDO_SEGMENT.pack(0x20 | (toggle & SDO_TOGGLE), b"")


def sdo_segments(value: bytes) -> list[bytes]:
    """`value` as its download or upload segments, toggle from 0 (an empty value: one empty
    last segment)."""
    chunks = [value[i:i + SDO_SEGMENT_BYTES] for i in range(0, len(value), SDO_SEGMENT_BYTES)] or [b""]
    return [encode_sdo_segment(SDO_TOGGLE if k % 2 else 0, chunk, k == len(chunks) - 1)
            for k, chunk in enumerate(chunks)]


def decode_sdo(data: bytes) -> tuple[int, int, int, bytes] | None:
    """(command specifier byte, index, subindex, 4 data bytes) or None."""
    if len(data) != 8:
        return None
    return _SDO.unpack(data)


def sdo_expedited_payload(command: int, data4: bytes) -> bytes:
    """The meaningful bytes of an expedited transfer (size bit honoured)."""
    if command & 0x01:
        return data4[: 4 - ((command >> 2) & 0x03)]
    return data4


# --- per-joint scaling ------------------------------------------------------------------

@dataclass(frozen=True)
class JointScaling:
    """Encoder counts <-> joint rad, N·m <-> 0.1 % of rated torque, for one joint."""

    counts_per_rev: float
    gear_ratio: float
    direction: int
    zero_offset_counts: int
    rated_torque_nm: float
    max_torque_permille: int

    @classmethod
    def from_config(cls, joint: JointConfig) -> JointScaling:
        return cls(
            counts_per_rev=float(joint.counts_per_rev),
            gear_ratio=joint.gear_ratio,
            direction=joint.direction,
            zero_offset_counts=joint.zero_offset_counts,
            rated_torque_nm=joint.rated_torque_nm,
            max_torque_permille=joint.max_torque_permille,
        )

    # Derived once (the loop converts every frame): the same expressions, evaluated once.
    rad_per_count: float = field(init=False, repr=False, compare=False)
    nm_per_unit: float = field(init=False, repr=False, compare=False)
    max_torque_nm: float = field(init=False, repr=False, compare=False)
    unit_limit: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        derived = {
            "rad_per_count": 2.0 * math.pi / (self.counts_per_rev * self.gear_ratio),
            "nm_per_unit": self.rated_torque_nm / 1000.0,
            "unit_limit": min(self.max_torque_permille, 0x7FFF),
        }
        derived["max_torque_nm"] = self.max_torque_permille * derived["nm_per_unit"]
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    def counts_to_rad(self, counts: int) -> float:
        return self.direction * (counts - self.zero_offset_counts) * self.rad_per_count

    def rad_to_counts(self, rad: float) -> int:
        """Joint angle to the encoder's integer count (the encoder quantises, floor).

        The 1e-6 count guard makes counts -> rad -> counts exact: without it a decoded angle
        lands a few ulp below its count and floors to the one before.
        """
        counts = math.floor(self.direction * rad / self.rad_per_count + 1e-6) + self.zero_offset_counts
        if -0x80000000 <= counts <= 0x7FFFFFFF:  # (comparisons: a third of min/max's cost)
            return counts
        return 0x7FFFFFFF if counts > 0 else -0x80000000

    def nm_to_units(self, nm: float) -> int:
        """N·m to target-torque units, rounded and saturated to the drive's max torque."""
        if nm != nm:  # NaN never reaches the wire
            return 0
        units = round(self.direction * nm / self.nm_per_unit)
        limit = self.unit_limit
        return -limit if units < -limit else (limit if units > limit else units)

    def units_to_nm(self, units: int) -> float:
        return self.direction * units * self.nm_per_unit
