"""A drive's identity as CiA 301 gives it: 0x1018 (vendor id, product code, revision, serial
number), 0x1008 (device name) and 0x100A (software version), read by SDO. An object the
drive does not have (abort 0x06020000 or 0x06090011) is absent, None, not an error; the
strings come segmented when longer than 4 bytes."""

from __future__ import annotations

from typing import TYPE_CHECKING

from drivers import protocol
from drivers.canopen_master import SdoError

if TYPE_CHECKING:
    from drivers.canopen_master import DriveLink

NUMBERS = (("vendor_id", 0x1018, 1), ("product_code", 0x1018, 2), ("revision", 0x1018, 3),
           ("serial_number", 0x1018, 4))
STRINGS = (("device_name", 0x1008, 0), ("software_version", 0x100A, 0))
ABSENT = frozenset({protocol.SDO_ABORT_NO_OBJECT, protocol.SDO_ABORT_NO_SUBINDEX})

Identity = dict[str, "int | str | None"]   # node, then the keys of NUMBERS and STRINGS


def read_identity(link: DriveLink, i: int) -> Identity:
    """Drive i's identity; SdoError for an abort that is not 'absent', or no answer."""
    identity: Identity = {"node": link.drives[i].node}
    for key, index, sub in NUMBERS + STRINGS:
        try:
            raw = link.sdo_upload(i, index, sub)
        except SdoError as err:
            if err.code not in ABSENT:
                raise
            identity[key] = None
            continue
        if index == 0x1018:
            identity[key] = int.from_bytes(raw[:4], "little")
        else:
            identity[key] = raw.decode("ascii", errors="replace").rstrip("\0")
    return identity


def describe(identity: Identity) -> str:
    """One line: vendor 0x..., product 0x..., revision 0x..., serial 0x..., name '...', software '...'."""
    def number(key: str) -> str:
        value = identity.get(key)
        return "absent" if value is None else f"0x{value:08X}"

    def text(key: str) -> str:
        value = identity.get(key)
        return "absent" if value is None else repr(value)

    return (f"vendor {number('vendor_id')}, product {number('product_code')}, revision {number('revision')}, "
            f"serial {number('serial_number')}, device name {text('device_name')}, "
            f"software version {text('software_version')}")
