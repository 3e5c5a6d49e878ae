"""The emulated drive's SDO server (CiA 301 §7.2.4.3: expedited and segmented transfers): one
request in, one response out, served from the object dictionary (drivers/sr800sim/objects.py)
by its table: the entry's type, reader and writer; no dispatch on names here. A segmented
transfer in progress is the server's only state; a new initiate or an abort ends it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from drivers import protocol
from drivers.sr800sim.objects import INDICES, OBJECTS, Entry, Octets

if TYPE_CHECKING:
    from drivers.sr800sim.drive import Drive

# client command specifiers (bits 5..7)
_SEGMENT_DOWNLOAD, _DOWNLOAD, _UPLOAD, _SEGMENT_UPLOAD = 0, 1, 2, 3
_LENGTH_HIGH = 0x06070012   # data type does not match, length of service parameter too high


@dataclass
class _Transfer:
    """A segmented transfer under way: the object, the toggle expected next, and the bytes
    still to send (upload) or received so far (download, `size` announced)."""

    index: int
    sub: int
    upload: bool
    data: bytearray
    size: int = 0
    toggle: int = 0


class SdoServer:
    """One node's SDO server; responses out to `tx` as (node, cob_id, data)."""

    def __init__(self, drive: Drive, cob_id: int, tx: list[tuple[int, int, bytes]]) -> None:
        self.drive = drive
        self.cob_id = cob_id
        self.tx = tx
        self.transfer: _Transfer | None = None

    def forget(self) -> None:
        """Drop a segmented transfer under way (a communication reset)."""
        self.transfer = None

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
            self.transfer = None
            return True
        ccs = command >> 5
        if ccs in (_SEGMENT_DOWNLOAD, _SEGMENT_UPLOAD):
            response = self._segment(ccs, bytes(data))
        else:
            self.transfer = None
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
        value = entry.kind.pack(entry.read(self.drive))
        if 1 <= len(value) <= protocol.SDO_EXPEDITED_MAX:
            return protocol.encode_sdo_upload_response(index, sub, value)
        self.transfer = _Transfer(index, sub, True, bytearray(value))
        return protocol.encode_sdo_initiate_upload_response(index, sub, len(value))

    def _download(self, command: int, index: int, sub: int, payload: bytes) -> bytes:
        entry = OBJECTS.get((index, sub))
        if entry is None:
            return _missing(index, sub)
        if entry.write is None:
            return protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_READ_ONLY)
        if command & 0x02:  # expedited; without its size, a fixed type's own length
            fixed = entry.kind.limit if isinstance(entry.kind, Octets) else entry.kind.size
            size = 4 - ((command >> 2) & 0x03) if command & 0x01 else min(fixed, 4)
            return self._store(entry, index, sub, payload[:size])
        size = int.from_bytes(payload, "little") if command & 0x01 else None
        limit = entry.kind.limit if isinstance(entry.kind, Octets) else entry.kind.size
        if size is None or size > limit:
            return protocol.encode_sdo_abort(index, sub, _LENGTH_HIGH if size else protocol.SDO_ABORT_LENGTH)
        self.transfer = _Transfer(index, sub, False, bytearray(), size)
        return protocol.encode_sdo_download_response(index, sub)

    def _segment(self, ccs: int, data: bytes) -> bytes:
        """The next segment of the transfer under way, or its end."""
        t = self.transfer
        if t is None or t.upload != (ccs == _SEGMENT_UPLOAD):
            self.transfer = None
            return protocol.encode_sdo_abort(0, 0, protocol.SDO_ABORT_COMMAND)
        toggle = data[0] & protocol.SDO_TOGGLE
        if toggle != t.toggle:
            self.transfer = None
            return protocol.encode_sdo_abort(t.index, t.sub, protocol.SDO_ABORT_TOGGLE)
        t.toggle ^= protocol.SDO_TOGGLE
        if t.upload:
            chunk = bytes(t.data[:protocol.SDO_SEGMENT_BYTES])
            del t.data[:protocol.SDO_SEGMENT_BYTES]
            last = not t.data
            if last:
                self.transfer = None
            return protocol.encode_sdo_segment(toggle, chunk, last)
        segment = protocol.decode_sdo_segment(data)
        if segment is None:
            self.transfer = None
            return protocol.encode_sdo_abort(t.index, t.sub, protocol.SDO_ABORT_COMMAND)
        _, chunk, last = segment
        t.data += chunk
        if len(t.data) > t.size or (last and len(t.data) != t.size):
            self.transfer = None
            return protocol.encode_sdo_abort(t.index, t.sub, protocol.SDO_ABORT_LENGTH)
        if not last:
            return protocol.encode_sdo_segment_ack(toggle)
        self.transfer = None
        response = self._store(OBJECTS[(t.index, t.sub)], t.index, t.sub, bytes(t.data))
        return protocol.encode_sdo_segment_ack(toggle) if response[0] != protocol.SDO_ABORT else response

    def _store(self, entry: Entry, index: int, sub: int, value: bytes) -> bytes:
        """Write a whole value: of the object's length (fixed types), then its writer's word."""
        kind = entry.kind
        if isinstance(kind, Octets):
            if len(value) > kind.limit:
                return protocol.encode_sdo_abort(index, sub, _LENGTH_HIGH)
        elif len(value) != kind.size:
            return protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_LENGTH)
        code = entry.write(self.drive, kind.unpack(value)[0])  # type: ignore[misc]
        if code:
            return protocol.encode_sdo_abort(index, sub, code)
        return protocol.encode_sdo_download_response(index, sub)


def _missing(index: int, sub: int) -> bytes:
    code = protocol.SDO_ABORT_NO_SUBINDEX if index in INDICES else protocol.SDO_ABORT_NO_OBJECT
    return protocol.encode_sdo_abort(index, sub, code)
