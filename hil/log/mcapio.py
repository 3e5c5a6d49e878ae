"""The bridge's MCAP files: a writer and a fast reader for the channels of `hil.log.channels`.

Why our own reader: a 10-minute run holds 600k cycle messages; the mcap library's
`iter_messages` costs ~10 µs per message in Python and `make_reader` cannot open a file
whose writer died. This reader walks the records of the file in order (the same way for a
finished and an unfinished file), decompresses each chunk once, finds the message offsets
with a short loop, and hands each channel's messages to that channel's decoder (one gather
per chunk for the fixed-layout ones). It stops at the first torn or corrupt record and
reports the file as incomplete.

It is built on the library's own pieces (`Opcode`, the record classes' `read`, its chunk
decompression and CRC check) but not on `StreamReader`: that one parses every
MessageIndex record entry by entry in Python (771k entries in a 10-minute log, +1.1 s on a
~1.6 s read) although a reader in file order never needs them, and it cannot say where a
torn record starts.
"""

from __future__ import annotations

import json
import mmap
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, get_chunk_data_stream
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from hil.log.channels import (
    BY_TOPIC,
    CHANNELS,
    CYCLE,
    METADATA_NAME,
    SUMMARY_NAME,
    Decoder,
    LogChannel,
    LogShape,
)

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class LogError(Exception):
    """A file that cannot be read as a bridge log; the message is the one line the user sees."""


def _meta_strings(d: dict[str, Any]) -> dict[str, str]:
    """MCAP metadata maps str -> str: strings stay, anything else is stored as JSON."""
    return {str(k): v if isinstance(v, str) else json.dumps(v, default=str) for k, v in d.items()}


class LogWriter:
    """Writes one bridge log; used by the writer process and by `hil recover`."""

    def __init__(self, path: Path, compression: str = "zstd", chunk_size: int = 262144):
        self._file = open(path, "wb")  # noqa: SIM115 - closed in finish()
        self.mcap = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=COMPRESSIONS[compression],
        )
        self.mcap.start(profile="", library="sr800_hil")
        self.channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}  # messages per topic

    def add_standard_channels(self, shape: LogShape) -> None:
        """The channels of a bridge log of this shape, from the table."""
        for ch in CHANNELS:
            if ch.present(shape):
                sid = self.mcap.register_schema(ch.schema_name, ch.schema_encoding, ch.schema(shape).encode())
                self.channels[ch.topic] = self.mcap.register_channel(ch.topic, ch.message_encoding, sid)
                self.counts[ch.topic] = 0

    def write(self, channel: LogChannel, *data: Any) -> None:
        """Pack `data` with the channel's packer and add the messages."""
        cid = self.channels[channel.topic]
        add = self.mcap.add_message
        n = 0
        for log_time, payload, publish_time, sequence in channel.pack(*data):
            add(cid, log_time, payload, publish_time, sequence)
            n += 1
        self.counts[channel.topic] += n

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        self.mcap.add_metadata(name, _meta_strings(values))

    def attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0) -> None:
        self.mcap.add_attachment(create_time=0, log_time=log_time, name=name, media_type=media_type,
                                 data=data)

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS: a crash now loses nothing before it."""
        self.mcap.flush()

    def finish(self, summary: dict[str, Any] | None = None) -> None:
        if summary is not None:
            self.metadata(SUMMARY_NAME, summary)
        self.mcap.finish()
        self._file.close()


# ---------------------------------------------------------------------------------------
# Reading

MSG_HEAD = struct.Struct("<HIQQ")    # a message record's header: channel id, sequence, log_time, publish_time
_RECORD_HEAD = struct.Struct("<BQ")  # every MCAP record: opcode, length of its body


@dataclass
class RawChunk:
    """One chunk's decompressed records and, per channel id, the offsets of its messages' data."""

    data: bytes
    messages: dict[int, list[int]]

    def data_end(self, off: int) -> int:
        """End of the data of the message whose data starts at `off` (from its record's length)."""
        body = off - MSG_HEAD.size
        return body + _RECORD_HEAD.unpack_from(self.data, body - _RECORD_HEAD.size)[1]

    def header(self, off: int) -> tuple[int, int, int, int]:
        """Channel id, sequence, log_time and publish_time of the message whose data starts at `off`."""
        return MSG_HEAD.unpack_from(self.data, off - MSG_HEAD.size)


@dataclass
class WalkResult:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False
    stop_reason: str = ""
    good_bytes: int = 0  # file bytes up to the end of the last intact record


def _stream(body: bytes | memoryview) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


def _chunk_records(body: memoryview) -> bytes:
    """A chunk's records, decompressed and checked (size, CRC) by the library."""
    chunk = Chunk.read(_stream(body))
    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
    if size != chunk.uncompressed_size:
        raise ValueError("chunk size mismatch")
    return stream.read(size)


def _index_chunk(data: bytes, res: WalkResult) -> RawChunk:
    """Message offsets per channel; schemas and channels found inside the chunk go to `res`."""
    messages: dict[int, list[int]] = {}
    pos, n = 0, len(data)
    head, msg_head = _RECORD_HEAD.unpack_from, MSG_HEAD.size
    op_message, op_schema, op_channel = Opcode.MESSAGE.value, Opcode.SCHEMA.value, Opcode.CHANNEL.value
    while pos + _RECORD_HEAD.size <= n:
        op, ln = head(data, pos)
        body = pos + _RECORD_HEAD.size
        if op == op_message:
            cid = data[body] | data[body + 1] << 8
            lst = messages.get(cid)
            if lst is None:
                lst = messages[cid] = []
            lst.append(body + msg_head)
        elif op == op_schema:
            s = Schema.read(_stream(data[body:body + ln]))
            res.schemas[s.id] = s
        elif op == op_channel:
            c = Channel.read(_stream(data[body:body + ln]))
            res.channels[c.id] = c
        pos = body + ln
    return RawChunk(data, messages)


def walk(path: Path, res: WalkResult) -> Iterator[RawChunk]:
    """Yield the chunks of a log in file order, filling `res` with everything else.

    Ends normally at the footer (res.complete) or at the first record that is cut off or
    corrupt (res.stop_reason says which).
    """
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below, generator lifetime
    except OSError as err:
        raise LogError(f"{path}: cannot read ({err.strerror})") from None
    with f:
        try:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            raise LogError(f"{path}: not an MCAP file (empty)") from None
        buf = memoryview(mm)
        try:
            if bytes(buf[:MAGIC_SIZE]) != MCAP0_MAGIC:
                raise LogError(f"{path}: not an MCAP file")
            yield from _walk_records(buf, res)
        finally:
            buf.release()
            mm.close()


def _walk_records(buf: memoryview, res: WalkResult) -> Iterator[RawChunk]:
    pos, n = MAGIC_SIZE, len(buf)
    res.good_bytes = pos
    while True:
        if pos + _RECORD_HEAD.size > n:
            res.stop_reason = "file ends without a footer"
            return
        op, ln = _RECORD_HEAD.unpack_from(buf, pos)
        body, end = pos + _RECORD_HEAD.size, pos + _RECORD_HEAD.size + ln
        if end > n:
            res.stop_reason = f"record at byte {pos} is cut off"
            return
        rec = buf[body:end]
        chunk = None
        try:
            if op == Opcode.CHUNK:
                chunk = _index_chunk(_chunk_records(rec), res)
            elif op == Opcode.SCHEMA:
                s = Schema.read(_stream(rec))
                res.schemas[s.id] = s
            elif op == Opcode.CHANNEL:
                c = Channel.read(_stream(rec))
                res.channels[c.id] = c
            elif op == Opcode.METADATA:
                res.metadata.append(Metadata.read(_stream(rec)))
            elif op == Opcode.ATTACHMENT:
                res.attachments.append(Attachment.read(_stream(rec)))
            elif op == Opcode.FOOTER:
                Footer.read(_stream(rec))
                res.complete = bytes(buf[end:end + MAGIC_SIZE]) == MCAP0_MAGIC
                res.good_bytes = end + MAGIC_SIZE if res.complete else end
                res.stop_reason = "" if res.complete else "footer without closing magic"
                return
        except (ValueError, struct.error, UnicodeDecodeError, LookupError, McapError) as err:
            res.stop_reason = f"record at byte {pos} is corrupt ({err})"
            return
        if chunk is not None:
            yield chunk
        res.good_bytes = end
        pos = end


@dataclass
class LogData:
    """Everything a bridge log holds, channel by channel, ready for numpy."""

    path: Path
    complete: bool
    stop_reason: str
    records: np.ndarray            # CYCLE_DTYPE, in cycle order
    frames: np.ndarray             # FRAME_DTYPE, in file order (empty if read with frames=False)
    frame_count: int
    events: list[dict[str, Any]]   # {t, kind, detail, level}
    weights: np.ndarray | None     # weights_dtype(n) rows, None if the run had no NN weights
    metadata: dict[str, Any]       # the "sr800_hil" record, JSON values decoded
    config: dict[str, Any]
    summary: dict[str, Any] | None  # the final summary record; None when the writer never finished
    attachments: list[Attachment]
    message_counts: dict[str, int]


def decode_metadata(values: dict[str, str]) -> dict[str, Any]:
    """Inverse of the writer's str -> str encoding: JSON values decoded, plain strings kept."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def read_log(path: str | Path, *, frames: bool = True) -> LogData:
    """Read a bridge log, finished or not (see the module docstring for how and why).

    frames=False skips joining the raw CAN frames (LogData.frames is then empty; the count is
    still in message_counts and frame_count): `hil inspect` needs only the count.
    """
    path = Path(path)
    res = WalkResult()
    topic_of: dict[int, str] = {}
    decoders: dict[int, Decoder | None] = {}  # channel id -> its table decoder (None: counted only)
    counts: dict[str, int] = {}
    for chunk in walk(path, res):
        for cid, offs in chunk.messages.items():
            if cid not in topic_of:
                ch = res.channels.get(cid)
                topic_of[cid] = ch.topic if ch else f"<channel {cid}>"
                spec = BY_TOPIC.get(topic_of[cid])
                decoders[cid] = None
                if spec is not None and spec.decoder is not None:
                    try:
                        decoders[cid] = spec.decoder(res.schemas[ch.schema_id].data, frames)
                    except (KeyError, ValueError) as err:
                        raise LogError(f"{path}: {spec.topic} has no usable schema ({err})") from None
            topic = topic_of[cid]
            counts[topic] = counts.get(topic, 0) + len(offs)
            if decoders[cid] is not None:
                decoders[cid].add(chunk, offs)
    meta = next((m for m in res.metadata if m.name == METADATA_NAME), None)
    if meta is None and CYCLE.topic not in {c.topic for c in res.channels.values()}:
        raise LogError(f"{path}: not an sr800_hil log (no {CYCLE.topic} channel, no {METADATA_NAME} record)")
    fields: dict[str, Any] = {}
    for spec in CHANNELS:
        fields.update(spec.absent)
    for d in decoders.values():
        if d is not None:
            fields.update(d.result())
    metadata = decode_metadata(meta.metadata) if meta else {}
    summary_rec = next((m for m in res.metadata if m.name == SUMMARY_NAME), None)
    config = metadata.get("config") if isinstance(metadata.get("config"), dict) else {}
    return LogData(
        path=path, complete=res.complete, stop_reason=res.stop_reason, metadata=metadata, config=config,
        summary=decode_metadata(summary_rec.metadata) if summary_rec else None,
        attachments=res.attachments, message_counts=counts, **fields,
    )
