"""The bridge's MCAP files: a writer and a fast reader for the channels of `hil.log.channels`.

Why our own reader: a 10-minute run holds 600k cycle messages; the mcap library's
`iter_messages` costs ~10 µs per message in Python and `make_reader` cannot open a file
whose writer died. This reader walks the records of the file in order (the same way for a
finished and an unfinished file), decompresses each chunk once, finds the message offsets
with a short loop, and hands each channel's messages to that channel's decoder (one gather
per chunk for the fixed-layout ones). It stops where the file is cut off (a crash) and
reports the file as incomplete; a damaged record whose extent is intact (a chunk or an
attachment failing its CRC) is passed over and named, so what follows it is still read, and
damage that hides where the next record starts is passed over up to the next intact chunk,
compressed or not.

It is built on the library's documented API only (`Opcode`, the record classes and their
`read` from a `ReadDataStream`, the `Writer`); the file's magic and the chunk's
decompression and CRC check follow the MCAP specification here, not the library's
undocumented helpers, which carry no promise from one release to the next. Not on
`StreamReader`: that one parses every MessageIndex record entry by entry in Python (771k
entries in a 10-minute log, +1.1 s on a ~1.6 s read) although a reader in file order never
needs them, and it cannot say where a torn record starts.
"""

from __future__ import annotations

import contextlib
import json
import mmap
import os
import re
import stat
import struct
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Metadata, Schema
from zstandard import ZstdError

from configs.schema import MAX_CHUNK_SIZE
from hil.log.channels import (
    BY_TOPIC,
    CHANNELS,
    CONFIG_RULES,
    CYCLE,
    EVENTS,
    JOINT_STATES,
    METADATA_NAME,
    SUMMARY_NAME,
    SUMMARY_RULES,
    WEIGHTS,
    Decoder,
    LogChannel,
    LogShape,
)

# The log's compressions by config name (log.compression). mcap's writer is imported only
# where a log is written (the writer process, `hil recover`): a process that only reads
# logs, `hil run`'s own among them, goes without its import.
COMPRESSIONS = ("zstd", "lz4", "none")


class LogError(Exception):
    """A file that cannot be read as a bridge log; the message is the one line the user sees."""


class PartialLogWarning(UserWarning):
    """A log read in part: damaged or foreign records were passed over (the message says which)."""


def _meta_strings(d: dict[str, Any]) -> dict[str, str]:
    """MCAP metadata maps str -> str: strings stay, anything else is stored as JSON."""
    return {str(k): v if isinstance(v, str) else json.dumps(v, default=str) for k, v in d.items()}


class LogWriter:
    """Writes one bridge log; used by the writer process and by `hil recover`.

    `target` is a path, or the descriptor of a file claimed for it (`hil.log.logfile`), which
    the writer then owns. `time_origin_ns` is added to every packed message's log time (robot
    time): the wall-clock start of the run, so Foxglove's timeline shows a date (0: log time is
    robot time)."""

    def __init__(self, target: Path | int, compression: str = "zstd", chunk_size: int = 262144,
                 time_origin_ns: int = 0):
        from mcap.writer import CompressionType, Writer

        self.time_origin_ns = time_origin_ns
        self._file = open(target, "wb")  # noqa: SIM115 - closed in finish()
        self.mcap = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=CompressionType[compression.upper()],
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
        add, origin = self.mcap.add_message, self.time_origin_ns
        n = 0
        for log_time, payload, publish_time, sequence in channel.pack(*data):
            add(cid, origin + log_time, payload, publish_time, sequence)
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

    def abandon(self) -> None:
        """After a write failed (a full disk): the file keeps what reached it, and whatever is
        still buffered goes to /dev/null instead, now or when the buffer is collected."""
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, self._file.fileno())
        finally:
            os.close(null)
        with contextlib.suppress(OSError, ValueError):
            self._file.close()

    def finish(self, summary: dict[str, Any] | None = None) -> int:
        """The summary record after the last chunk (the library would write it before the open
        chunk), then the file's index and footer: a file cut anywhere before the summary has
        none, so a summary always speaks of every chunk before it. Returns the file's size."""
        if summary is not None:
            self.mcap.flush()
            self.metadata(SUMMARY_NAME, summary)
        self.mcap.finish()
        size = self._file.tell()
        self._file.close()
        return size


# ---------------------------------------------------------------------------------------
# Reading

MAGIC = b"\x89MCAP0\r\n"  # the specification's magic, at the start and the end of every file
MAGIC_SIZE = len(MAGIC)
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

    def data_sizes(self, offsets: np.ndarray) -> np.ndarray:
        """Data length (int64) of each message whose data starts at one of `offsets` (vectorised:
        a chunk holds about a thousand messages, and a fixed-layout channel checks them all)."""
        lengths = np.ndarray((len(self.data) - 7,), "<i8", self.data, strides=(1,))  # the i64 at each byte
        return lengths[offsets - (MSG_HEAD.size + 8)] - MSG_HEAD.size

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
    chunks: int = 0      # intact chunks (and runs of unchunked messages) read
    after_footer: int = 0  # bytes after the footer's closing magic (another writer's, or damage)
    skipped: list[str] = field(default_factory=list)  # damaged records passed over, one line each


# What a record's bytes can raise when they are damaged: the decompressors' own errors
# included (zstd, and lz4's RuntimeError), and MemoryError for a size field gone huge.
_DAMAGE = (ValueError, struct.error, UnicodeDecodeError, LookupError, McapError, ZstdError, RuntimeError,
           MemoryError, OverflowError)
# Opcodes of no record: 0x00 and 0x10-0x7F are reserved (0x80-0xFF are private records, skipped).
_RESERVED_OPS = frozenset(range(0x10, 0x80)) | {0}
# The most a chunk of a bridge log holds, bytes: the writer closes its chunks at log.chunk_size
# (≤ MAX_CHUNK_SIZE), with the library's own limit at twice that as a backstop, which one
# message and the schema and channel records it brings may overrun (the largest message, the
# arm's scene, is a few KiB). A chunk claiming more is refused before anything is decompressed.
MAX_CHUNK_BYTES = 2 * MAX_CHUNK_SIZE + (1 << 20)
# What the search for the next intact chunk looks for: a chunk opcode, then (past length,
# start and end time, uncompressed size and CRC: 36 bytes) a compression name with its
# length prefix, "" for an uncompressed chunk. A lookahead, so that candidates may overlap:
# a false one that starts in the 45 bytes before a real chunk (a message index's timestamps
# and zeros make them) must not hide it.
_CHUNK_START = re.compile(rb"(?=\x06.{36}(?:\x04\x00\x00\x00zstd|\x03\x00\x00\x00lz4|\x00\x00\x00\x00))",
                          re.DOTALL)
_FOOTER_RECORD = _RECORD_HEAD.size + 20  # opcode, length, summary_start, summary_offset_start, crc


def _stream(body: bytes | memoryview) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


def _chunk_records(body: memoryview) -> bytes:
    """A chunk's records, decompressed and checked (sizes, CRC). Bounded: a size it claims
    beyond MAX_CHUNK_BYTES, or a zstd frame's content size that differs from it, is refused
    before decompressing, and no decompressor may give more than the chunk's size (a few
    KiB of zstd can claim or expand to gigabytes)."""
    chunk = Chunk.read(_stream(body))
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES or len(chunk.data) > MAX_CHUNK_BYTES:
        raise ValueError(f"claims {max(size, len(chunk.data))} bytes, more than a chunk of a bridge log "
                         f"holds ({MAX_CHUNK_BYTES})")
    data = _decompressed(chunk)
    if len(data) != size:
        raise ValueError(f"decompresses to more or less than the {size} bytes it claims")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError(f"crc validation failed in Chunk, expected: {chunk.uncompressed_crc}, "
                         f"calculated: {zlib.crc32(data)}")
    return data


def _decompressed(chunk: Chunk) -> bytes:
    """The chunk's data decompressed to at most uncompressed_size + 1 bytes (1: the overrun
    that shows the claim is false)."""
    size, data = chunk.uncompressed_size, chunk.data
    if chunk.compression == "zstd":
        declared = zstandard.frame_content_size(data)  # -1: not in the frame's header
        if declared not in (-1, size):
            raise ValueError(f"zstd frame claims {declared} bytes, the chunk {size}")
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size + 1)
    if chunk.compression == "lz4":
        return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    if chunk.compression == "":
        return data
    raise ValueError(f"unknown compression {chunk.compression[:20]!r}")


def _index_chunk(data: bytes, res: WalkResult, indexes: list[tuple[int, bytes]] | None = None) -> RawChunk:
    """Message offsets per channel; schemas and channels found inside the chunk go to `res`.
    The chunk's message `indexes` (`_message_indexes`) give them at once where they account
    for the whole chunk; else it is walked record by record.

    Raises ValueError for records that do not tile the chunk (a file written without CRCs
    can carry damage past the decompressor)."""
    indexed = _indexed(data, indexes) if indexes else None
    if indexed is not None:
        return RawChunk(data, indexed)
    messages: dict[int, list[int]] = {}
    pos, n = 0, len(data)
    head, msg_head = _RECORD_HEAD.unpack_from, MSG_HEAD.size
    op_message, op_schema, op_channel = Opcode.MESSAGE.value, Opcode.SCHEMA.value, Opcode.CHANNEL.value
    while pos + _RECORD_HEAD.size <= n:
        op, ln = head(data, pos)
        body = pos + _RECORD_HEAD.size
        if op == op_message:
            if ln < msg_head:
                raise ValueError(f"message at chunk byte {pos} is {ln} bytes, shorter than its header")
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
    if pos != n:  # a record ran past the end, or bytes too few for one are left
        raise ValueError(f"records do not tile the chunk ({pos - n:+d} bytes at its end)")
    return RawChunk(data, messages)


_INDEX_HEAD = struct.Struct("<HI")  # a message index's body: channel id, bytes of its (time, offset) entries


def _message_indexes(buf: memoryview, pos: int) -> list[tuple[int, bytes]]:
    """The message index records that follow a chunk ending at `pos`: (channel id, its
    entries' bytes) each; [] where one is cut off or malformed (the chunk is then walked)."""
    out = []
    n = len(buf)
    while pos + _RECORD_HEAD.size <= n:
        op, ln = _RECORD_HEAD.unpack_from(buf, pos)
        body = pos + _RECORD_HEAD.size
        if op != Opcode.MESSAGE_INDEX:
            break
        if ln < _INDEX_HEAD.size or body + ln > n:
            return []
        cid, size = _INDEX_HEAD.unpack_from(buf, body)
        if size != ln - _INDEX_HEAD.size or size % 16:
            return []
        out.append((cid, bytes(buf[body + _INDEX_HEAD.size:body + ln])))
        pos = body + ln
    return out


def _indexed(data: bytes, indexes: list[tuple[int, bytes]]) -> dict[int, list[int]] | None:
    """What walking the chunk would find, from its message indexes (numpy over every entry at
    once, where the walk costs a Python step per message): the data offsets per channel, in
    the chunk's order, channels by first appearance. Only if the indexed records are
    messages of the indexed channels that tile the chunk from its first byte to its last;
    None otherwise (schema or channel records inside it, an index that disagrees: walk it)."""
    n, head, msg = len(data), _RECORD_HEAD.size, MSG_HEAD.size
    entries = [np.frombuffer(e, dtype="<u8")[1::2] for _, e in indexes]  # (log time, offset) pairs
    counts = [len(e) for e in entries]
    if n < head + msg + 2 or not sum(counts):
        return None
    starts = np.concatenate(entries)
    cids = np.repeat(np.array([c for c, _ in indexes], dtype=np.int64), counts)
    order = np.argsort(starts, kind="stable")
    starts, cids = starts[order], cids[order]
    if starts[0] != 0 or starts[-1] > n - head - msg:
        return None
    starts = starts.astype(np.int64)
    lengths = np.ndarray((n - head + 1,), "<u8", data, offset=1, strides=(1,))[starts]
    channels = np.ndarray((n - head - 1,), "<u2", data, offset=head, strides=(1,))[starts]
    ops = np.frombuffer(data, dtype=np.uint8)[starts]
    if not ((ops == Opcode.MESSAGE.value).all() and (channels == cids).all()
            and (lengths >= msg).all() and (lengths <= n).all()):
        return None
    ends = starts + head + lengths.astype(np.int64)
    if ends[-1] != n or not np.array_equal(ends[:-1], starts[1:]):
        return None
    at = starts + head + msg
    first = np.unique(cids, return_index=True)
    return {c: at[cids == c].tolist() for c in first[0][np.argsort(first[1])].tolist()}


def walk(path: Path, res: WalkResult) -> Iterator[RawChunk]:
    """Yield the chunks of a log in file order, filling `res` with everything else.

    Ends normally at the footer (res.complete) or where the file is cut off or unreadable
    (res.stop_reason says where). A damaged record whose extent is intact (a chunk failing
    its CRC or decompression, a corrupt metadata record) is passed over and named in
    res.skipped; a run of messages outside any chunk (an unchunked file) is yielded as a chunk.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO must not block the open
    except OSError as err:
        raise LogError(f"{path}: cannot read ({err.strerror})") from None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise LogError(f"{path}: not a regular file (a pipe, FIFO or device cannot be read as a log)")
        try:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            raise LogError(f"{path}: not an MCAP file (empty)") from None
        except OSError as err:
            raise LogError(f"{path}: cannot read ({err.strerror})") from None
        buf = memoryview(mm)
        try:
            if bytes(buf[:MAGIC_SIZE]) != MAGIC:
                raise LogError(f"{path}: not an MCAP file")
            yield from _walk_records(buf, res)
        finally:
            buf.release()
            mm.close()


def _finished(buf: memoryview) -> bool:
    """Does the file end as a finished MCAP does: a footer record, then the magic."""
    n = len(buf)
    if n < 2 * MAGIC_SIZE + _FOOTER_RECORD or bytes(buf[n - MAGIC_SIZE:]) != MAGIC:
        return False
    return _RECORD_HEAD.unpack_from(buf, n - MAGIC_SIZE - _FOOTER_RECORD) == (Opcode.FOOTER, 20)


def _summary_channels(buf: memoryview, res: WalkResult) -> None:
    """Schemas and channels from a finished file's summary section, read ahead of the data, so
    that a damaged first chunk (which holds them) does not orphan every later message. The
    walk in file order meets them again; anything unreadable here is left to it."""
    footer_at = len(buf) - MAGIC_SIZE - _FOOTER_RECORD
    pos = struct.unpack_from("<Q", buf, footer_at + _RECORD_HEAD.size)[0]
    if not MAGIC_SIZE <= pos < footer_at:
        return
    while pos + _RECORD_HEAD.size <= footer_at:
        op, ln = _RECORD_HEAD.unpack_from(buf, pos)
        body = pos + _RECORD_HEAD.size
        if body + ln > footer_at:
            return
        try:
            with buf[body:body + ln] as rec:
                if op == Opcode.SCHEMA:
                    s = Schema.read(_stream(rec))
                    res.schemas.setdefault(s.id, s)
                elif op == Opcode.CHANNEL:
                    c = Channel.read(_stream(rec))
                    res.channels.setdefault(c.id, c)
        except _DAMAGE:
            return
        pos = body + ln


def _next_chunk(buf: memoryview, start: int) -> int:
    """Offset of the first intact chunk (compressed or not) after `start`, -1 if none: where
    to go on when damage hides where the next record starts (a length field, an opcode).
    An intact chunk passes its CRC and its records tile it (an uncompressed one may carry no
    CRC, and zero bytes followed by zeros would pass as one without the tiling)."""
    for hit in _CHUNK_START.finditer(buf, start + 1):
        at = hit.start()
        ln = _RECORD_HEAD.unpack_from(buf, at)[1]
        if at + _RECORD_HEAD.size + ln > len(buf):
            continue
        try:
            with buf[at + _RECORD_HEAD.size:at + _RECORD_HEAD.size + ln] as rec:
                _index_chunk(_chunk_records(rec), WalkResult())
        except _DAMAGE:
            continue
        return at
    return -1


def _attachment(rec: memoryview, pos: int, res: WalkResult) -> None:
    """An attachment record to res.attachments, unless it fails its CRC (0: none was
    computed), which puts it in res.skipped by name."""
    a = Attachment.read(_stream(rec))
    crc = struct.unpack_from("<I", rec, len(rec) - 4)[0]
    if crc and crc != zlib.crc32(rec[:len(rec) - 4]):
        res.skipped.append(f"attachment {a.name[:60]!r} at byte {pos} fails its CRC; skipped")
    else:
        res.attachments.append(a)


def _walk_records(buf: memoryview, res: WalkResult) -> Iterator[RawChunk]:
    pos, n = MAGIC_SIZE, len(buf)
    finished = _finished(buf)
    if finished:
        _summary_channels(buf, res)
    res.good_bytes = pos
    run = -1  # start of the current run of messages outside any chunk, -1: none
    while True:
        op, ln = _RECORD_HEAD.unpack_from(buf, pos) if pos + _RECORD_HEAD.size <= n else (None, 0)
        body, end = pos + _RECORD_HEAD.size, pos + _RECORD_HEAD.size + ln
        if run >= 0 and op != Opcode.MESSAGE:
            try:
                chunk = _index_chunk(bytes(buf[run:pos]), res)
            except _DAMAGE as err:
                res.skipped.append(f"messages outside chunks at bytes {run}-{pos} are damaged ({err}); "
                                   "skipped")
            else:
                res.chunks += 1
                yield chunk
            run = -1
        if op is None:
            _stop(res, "file ends without a footer", damage=finished)
            return
        if end > n or op in _RESERVED_OPS:
            where = f"record at byte {pos} is cut off" if end > n else \
                f"no MCAP record at byte {pos} (opcode 0x{op:02x})"
            resume = _next_chunk(buf, pos)
            if resume < 0:
                _stop(res, where, damage=finished or end <= n)
                return
            what = f"record at byte {pos} has a length past the file's end" if end > n else where
            res.skipped.append(f"{what}: bytes {pos}-{resume} skipped, up to the next intact chunk")
            pos = resume
            continue
        if op == Opcode.MESSAGE:
            run = pos if run < 0 else run
            res.good_bytes = pos = end
            continue
        chunk = None
        try:
            with buf[body:end] as rec:
                if op == Opcode.CHUNK:
                    chunk = _index_chunk(_chunk_records(rec), res, _message_indexes(buf, end))
                elif op == Opcode.SCHEMA:
                    s = Schema.read(_stream(rec))
                    res.schemas[s.id] = s
                elif op == Opcode.CHANNEL:
                    c = Channel.read(_stream(rec))
                    res.channels[c.id] = c
                elif op == Opcode.METADATA:
                    res.metadata.append(Metadata.read(_stream(rec)))
                elif op == Opcode.ATTACHMENT:
                    _attachment(rec, pos, res)
                elif op == Opcode.FOOTER:
                    Footer.read(_stream(rec))
                    _footer(buf, end, res)
                    return
        except _DAMAGE as err:
            res.skipped.append(f"{Opcode(op).name.lower()} record at byte {pos} is damaged ({err}); skipped")
        if chunk is not None:
            res.chunks += 1
            yield chunk
        res.good_bytes = pos = end


def _footer(buf: memoryview, end: int, res: WalkResult) -> None:
    """The walk's end at a footer that ends at `end`: complete only when the closing magic
    follows and nothing after it (a file two runs wrote at once held one log, then the
    other's bytes: those are named, not passed over in silence)."""
    closed = bytes(buf[end:end + MAGIC_SIZE]) == MAGIC
    res.good_bytes = end + MAGIC_SIZE if closed else end
    res.after_footer = len(buf) - res.good_bytes if closed else 0
    res.complete = closed and not res.after_footer
    if not closed:
        _stop(res, "footer without closing magic", damage=False)
    elif res.after_footer:
        _stop(res, f"{res.after_footer} bytes after the footer (bytes {res.good_bytes}-{len(buf)})",
              damage=True)


def _stop(res: WalkResult, where: str, damage: bool) -> None:
    """End of the walk short of the footer: a torn tail (a crash) or, in a file that was
    finished, or at bytes no writer produces, damage that hides the rest of the file."""
    res.stop_reason = where
    if damage:
        res.skipped.append(f"{where}; the rest of the file is not read")


def warn_partial(path: Path, skipped: list[str], kept: str) -> None:
    """One PartialLogWarning per thing skipped, then one saying what was kept."""
    for what in skipped:
        warnings.warn(f"{path}: {what}", PartialLogWarning, stacklevel=3)
    if skipped:
        warnings.warn(f"{path}: partial result: kept {kept}", PartialLogWarning, stacklevel=3)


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
    skipped: list[str]             # what could not be read, one line each; [] for an intact log
    bytes_after_footer: int = 0    # what follows the footer's closing magic (never a log's own)


def decode_metadata(values: dict[str, str]) -> dict[str, Any]:
    """Inverse of the writer's str -> str encoding: JSON values decoded, plain strings kept."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def _decoder(spec: LogChannel, ch: Channel, res: WalkResult, bulk: bool) -> Decoder | None:
    """The table's decoder for a channel of one of our topics; ValueError says why it does not fit."""
    sch = res.schemas.get(ch.schema_id)
    if sch is None:
        raise ValueError(f"schema id {ch.schema_id} is not in the file")
    found = (sch.name, sch.encoding, ch.message_encoding)
    if found != (spec.schema_name, spec.schema_encoding, spec.message_encoding):
        raise ValueError("schema {!r} ({}, {} messages)".format(*found)
                         + f", not {spec.schema_name!r}")
    return spec.decoder(sch.data, bulk) if spec.decoder is not None else None


def _checked(tree: dict[str, Any], rules: dict[str, Any], what: str, skipped: list[str]) -> dict[str, Any]:
    """`tree` without the ruled keys whose value fails its rule (or sits under a non-object)."""
    tree = json.loads(json.dumps(tree))  # a private copy to prune
    for dotted, ok in rules.items():
        node, parts = tree, dotted.split(".")
        for i, part in enumerate(parts):
            if part not in node:
                break
            last = i == len(parts) - 1
            if (last and not ok(node[part])) or (not last and not isinstance(node[part], dict)):
                skipped.append(f"{what} {'.'.join(parts[:i + 1])} = {json.dumps(node[part])[:60]} ignored "
                               f"(not {'a valid value' if last else 'an object'})")
                del node[part]
                break
            node = node[part]
    return tree


# What the writer's summary counts (its key) against what the file holds (a topic's messages;
# frames are counted one by one, not by batch).
_SUMMARY_COUNTS = {"records": CYCLE.topic, "events": EVENTS.topic, "weights": WEIGHTS.topic,
                   "joint_states": JOINT_STATES.topic, "frames": None}


def short_of_summary(summary: dict[str, Any], counts: dict[str, int], frame_count: int) -> list[str]:
    """[] or one line naming each count of the writer's summary that the file does not hold:
    a log is whole only with every record its writer said it wrote (a file cut after its
    summary, a chunk lost in between, a recovered copy of a damaged log)."""
    held = {key: frame_count if topic is None else counts.get(topic, 0)
            for key, topic in _SUMMARY_COUNTS.items()}
    off = [f"{held[key]} of {summary[key]} {key}" for key in _SUMMARY_COUNTS
           if summary.get(key) is not None and summary[key] != held[key]]
    return [f"short of its writer's summary: {', '.join(off)}"] if off else []


def read_log(path: str | Path, *, frames: bool = True) -> LogData:
    """Read a bridge log, finished or not (see the module docstring for how and why).

    frames=False skips joining the raw CAN frames (LogData.frames is then empty; the count is
    still in message_counts and frame_count): `hil inspect` needs only the count. What could
    not be read (damaged chunks, channels or messages of another layout, bad metadata) is
    passed over, listed in LogData.skipped and reported as PartialLogWarning.
    """
    path = Path(path)
    res = WalkResult()
    topic_of: dict[int, str] = {}
    decoders: dict[int, Decoder | None] = {}  # channel id -> its table decoder (None: counted only)
    unfit: dict[str, str] = {}  # topic -> why its channel was not decoded
    counts: dict[str, int] = {}
    for chunk in walk(path, res):
        for cid, offs in chunk.messages.items():
            if cid not in topic_of:
                ch = res.channels.get(cid)
                topic_of[cid] = ch.topic if ch else f"<channel {cid}>"
                spec = BY_TOPIC.get(topic_of[cid])
                decoders[cid] = None
                if spec is not None and any(topic_of[c] == spec.topic for c in decoders if c != cid):
                    unfit[spec.topic] = f"a second {spec.topic} channel (id {cid})"
                elif spec is not None:
                    try:
                        decoders[cid] = _decoder(spec, ch, res, frames)
                    except (ValueError, TypeError, UnicodeDecodeError) as err:
                        unfit[spec.topic] = str(err)
            topic = topic_of[cid]
            counts[topic] = counts.get(topic, 0) + len(offs)
            if decoders[cid] is not None:
                decoders[cid].add(chunk, offs)
    meta = next((m for m in res.metadata if m.name == METADATA_NAME), None)
    if CYCLE.topic in unfit and meta is None:
        raise LogError(f"{path}: not an sr800_hil log ({CYCLE.topic}: {unfit[CYCLE.topic]})")
    if meta is None and CYCLE.topic not in {c.topic for c in res.channels.values()}:
        raise LogError(f"{path}: not an sr800_hil log (no {CYCLE.topic} channel, no {METADATA_NAME} record)")
    skipped = list(res.skipped)
    skipped += [f"{topic}: channel not read ({why})" for topic, why in unfit.items()]
    orphans = sum(n for t, n in counts.items() if t.startswith("<channel "))
    if orphans:
        skipped.append(f"{orphans} messages of channels defined in no readable record skipped")
    fields: dict[str, Any] = {}
    for spec in CHANNELS:
        fields.update(spec.absent)
    for cid, d in decoders.items():
        if d is not None:
            fields.update(d.result())
            if d.rejected:
                skipped.append(f"{topic_of[cid]}: {d.rejected} of {counts[topic_of[cid]]} messages not of "
                               "its layout, skipped")
    metadata = decode_metadata(meta.metadata) if meta else {}
    config = metadata.get("config", {})
    if not isinstance(config, dict):
        skipped.append(f"metadata: config ignored (not a JSON object: {str(config)[:60]!r})")
        config = {}
    summary_rec = next((m for m in res.metadata if m.name == SUMMARY_NAME), None)
    summary = _checked(decode_metadata(summary_rec.metadata), SUMMARY_RULES, "summary:", skipped) \
        if summary_rec else None
    short = short_of_summary(summary or {}, counts, fields["frame_count"])
    skipped += short
    log = LogData(
        path=path, complete=res.complete and not short, stop_reason=res.stop_reason or "; ".join(short),
        metadata=metadata, config=_checked(config, CONFIG_RULES, "config:", skipped), summary=summary,
        attachments=res.attachments, message_counts=counts, skipped=skipped,
        bytes_after_footer=res.after_footer, **fields,
    )
    warn_partial(path, skipped, f"{res.chunks} chunks: {len(log.records)} cycles, {log.frame_count} "
                                f"frames, {len(log.events)} events")
    return log
