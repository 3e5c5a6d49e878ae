"""One emulated drive's PDO: its communication parameters (0x1400 / 0x1800: COB-ID,
transmission type) and its mapping (0x1600 / 0x1A00), changed by SDO under CiA 301's rules.

A master maps a PDO in five steps: COB-ID bit 31 set (the PDO stops existing), sub 0 = 0
(mapping off), the entries, sub 0 = their number (checked then: every object mappable and
64 bits at most), bit 31 cleared. Out of order the drive refuses, as CANopen stacks do:
sub 0 or an entry written while the PDO exists, or an entry while sub 0 is not 0, abort
0x06010000; an object that cannot go in a PDO 0x06040041; too long 0x06040042; a COB-ID whose
id changes while the PDO exists, or a transmission type the drive has not, 0x06090030.

The emulator wires each drive's PDOs to the ids of `protocol.*_base` + node, so a COB-ID write
must keep that id (0x06090030 otherwise); the emulated drives are SYNC-driven only: TPDO types
1..240 (every n-th SYNC), RPDO types 0..240 (applied at the next SYNC).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence

from configs.pdo import PDO_MAX_BITS, PDO_MAX_ENTRIES, split_entry
from drivers import protocol

_FRAME_29BIT = 0x20000000
_ID_BITS = 0x1FFFFFFF


def mapping_problem(entries: Sequence[int], mappable: Mapping[int, struct.Struct]) -> int:
    """The abort code a drive answers to this mapping (0: it takes it). `mappable`: the
    objects (sub 0) this PDO may carry and their types."""
    bits = 0
    for entry in entries:
        index, sub, length = split_entry(entry)
        kind = mappable.get(index)
        if kind is None or sub != 0 or length != kind.size * 8:
            return protocol.SDO_ABORT_NOT_MAPPABLE
        bits += length
    return protocol.SDO_ABORT_PDO_LENGTH if bits > PDO_MAX_BITS else 0


class Pdo:
    """Communication and mapping parameters of one PDO; `codec` is the frame's struct and
    the attributes it carries (None while the PDO does not exist or maps nothing)."""

    def __init__(self, cob_id: int, entries: Sequence[int], mappable: Mapping[int, struct.Struct],
                 names: Mapping[int, str], rx: bool) -> None:
        self.wired_id = cob_id
        self.power_on = tuple(entries)
        self.mappable = mappable   # what a mapping write may bring in
        self.types = dict(mappable)  # and the types of what the power-on mapping holds
        self.names = names
        self.rx = rx
        self.reset()

    def reset(self) -> None:
        """Power-on values (also after NMT reset communication)."""
        self.cob = self.wired_id
        self.type = protocol.PDO_SYNC_EVERY
        self.entries = [0] * (PDO_MAX_ENTRIES + 1)   # sub 1..8; [0] unused
        self.entries[1:len(self.power_on) + 1] = self.power_on
        self.count = len(self.power_on)
        self.codec: tuple[struct.Struct, tuple[str, ...]] | None = None
        self._rebuild()

    def _rebuild(self) -> None:
        if self.cob & protocol.PDO_INVALID or not self.count:
            self.codec = None
            return
        mapped = [split_entry(e)[0] for e in self.entries[1:self.count + 1]]
        fmt = "<" + "".join(self.types[i].format.lstrip("<") for i in mapped)
        self.codec = struct.Struct(fmt), tuple(self.names[i] for i in mapped)

    def get(self, field: str) -> int:
        if field.startswith("entries."):
            return self.entries[int(field[8:])]
        return getattr(self, field)

    def set(self, field: str, value: int) -> int:
        """Store one written parameter; returns the SDO abort code, 0 if accepted."""
        exists = not self.cob & protocol.PDO_INVALID
        if field == "cob":
            if value & _FRAME_29BIT or (value & 0x7FF) != self.wired_id:
                return protocol.SDO_ABORT_VALUE_RANGE
            if exists and not value & protocol.PDO_INVALID and (value & _ID_BITS) != (self.cob & _ID_BITS):
                return protocol.SDO_ABORT_VALUE_RANGE
            self.cob = value
        elif field == "type":
            if not (0 if self.rx else 1) <= value <= 240:
                return protocol.SDO_ABORT_VALUE_RANGE
            self.type = value
        elif field == "count":
            if exists:
                return protocol.SDO_ABORT_UNSUPPORTED
            if value > PDO_MAX_ENTRIES:
                return protocol.SDO_ABORT_PDO_LENGTH
            code = mapping_problem(self.entries[1:value + 1], self.mappable)
            if code:
                return code
            self.count = value
        else:
            if exists or self.count:
                return protocol.SDO_ABORT_UNSUPPORTED
            if value and mapping_problem((value,), self.mappable):
                return protocol.SDO_ABORT_NOT_MAPPABLE
            self.entries[int(field[8:])] = value
        self._rebuild()
        return 0

