"""The emulated drive's SDO server (CiA 301, expedited transfers): one request in, one
response out, served from the object dictionary (drivers/sr800sim/objects.py) by its table:
the entry's type, reader and writer; no dispatch on names here."""

from __future__ import annotations

from typing import TYPE_CHECKING

from drivers import protocol
from drivers.sr800sim.objects import INDICES, OBJECTS

if TYPE_CHECKING:
    from drivers.sr800sim.cia402 import Drive

_UPLOAD, _DOWNLOAD = 2, 1  # client command specifiers (bits 5..7)


class SdoServer:
    """One node's SDO server; responses out to `tx` as (node, cob_id, data)."""

    def __init__(self, drive: Drive, cob_id: int, tx: list[tuple[int, int, bytes]]) -> None:
        self.drive = drive
        self.cob_id = cob_id
        self.tx = tx

    def on_request(self, data: bytes) -> bool:
        """Serve one request (only in pre-operational and operational); False if it was
        malformed."""
        if not self.drive.nmt.serves_sdo:
            return True
        request = protocol.decode_sdo(data)
        if request is None:
            return False
        command, index, sub, payload = request
        if command == protocol.SDO_ABORT:
            return True
        ccs = command >> 5
        if ccs == _UPLOAD:
            response = self._upload(index, sub)
        elif ccs == _DOWNLOAD:
            response = self._download(command, index, sub, payload)
        else:
            response = protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_COMMAND)
        self.tx.append((self.drive.node, self.cob_id, response))
        return True

    def _upload(self, index: int, sub: int) -> bytes:
        entry = OBJECTS.get((index, sub))
        if entry is None:
            return _missing(index, sub)
        return protocol.encode_sdo_upload_response(index, sub, entry.kind.pack(entry.read(self.drive)))

    def _download(self, command: int, index: int, sub: int, payload: bytes) -> bytes:
        entry = OBJECTS.get((index, sub))
        if entry is None:
            return _missing(index, sub)
        kind = entry.kind
        if not command & 0x02:  # segmented transfer: every object here fits in 4 bytes
            return protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_COMMAND)
        if entry.write is None:
            return protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_READ_ONLY)
        if command & 0x01 and 4 - ((command >> 2) & 0x03) != kind.size:
            return protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_LENGTH)
        code = entry.write(self.drive, kind.unpack(payload[: kind.size])[0])
        if code:
            return protocol.encode_sdo_abort(index, sub, code)
        return protocol.encode_sdo_download_response(index, sub)


def _missing(index: int, sub: int) -> bytes:
    code = protocol.SDO_ABORT_NO_SUBINDEX if index in INDICES else protocol.SDO_ABORT_NO_OBJECT
    return protocol.encode_sdo_abort(index, sub, code)
