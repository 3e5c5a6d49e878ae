"""The bridge's MCAP files: channel layouts, a writer for them, and a fast reader.

Why our own reader: a 10-minute run holds 600k cycle messages; the mcap library's
`iter_messages` costs ~10 µs per message in Python and `make_reader` cannot open a file
whose writer died. This reader walks the records of the file in order (the same way for a
finished and an unfinished file), decompresses each chunk once, finds the message offsets
with a short loop, and turns each fixed-layout channel into one numpy array by a gather.
It stops at the first torn or corrupt chunk and reports the file as incomplete.

Channels (every encoding is one Foxglove decodes natively):

| topic         | schema (schema encoding)                | message encoding | rate                   |
|---------------|-----------------------------------------|------------------|------------------------|
| /cycle        | sr800_hil/msg/Cycle (ros2msg), fixed    | cdr              | every cycle            |
| /can/frames   | sr800_hil/msg/CanFrames (ros2msg)       | cdr              | batches of ≤ 64 frames |
| /events       | foxglove.Log (jsonschema)               | json             | rare                   |
| /weights      | sr800_hil/msg/Weights (ros2msg), fixed  | cdr              | log.weights_every      |
| /joint_states | foxglove.JointStates (jsonschema)       | json             | log.joint_states_every |

Every message's log_time is robot time (the record's `t`, k·T0) in ns, so Foxglove's
timeline is the control timeline and a lockstep run's log does not depend on wall time.
"""

from __future__ import annotations

import json
import mmap
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, Channel, Metadata, Schema
from mcap.writer import CompressionType, Writer

from hil.log.record import CYCLE_DTYPE, CYCLE_SCHEMA_NAME, RECORD_SIZE, cycle_msgdef

CDR_HEADER = b"\x00\x01\x00\x00"  # CDR little-endian encapsulation, no options
METADATA_NAME = "sr800_hil"
SUMMARY_NAME = "sr800_hil.summary"
LOG_FORMAT = "sr800_hil-log/1"

TOPIC_CYCLE = "/cycle"
TOPIC_FRAMES = "/can/frames"
TOPIC_EVENTS = "/events"
TOPIC_WEIGHTS = "/weights"
TOPIC_JOINTS = "/joint_states"

# One raw CAN frame: the shared-memory slot and the CDR element are the same 24 bytes.
FRAME_DTYPE = np.dtype(
    [
        ("t_ns", "<i8"),       # the loop's clock (same as the record's mono_ns), ns
        ("can_id", "<u4"),
        ("dlc", "u1"),
        ("direction", "u1"),   # 0 rx, 1 tx
        ("flags", "u1"),       # bit0 error frame, bit1 remote frame
        ("pad", "u1"),
        ("data", "u1", (8,)),
    ]
)
FRAME_STRUCT = struct.Struct("<qIBBBB8s")  # FRAME_DTYPE, for packing one frame without numpy
FRAMES_PER_MESSAGE = 64
DIR_RX, DIR_TX = 0, 1
FLAG_ERROR_FRAME, FLAG_REMOTE_FRAME = 1, 2

_SEP = "=" * 80
FRAMES_MSGDEF = (
    "sr800_hil/CanFrame[] frames\n"
    f"{_SEP}\nMSG: sr800_hil/CanFrame\n"
    "int64 t_ns\nuint32 can_id\nuint8 dlc\nuint8 direction\nuint8 flags\nuint8 pad\nuint8[8] data\n"
)
# CDR body of a batch: uint32 count, 4 bytes of padding (the int64 of the first element is
# 8-aligned), then the elements back to back (24 bytes each, so each stays 8-aligned).
_FRAMES_PREFIX = struct.Struct("<4sI4x")


def weights_dtype(n: int) -> np.dtype:
    return np.dtype([("k", "<i8"), ("t", "<f8"), ("w", "<f8", (n,))])


def weights_msgdef(n: int) -> str:
    return f"int64 k\nfloat64 t\nfloat64[{n}] w\n"


_TIME_SCHEMA = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
LOG_JSONSCHEMA = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "level": {
            "title": "foxglove.LogLevel",
            "type": "integer",
            "oneOf": [{"title": k, "const": v} for k, v in LOG_LEVELS.items()],
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}
JOINTS_JSONSCHEMA = {
    "title": "foxglove.JointStates",
    "description": "The state of a set of joints at a given time",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "joints": {
            "type": "array",
            "items": {
                "title": "foxglove.JointState",
                "type": "object",
                "properties": {
                    "name": {"type": "string"},
                    "position": {"type": "number"},
                    "velocity": {"type": "number"},
                    "acceleration": {"type": "number"},
                    "effort": {"type": "number"},
                },
            },
        },
    },
}
# Event kinds whose Foxglove level is above INFO; anything else is INFO.
_EVENT_LEVELS = {
    "fault": "ERROR", "safe_stop": "ERROR", "emcy": "ERROR", "error": "ERROR",
    "overrun": "WARNING", "warning": "WARNING", "dropped": "WARNING",
}

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class LogError(Exception):
    """A file that cannot be read as a bridge log; the message is the one line the user sees."""


def robot_ns(t: float) -> int:
    """Robot time in s -> MCAP log_time in ns (clamped at 0: log times are unsigned)."""
    return max(0, round(t * 1e9))


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def event_level(kind: str) -> int:
    return LOG_LEVELS[_EVENT_LEVELS.get(kind, "INFO")]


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
        self.frames_written = 0

    def add_channel(self, topic: str, schema_name: str, schema_encoding: str, schema: bytes,
                    message_encoding: str) -> int:
        sid = self.mcap.register_schema(schema_name, schema_encoding, schema)
        cid = self.mcap.register_channel(topic, message_encoding, sid)
        self.channels[topic] = cid
        self.counts[topic] = 0
        return cid

    def add_standard_channels(self, n_weights: int, joint_states: bool) -> None:
        """The channels of a bridge log (see the module docstring)."""
        self.add_channel(TOPIC_CYCLE, CYCLE_SCHEMA_NAME, "ros2msg", cycle_msgdef().encode(), "cdr")
        self.add_channel(TOPIC_FRAMES, "sr800_hil/msg/CanFrames", "ros2msg", FRAMES_MSGDEF.encode(), "cdr")
        self.add_channel(TOPIC_EVENTS, "foxglove.Log", "jsonschema",
                         json.dumps(LOG_JSONSCHEMA).encode(), "json")
        if n_weights > 0:
            self.add_channel(TOPIC_WEIGHTS, "sr800_hil/msg/Weights", "ros2msg",
                             weights_msgdef(n_weights).encode(), "cdr")
        if joint_states:
            self.add_channel(TOPIC_JOINTS, "foxglove.JointStates", "jsonschema",
                             json.dumps(JOINTS_JSONSCHEMA).encode(), "json")

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        self.mcap.add_metadata(name, _meta_strings(values))

    def attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0) -> None:
        self.mcap.add_attachment(create_time=0, log_time=log_time, name=name, media_type=media_type,
                                 data=data)

    def raw(self, topic: str, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        self.mcap.add_message(self.channels[topic], log_time, data, publish_time, sequence)
        self.counts[topic] += 1

    def cycles(self, recs: np.ndarray) -> None:
        """One /cycle message per record: CDR header + the record's bytes."""
        cid = self.channels[TOPIC_CYCLE]
        add = self.mcap.add_message
        raw = recs.tobytes()
        ts = np.maximum(np.rint(recs["t"] * 1e9), 0).astype(np.int64).tolist()
        mono = recs["mono_ns"].tolist()
        ks = (recs["k"] & 0xFFFFFFFF).tolist()
        n = RECORD_SIZE
        for i, (t_ns, m, k) in enumerate(zip(ts, mono, ks, strict=True)):
            add(cid, t_ns, CDR_HEADER + raw[i * n:(i + 1) * n], max(m, 0), k)
        self.counts[TOPIC_CYCLE] += len(ts)

    def frames(self, frames: np.ndarray, log_time: int) -> None:
        """Batches of ≤ FRAMES_PER_MESSAGE frames, all stamped `log_time` (each keeps its t_ns)."""
        for i in range(0, len(frames), FRAMES_PER_MESSAGE):
            batch = frames[i:i + FRAMES_PER_MESSAGE]
            data = _FRAMES_PREFIX.pack(CDR_HEADER, len(batch)) + batch.tobytes()
            self.raw(TOPIC_FRAMES, log_time, data, log_time)
        self.frames_written += len(frames)

    def event(self, t: float, kind: str, detail: str) -> None:
        t_ns = robot_ns(t)
        msg = {"timestamp": _stamp(t_ns), "level": event_level(kind), "message": detail,
               "name": kind, "file": "", "line": 0}
        self.raw(TOPIC_EVENTS, t_ns, json.dumps(msg).encode(), t_ns)

    def weights(self, rows: np.ndarray) -> None:
        raw = rows.tobytes()
        n = rows.dtype.itemsize
        for i, t in enumerate(rows["t"].tolist()):
            self.raw(TOPIC_WEIGHTS, robot_ns(t), CDR_HEADER + raw[i * n:(i + 1) * n], robot_ns(t))

    def joint_states(self, recs: np.ndarray, names: list[str]) -> None:
        for rec in recs.tolist():  # tuples in CYCLE_DTYPE field order
            r = dict(zip(CYCLE_DTYPE.names, rec, strict=True))
            t_ns = robot_ns(r["t"])
            joints = [{"name": nm, "position": float(r["q"][j]), "effort": float(r["tau_act"][j])}
                      for j, nm in enumerate(names)]
            msg = {"timestamp": _stamp(t_ns), "joints": joints}
            self.raw(TOPIC_JOINTS, t_ns, json.dumps(msg).encode(), t_ns)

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

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = 9, 12, 15
_U64 = struct.Struct("<Q")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log_time, publish_time
_MSG_HEAD_SIZE = MSG_HEAD.size     # 22
_CHUNK_HEAD = struct.Struct("<QQQI")


@dataclass
class RawChunk:
    """One chunk's decompressed records and, per channel id, the offsets of its messages' bodies."""

    data: bytes
    messages: dict[int, list[int]]

    def body_end(self, off: int) -> int:
        """End of the message whose body starts at `off` (its record length sits just before)."""
        return off + _U64.unpack_from(self.data, off - 8)[0]


@dataclass
class WalkResult:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False
    stop_reason: str = ""
    good_bytes: int = 0  # file bytes up to the end of the last intact record


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    if compression == "":
        return bytes(data)
    raise LogError(f"unsupported chunk compression {compression!r}")


def _parse_chunk(buf: memoryview, pos: int, end: int) -> tuple[bytes, str]:
    _start, _end, size, crc = _CHUNK_HEAD.unpack_from(buf, pos)
    p = pos + _CHUNK_HEAD.size
    (clen,) = struct.unpack_from("<I", buf, p)
    compression = bytes(buf[p + 4:p + 4 + clen]).decode()
    p += 4 + clen
    (rlen,) = _U64.unpack_from(buf, p)
    p += 8
    if p + rlen > end:
        raise ValueError("chunk records overrun the chunk")
    data = _decompress(compression, buf[p:p + rlen], size)
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        raise ValueError("chunk CRC or size mismatch")
    return data, compression


def _index_chunk(data: bytes, res: WalkResult) -> RawChunk:
    """Message offsets per channel; schemas and channels found inside the chunk go to `res`."""
    messages: dict[int, list[int]] = {}
    pos, n = 0, len(data)
    u64, u16 = _U64.unpack_from, _U16.unpack_from
    while pos + 9 <= n:
        op = data[pos]
        (ln,) = u64(data, pos + 1)
        body = pos + 9
        if op == _OP_MESSAGE:
            (cid,) = u16(data, body)
            lst = messages.get(cid)
            if lst is None:
                lst = messages[cid] = []
            lst.append(body)
        elif op == _OP_SCHEMA:
            s = Schema.read(ReadDataStream(BytesIO(data[body:body + ln])))
            res.schemas[s.id] = s
        elif op == _OP_CHANNEL:
            c = Channel.read(ReadDataStream(BytesIO(data[body:body + ln])))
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
            if bytes(buf[:8]) != MAGIC:
                raise LogError(f"{path}: not an MCAP file")
            yield from _walk_records(buf, res)
        finally:
            buf.release()
            mm.close()


def _walk_records(buf: memoryview, res: WalkResult) -> Iterator[RawChunk]:
    pos, n = 8, len(buf)
    res.good_bytes = 8
    while True:
        if pos + 9 > n:
            res.stop_reason = "file ends without a footer"
            return
        op = buf[pos]
        (ln,) = _U64.unpack_from(buf, pos + 1)
        body, end = pos + 9, pos + 9 + ln
        if end > n:
            res.stop_reason = f"record at byte {pos} is cut off"
            return
        rec = buf[body:end]
        try:
            if op == _OP_CHUNK:
                data, _ = _parse_chunk(buf, body, end)
                chunk = _index_chunk(data, res)
            elif op == _OP_SCHEMA:
                s = Schema.read(ReadDataStream(BytesIO(rec)))
                res.schemas[s.id] = s
            elif op == _OP_CHANNEL:
                c = Channel.read(ReadDataStream(BytesIO(rec)))
                res.channels[c.id] = c
            elif op == _OP_METADATA:
                res.metadata.append(Metadata.read(ReadDataStream(BytesIO(rec))))
            elif op == _OP_ATTACHMENT:
                res.attachments.append(Attachment.read(ReadDataStream(BytesIO(rec))))
            elif op == _OP_FOOTER:
                res.complete = bytes(buf[end:end + 8]) == MAGIC
                res.good_bytes = end + 8 if res.complete else end
                res.stop_reason = "" if res.complete else "footer without closing magic"
                return
        except (ValueError, struct.error, UnicodeDecodeError, LookupError) as err:
            res.stop_reason = f"record at byte {pos} is corrupt ({err})"
            return
        if op == _OP_CHUNK:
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


def _gather(chunk: bytes, offsets: list[int], skip: int, size: int) -> bytes:
    """The `size` bytes starting `skip` bytes into each message body, back to back."""
    mv = memoryview(chunk)
    return b"".join([mv[o + skip:o + skip + size] for o in offsets])


def read_log(path: str | Path, *, frames: bool = True) -> LogData:
    """Read a bridge log, finished or not (see the module docstring for how and why).

    frames=False skips joining the raw CAN frames (LogData.frames is then empty; the count is
    still in message_counts and frame_count): `hil inspect` needs only the count.
    """
    path = Path(path)
    res = WalkResult()
    topic_of: dict[int, str] = {}
    cycle_parts: list[bytes] = []
    weight_parts: list[bytes] = []
    frame_parts: list[bytes] = []
    events: list[dict[str, Any]] = []
    counts: dict[str, int] = {}
    n_weights = n_frames = 0
    for chunk in walk(path, res):
        for cid, offs in chunk.messages.items():
            if cid not in topic_of:
                ch = res.channels.get(cid)
                topic_of[cid] = ch.topic if ch else f"<channel {cid}>"
                if topic_of[cid] == TOPIC_WEIGHTS:
                    n_weights = _weights_count(res.schemas[ch.schema_id].data)
            topic = topic_of[cid]
            counts[topic] = counts.get(topic, 0) + len(offs)
            skip = _MSG_HEAD_SIZE + 4  # message header, then the CDR encapsulation header
            if topic == TOPIC_CYCLE:
                cycle_parts.append(_gather(chunk.data, offs, skip, RECORD_SIZE))
            elif topic == TOPIC_WEIGHTS:
                weight_parts.append(_gather(chunk.data, offs, skip, weights_dtype(n_weights).itemsize))
            elif topic == TOPIC_FRAMES:
                n_frames += sum(_U32.unpack_from(chunk.data, off + _MSG_HEAD_SIZE + 4)[0] for off in offs)
                if frames:
                    frame_parts += [chunk.data[off + _MSG_HEAD_SIZE + _FRAMES_PREFIX.size:chunk.body_end(off)]
                                    for off in offs]
            elif topic == TOPIC_EVENTS:
                for off in offs:
                    m = json.loads(chunk.data[off + _MSG_HEAD_SIZE:chunk.body_end(off)])
                    ts = m["timestamp"]
                    events.append({"t": ts["sec"] + ts["nsec"] * 1e-9, "kind": m["name"],
                                   "detail": m["message"], "level": m["level"]})
    meta = next((m for m in res.metadata if m.name == METADATA_NAME), None)
    if meta is None and TOPIC_CYCLE not in {c.topic for c in res.channels.values()}:
        raise LogError(f"{path}: not an sr800_hil log (no {TOPIC_CYCLE} channel, no {METADATA_NAME} record)")
    metadata = decode_metadata(meta.metadata) if meta else {}
    summary_rec = next((m for m in res.metadata if m.name == SUMMARY_NAME), None)
    records = np.frombuffer(b"".join(cycle_parts), dtype=CYCLE_DTYPE)
    weights = None
    if n_weights:
        wd = weights_dtype(n_weights)
        weights = np.frombuffer(b"".join(weight_parts), dtype=wd)
    config = metadata.get("config") if isinstance(metadata.get("config"), dict) else {}
    return LogData(
        path=path, complete=res.complete, stop_reason=res.stop_reason, records=records,
        frames=np.frombuffer(b"".join(frame_parts), dtype=FRAME_DTYPE), frame_count=n_frames,
        events=events, weights=weights, metadata=metadata, config=config,
        summary=decode_metadata(summary_rec.metadata) if summary_rec else None,
        attachments=res.attachments, message_counts=counts,
    )


def _weights_count(msgdef: bytes) -> int:
    for line in msgdef.decode().splitlines():
        if line.startswith("float64[") and line.endswith(" w"):
            return int(line[len("float64["):line.index("]")])
    raise LogError("weights schema without a float64[N] w field")
