"""The log's layout in one place: every channel, its schema, how it is packed and read back.

Why one table: the writer (`mcapio.LogWriter.add_standard_channels`) and the reader
(`mcapio.read_log`) both iterate `CHANNELS`, so a topic, schema name or schema text is
written down once and the two sides cannot drift apart. Every encoding is one Foxglove
decodes natively (ros2msg + cdr, jsonschema + json); docs/logs.md describes the layout.

A packer turns what the writer process drained from a ring into MCAP messages
(log_time, data, publish_time, sequence). A decoder gets, chunk by chunk, the decompressed
chunk (`mcapio.RawChunk`) and the offsets of that channel's message data in it, and returns
the fields of `mcapio.LogData` it fills. Every packer's log_time is robot time (the record's
`t`, k·T0) in ns; the writer adds the run's time origin (docs/logs.md, "Time").
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

import configs
from drivers.frames import DIR_RX, DIR_TX
from hil.log import scene
from hil.log.record import CYCLE_DTYPE, CYCLE_SCHEMA_NAME, RECORD_SIZE, cycle_msgdef

CDR_HEADER = b"\x00\x01\x00\x00"  # CDR little-endian encapsulation, no options
_CDR_HEADER_U32 = int.from_bytes(CDR_HEADER, "little")

# The records beside the channels: run metadata (first), the writer's summary (last, only
# when it finished) and the config file as an attachment.
METADATA_NAME = "sr800_hil"
SUMMARY_NAME = "sr800_hil.summary"
LOG_FORMAT = "sr800_hil-log/1"
CONFIG_ATTACHMENT = ("config.yaml", "application/yaml")

Message = tuple[int, bytes, int, int]  # log_time, data, publish_time, sequence


def robot_ns(t: float) -> int:
    """Robot time in s -> MCAP log_time in ns (clamped at 0: log times are unsigned)."""
    return max(0, round(t * 1e9))


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


class Chunk(Protocol):
    """What a decoder reads: a decompressed chunk (`mcapio.RawChunk`)."""

    data: bytes

    def data_end(self, off: int) -> int: ...

    def data_sizes(self, offsets: np.ndarray) -> np.ndarray: ...


class Decoder(Protocol):
    """A channel's reader: fed chunk by chunk, then asked for its LogData fields.

    Messages that are not of the channel's layout (a foreign writer, damage in a file
    written without CRCs) are passed over and counted in `rejected`."""

    rejected: int

    def add(self, chunk: Chunk, offsets: list[int]) -> None: ...

    def result(self) -> dict[str, Any]: ...


def expect_schema(schema: bytes, text: str) -> None:
    """A fixed-layout channel decodes only the schema text it was written with."""
    if schema != text.encode():
        raise ValueError("its schema text is not this layout's")


def _gather(data: bytes, offsets: list[int], size: int) -> bytes:
    """The `size` CDR body bytes of each message (after its CDR header), back to back."""
    mv = memoryview(data)
    skip = len(CDR_HEADER)
    return b"".join([mv[o + skip:o + skip + size] for o in offsets])


# --- /cycle -----------------------------------------------------------------------------


def pack_cycles(recs: np.ndarray) -> Iterator[Message]:
    """One message per record: CDR header + the record's bytes; publish_time mono_ns, sequence k."""
    raw = recs.tobytes()
    ts = np.maximum(np.rint(recs["t"] * 1e9), 0).astype(np.int64).tolist()
    mono = recs["mono_ns"].tolist()
    ks = (recs["k"] & 0xFFFFFFFF).tolist()
    n = RECORD_SIZE
    for i, (t_ns, m, k) in enumerate(zip(ts, mono, ks, strict=True)):
        yield t_ns, CDR_HEADER + raw[i * n:(i + 1) * n], max(m, 0), k


class _FixedDecoder:
    """A fixed-layout channel read back as one numpy array (one gather per chunk)."""

    def __init__(self, field: str, dtype: np.dtype):
        self.field, self.dtype, self.parts, self.rejected = field, dtype, [], 0

    def add(self, chunk: Chunk, offsets: list[int]) -> None:
        size, data, at = self.dtype.itemsize, chunk.data, np.array(offsets)
        heads = np.ndarray((len(data) - 3,), "<u4", data, strides=(1,))[at]  # the u32 at each offset
        fits = (chunk.data_sizes(at) == len(CDR_HEADER) + size) & (heads == _CDR_HEADER_U32)
        if not fits.all():
            self.rejected += int(np.count_nonzero(~fits))
            offsets = [o for o, ok in zip(offsets, fits.tolist(), strict=True) if ok]
        self.parts.append(_gather(data, offsets, size))

    def result(self) -> dict[str, Any]:
        return {self.field: np.frombuffer(b"".join(self.parts), dtype=self.dtype)}


# --- /can/frames ------------------------------------------------------------------------

# One raw CAN frame: the shared-memory slot and the CDR element are the same 24 bytes.
FRAME_DTYPE = np.dtype(
    [
        ("t_ns", "<i8"),       # the loop's clock (same as the record's mono_ns), ns
        ("can_id", "<u4"),
        ("dlc", "u1"),
        ("direction", "u1"),   # drivers.frames: DIR_RX, DIR_TX
        ("flags", "u1"),       # drivers.frames: FLAG_ERROR_FRAME, FLAG_REMOTE_FRAME, FLAG_EXTENDED_ID
        ("pad", "u1"),
        ("data", "u1", (8,)),
    ]
)
# FRAME_DTYPE, for packing one frame without numpy: (t_ns, can_id, dlc, direction, flags, data),
# the pad byte written as 0 by the struct itself (`x`); the order of DriveLink's frame hook
FRAME_STRUCT = struct.Struct("<qIBBBx8s")
assert FRAME_STRUCT.size == FRAME_DTYPE.itemsize
FRAMES_PER_MESSAGE = 64

_SEP = "=" * 80
FRAMES_MSGDEF = (
    "sr800_hil/CanFrame[] frames\n"
    f"{_SEP}\nMSG: sr800_hil/CanFrame\n"
    "int64 t_ns\nuint32 can_id\nuint8 dlc\nuint8 direction\nuint8 flags\nuint8 pad\nuint8[8] data\n"
)
# CDR body of a batch: uint32 count, 4 bytes of padding (the int64 of the first element is
# 8-aligned), then the elements back to back (24 bytes each, so each stays 8-aligned).
_FRAMES_PREFIX = struct.Struct("<4sI4x")
assert (DIR_RX, DIR_TX) == (0, 1)  # the msgdef's comment in docs/logs.md


def pack_frames(frames: np.ndarray, log_time: int) -> Iterator[Message]:
    """Batches of ≤ FRAMES_PER_MESSAGE frames, all stamped `log_time` (each keeps its t_ns)."""
    for i in range(0, len(frames), FRAMES_PER_MESSAGE):
        batch = frames[i:i + FRAMES_PER_MESSAGE]
        yield log_time, _FRAMES_PREFIX.pack(CDR_HEADER, len(batch)) + batch.tobytes(), log_time, 0


class _FramesDecoder:
    """Counts the frames; joins them into one FRAME_DTYPE array only if asked (`bulk`)."""

    def __init__(self, bulk: bool):
        self.bulk, self.count, self.parts, self.rejected = bulk, 0, [], 0

    def add(self, chunk: Chunk, offsets: list[int]) -> None:
        data, prefix, item = chunk.data, _FRAMES_PREFIX.unpack_from, FRAME_DTYPE.itemsize
        for o, size in zip(offsets, chunk.data_sizes(np.array(offsets)).tolist(), strict=True):
            head, n = prefix(data, o) if size >= _FRAMES_PREFIX.size else (b"", -1)
            if head != CDR_HEADER or size != _FRAMES_PREFIX.size + n * item:
                self.rejected += 1
                continue
            self.count += n
            if self.bulk:
                self.parts.append(data[o + _FRAMES_PREFIX.size:o + size])

    def result(self) -> dict[str, Any]:
        return {"frames": np.frombuffer(b"".join(self.parts), dtype=FRAME_DTYPE), "frame_count": self.count}


# --- /events ----------------------------------------------------------------------------

EVENT_TEXT = 448  # bytes of an event's detail kept in its ring slot (utf-8, cut beyond)
EVENT_DTYPE = np.dtype([("t", "<f8"), ("kind", "S56"), ("detail", f"S{EVENT_TEXT}")])  # the ring slot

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
        "robot_time": _TIME_SCHEMA,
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
# Event kinds whose Foxglove level is above INFO; anything else is INFO.
_EVENT_LEVELS = {
    "fault": "ERROR", "safe_stop": "ERROR", "emcy": "ERROR", "error": "ERROR",
    "overrun": "WARNING", "warning": "WARNING", "dropped": "WARNING", "emcy_before_enable": "WARNING",
}


def event_level(kind: str) -> int:
    return LOG_LEVELS[_EVENT_LEVELS.get(kind, "INFO")]


def event_slots(events: Iterable[tuple[float, str, str]]) -> np.ndarray:
    """(t, kind, detail) as EVENT_DTYPE slots, kind and detail cut to fit."""
    return np.array([(t, kind.encode()[:56], detail.encode()[:EVENT_TEXT]) for t, kind, detail in events],
                    dtype=EVENT_DTYPE)


def pack_events(events: np.ndarray, origin_ns: int = 0) -> Iterator[Message]:
    """One foxglove.Log message per EVENT_DTYPE slot (the kind is the log's name). Its
    `timestamp` is the log time (origin + robot time, as every channel's), `robot_time` the
    robot time the reader takes."""
    for e in events:
        t_ns = robot_ns(float(e["t"]))
        kind, detail = e["kind"].decode(errors="replace"), e["detail"].decode(errors="replace")
        msg = {"timestamp": _stamp(origin_ns + t_ns), "robot_time": _stamp(t_ns), "level": event_level(kind),
               "message": detail, "name": kind, "file": "", "line": 0}
        yield t_ns, json.dumps(msg).encode(), t_ns, 0


class _EventsDecoder:
    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self.rejected = 0

    def add(self, chunk: Chunk, offsets: list[int]) -> None:
        for o in offsets:
            try:
                m = json.loads(chunk.data[o:chunk.data_end(o)])
                # logs before robot_time carried robot time in timestamp
                ts = m["robot_time"] if "robot_time" in m else m["timestamp"]
                event = {"t": float(ts["sec"]) + float(ts["nsec"]) * 1e-9, "kind": m["name"],
                         "detail": m["message"], "level": int(m["level"])}
            except (ValueError, TypeError, KeyError, OverflowError, RecursionError):
                self.rejected += 1
                continue
            if isinstance(event["kind"], str) and isinstance(event["detail"], str):
                self.events.append(event)
            else:
                self.rejected += 1

    def result(self) -> dict[str, Any]:
        return {"events": self.events}


# --- /weights ---------------------------------------------------------------------------


def weights_dtype(n: int) -> np.dtype:
    return np.dtype([("k", "<i8"), ("t", "<f8"), ("w", "<f8", (n,))])


# weights_dtype's k and t, for packing a slot without numpy; the weights' bytes follow them
WEIGHTS_HEAD = struct.Struct("<qd")
assert weights_dtype(1).fields["w"][1] == WEIGHTS_HEAD.size


def weights_msgdef(n: int) -> str:
    return f"int64 k\nfloat64 t\nfloat64[{n}] w\n"


MAX_WEIGHTS = 1 << 16  # more than any controller has; a bigger N is a foreign or damaged schema


def weights_count(msgdef: bytes) -> int:
    """N of a /weights schema: the reader's dtype comes from the file, not from a config."""
    for line in msgdef.decode().splitlines():
        if line.startswith("float64[") and line.endswith(" w"):
            n = int(line[len("float64["):line.index("]")])
            if not 0 < n <= MAX_WEIGHTS:
                raise ValueError(f"{n} weights")
            expect_schema(msgdef, weights_msgdef(n))
            return n
    raise ValueError("weights schema without a float64[N] w field")


def pack_weights(rows: np.ndarray) -> Iterator[Message]:
    raw = rows.tobytes()
    n = rows.dtype.itemsize
    for i, t in enumerate(rows["t"].tolist()):
        yield robot_ns(t), CDR_HEADER + raw[i * n:(i + 1) * n], robot_ns(t), 0


# --- /joint_states ----------------------------------------------------------------------

JOINTS_JSONSCHEMA = {
    "title": "foxglove.JointStates",
    "description": "The state of a set of joints at a given time",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "robot_time": _TIME_SCHEMA,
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


def pack_joint_states(recs: np.ndarray, names: list[str], origin_ns: int = 0) -> Iterator[Message]:
    """For Foxglove's 3D and Plot panels only: the reader takes the same values from /cycle.
    `timestamp` is the log time (origin + robot time), `robot_time` the record's t."""
    for rec in recs.tolist():  # tuples in CYCLE_DTYPE field order
        r = dict(zip(CYCLE_DTYPE.names, rec, strict=True))
        t_ns = robot_ns(r["t"])
        joints = [{"name": nm, "position": float(r["q"][j]), "effort": float(r["tau_act"][j])}
                  for j, nm in enumerate(names)]
        msg = {"timestamp": _stamp(origin_ns + t_ns), "robot_time": _stamp(t_ns), "joints": joints}
        yield t_ns, json.dumps(msg).encode(), t_ns, 0


# --- the table --------------------------------------------------------------------------


@dataclass(frozen=True)
class LogShape:
    """What varies between runs' logs: which optional channels exist, the weights' length."""

    n_weights: int
    joint_states: bool


@dataclass(frozen=True)
class LogChannel:
    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    schema: Callable[[LogShape], str]        # the schema text
    present: Callable[[LogShape], bool]      # is the channel in a log of this shape
    pack: Callable[..., Iterator[Message]]   # the writer's packer
    # the reader's decoder, from the schema text in the file and whether to keep bulky data
    # (the raw frames); None: counted only
    decoder: Callable[[bytes, bool], Decoder] | None
    absent: dict[str, Any]                   # LogData fields when the file has no such channel


def _always(_shape: LogShape) -> bool:
    return True


def _cycle_decoder(schema: bytes) -> Decoder:
    expect_schema(schema, cycle_msgdef())
    return _FixedDecoder("records", CYCLE_DTYPE)


def _frames_decoder(schema: bytes, bulk: bool) -> Decoder:
    expect_schema(schema, FRAMES_MSGDEF)
    return _FramesDecoder(bulk)


CYCLE = LogChannel(
    "/cycle", CYCLE_SCHEMA_NAME, "ros2msg", "cdr", lambda _s: cycle_msgdef(), _always, pack_cycles,
    lambda schema, _bulk: _cycle_decoder(schema), {"records": np.zeros(0, CYCLE_DTYPE)})
FRAMES = LogChannel(
    "/can/frames", "sr800_hil/msg/CanFrames", "ros2msg", "cdr", lambda _s: FRAMES_MSGDEF, _always,
    pack_frames, lambda schema, bulk: _frames_decoder(schema, bulk),
    {"frames": np.zeros(0, FRAME_DTYPE), "frame_count": 0})
EVENTS = LogChannel(
    "/events", "foxglove.Log", "jsonschema", "json", lambda _s: json.dumps(LOG_JSONSCHEMA), _always,
    pack_events, lambda _schema, _bulk: _EventsDecoder(), {"events": []})
WEIGHTS = LogChannel(
    "/weights", "sr800_hil/msg/Weights", "ros2msg", "cdr", lambda s: weights_msgdef(s.n_weights),
    lambda s: s.n_weights > 0, pack_weights,
    lambda schema, _bulk: _FixedDecoder("weights", weights_dtype(weights_count(schema))), {"weights": None})
JOINT_STATES = LogChannel(
    "/joint_states", "foxglove.JointStates", "jsonschema", "json", lambda _s: json.dumps(JOINTS_JSONSCHEMA),
    lambda s: s.joint_states, pack_joint_states, None, {})

# The arm in 3D (hil.log.scene): written by hil.log.arm3d, counted by the reader.
ROBOT = LogChannel(
    scene.ROBOT_TOPIC, "foxglove.SceneUpdate", "jsonschema", "json",
    lambda _s: json.dumps(scene.SCENE_JSONSCHEMA), _always, scene.pack_robot, None, {})
TRANSFORMS = LogChannel(
    scene.TRANSFORMS_TOPIC, "foxglove.FrameTransforms", "jsonschema", "json",
    lambda _s: json.dumps(scene.TRANSFORMS_JSONSCHEMA), _always, scene.pack_transforms, None, {})
PATHS = LogChannel(
    scene.PATHS_TOPIC, "foxglove.SceneUpdate", "jsonschema", "json",
    lambda _s: json.dumps(scene.SCENE_JSONSCHEMA), _always, scene.PathTracer.pack, None, {})

CHANNELS: tuple[LogChannel, ...] = (CYCLE, FRAMES, EVENTS, WEIGHTS, JOINT_STATES, ROBOT, TRANSFORMS, PATHS)
BY_TOPIC = {c.topic: c for c in CHANNELS}


# --- the metadata the offline tools rely on ---------------------------------------------


def _allowed(key: str) -> Callable[[Any], bool]:
    """The schema's own check of `key`: a stored number the readers size arrays by must be one
    a run could have had (configs.valid)."""
    return lambda v: configs.valid(key, v)


def _text(v: Any) -> bool:
    return isinstance(v, str)


def _count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _counts(v: Any) -> bool:
    return isinstance(v, dict) and all(_count(x) for x in v.values())


# Dotted keys of the run's config (in the METADATA_NAME record) and of the writer's summary
# (SUMMARY_NAME) that the offline tools read, and the test each value must pass. A log from
# another program may have them of another type; the reader drops those (and says so).
CONFIG_RULES: dict[str, Callable[[Any], bool]] = {
    "loop.period_s": _allowed("loop.period_s"), "loop.pacing": _text,
    "trajectory.period_s": _allowed("trajectory.period_s"),
    "trajectory.kind": _text, "controller.kind": _text, "log.compression": _text,
}
SUMMARY_RULES: dict[str, Callable[[Any], bool]] = {
    "exit_reason": _text, "dropped_records": _count, "dropped_frames": _count, "dropped_events": _count,
    "glitches": _count, "frames_ignored": _counts,
    "records": _count, "frames": _count, "events": _count, "weights": _count, "joint_states": _count,
    "live_clients": _count, "live_sent": _count, "live_dropped": _count,
}
