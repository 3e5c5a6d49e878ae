"""The PDO mapping rules a config is checked against (docs/design.md §3, CiA 301 0x1600 /
0x1A00): which objects the bridge reads from TPDO1 and writes in RPDO1, and what a mapping
must hold for its codec. Here, below drivers/, so a bad `protocol.tpdo1_map` is a config
error naming the key before anything opens a bus.

A mapping entry is CiA 301's UNSIGNED32: index << 16 | subindex << 8 | length in bits.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

OBJ_CONTROLWORD = 0x6040
OBJ_STATUSWORD = 0x6041
OBJ_POSITION_ACTUAL = 0x6064
OBJ_TARGET_TORQUE = 0x6071
OBJ_TORQUE_ACTUAL = 0x6077
PDO_MAX_ENTRIES = 8
PDO_MAX_BITS = 64
# What the bridge reads from TPDO1 and writes in RPDO1, in its codec's order, with struct codes.
TPDO_ROLES = ((OBJ_STATUSWORD, "H"), (OBJ_POSITION_ACTUAL, "i"), (OBJ_TORQUE_ACTUAL, "h"))
RPDO_ROLES = ((OBJ_CONTROLWORD, "H"), (OBJ_TARGET_TORQUE, "h"))
ENTRY_BITS = (8, 16, 32)


def map_entry(index: int, sub: int, bits: int) -> int:
    return (index << 16) | (sub << 8) | bits


def split_entry(entry: int) -> tuple[int, int, int]:
    """(index, subindex, length in bits) of one mapping entry."""
    return entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF


def layout_problem(entries: Sequence[int], roles: Sequence[tuple[int, str]], rx: bool) -> str | None:
    """Why the bridge cannot use this mapping (None if it can): each role's object once, at
    sub 0 with its size; whole bytes; at most 8 entries and 64 bits. In an RPDO every entry
    is one the bridge writes (it has nothing to put in another)."""
    if not 1 <= len(entries) <= PDO_MAX_ENTRIES:
        return f"must hold 1 to {PDO_MAX_ENTRIES} entries"
    sizes = {index: struct.calcsize(code) * 8 for index, code in roles}
    seen: set[int] = set()
    for entry in entries:
        index, sub, bits = split_entry(entry)
        if bits not in ENTRY_BITS:
            return f"entry 0x{entry:08X}: {bits} bits, the bridge maps 8, 16 or 32"
        if index in sizes:
            if sub != 0 or bits != sizes[index] or index in seen:
                return (f"entry 0x{entry:08X}: 0x{index:04X} goes in once, as "
                        f"0x{map_entry(index, 0, sizes[index]):08X}")
            seen.add(index)
        elif rx:
            return f"entry 0x{entry:08X}: the bridge writes only " + ", ".join(f"0x{i:04X}" for i in sizes)
    missing = [f"0x{i:04X}" for i in sizes if i not in seen]
    if missing:
        return "lacks " + ", ".join(missing)
    if sum(split_entry(e)[2] for e in entries) > PDO_MAX_BITS:
        return f"is longer than {PDO_MAX_BITS} bits (8 bytes)"
    return None
