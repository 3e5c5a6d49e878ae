"""The arm in 3D: Foxglove FrameTransforms, the SR-800's links as scene primitives, the tool paths.

Why scene primitives and not a URDF: Foxglove draws `foxglove.SceneUpdate` entities with no
file to load, and an entity locked to a frame follows that frame's transforms. The links are
boxes as long as the config's link lengths (`robot.l1_m`, `robot.l2_m`), in the frames
base → link1 → link2 → tool that `foxglove.FrameTransforms` moves with the measured joint
angles q, so the tool frame sits where the record's `xy` (forward kinematics of q) says.

Every message's `timestamp` is its log time: the run's time origin (docs/logs.md, "Time")
plus robot time, so the 3D panel finds each transform at the time it is drawn.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

Message = tuple[int, bytes, int, int]  # as hil.log.channels.Message: log_time, data, publish_time, sequence

FRAMES = ("base", "link1", "link2", "tool")
ROBOT_TOPIC, TRANSFORMS_TOPIC, PATHS_TOPIC = "/robot", "/tf", "/paths"

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}

TRANSFORMS_JSONSCHEMA = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {"transforms": {"type": "array", "items": {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT}}}},
}

_SHAPE = {"type": "object", "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR}}
_CYLINDER = {"type": "object", "properties": {**_SHAPE["properties"], "bottom_scale": {"type": "number"},
                                              "top_scale": {"type": "number"}}}
_LINE = {"type": "object", "properties": {
    "type": {"type": "integer"}, "pose": _POSE, "thickness": {"type": "number"},
    "scale_invariant": {"type": "boolean"}, "points": {"type": "array", "items": _VEC3}, "color": _COLOR,
    "colors": {"type": "array", "items": _COLOR}, "indices": {"type": "array", "items": {"type": "integer"}}}}
# The primitive lists an entity carries; the ones this log never uses are empty arrays.
_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
SCENE_JSONSCHEMA = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": {"type": "array", "items": {"type": "object"}},
        "entities": {"type": "array", "items": {
            "title": "foxglove.SceneEntity", "type": "object",
            "properties": {
                "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                "lifetime": _TIME, "frame_locked": {"type": "boolean"},
                "metadata": {"type": "array", "items": {"type": "object"}},
                "cubes": {"type": "array", "items": _SHAPE},
                "spheres": {"type": "array", "items": _SHAPE},
                "cylinders": {"type": "array", "items": _CYLINDER},
                "lines": {"type": "array", "items": _LINE},
                **{k: {"type": "array", "items": {"type": "object"}}
                   for k in ("arrows", "triangles", "texts", "models")},
            }}},
    },
}

_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_LINK_COLOR = {"r": 0.85, "g": 0.55, "b": 0.15, "a": 1.0}
_JOINT_COLOR = {"r": 0.25, "g": 0.25, "b": 0.3, "a": 1.0}
REFERENCE_COLOR = {"r": 0.2, "g": 0.45, "b": 0.95, "a": 1.0}
ACTUAL_COLOR = {"r": 0.95, "g": 0.3, "b": 0.2, "a": 1.0}


@dataclass(frozen=True)
class ArmGeometry:
    """What the 3D view needs of the config: the link lengths (m)."""

    l1: float
    l2: float


def stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _robot_ns(t: float) -> int:
    return max(0, round(t * 1e9))


def _z_rotation(angle: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(angle / 2), "w": math.cos(angle / 2)}


def _vec(x: float, y: float = 0.0, z: float = 0.0) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def _transform(ts: dict, parent: str, child: str, x: float, angle: float) -> dict[str, Any]:
    return {"timestamp": ts, "parent_frame_id": parent, "child_frame_id": child,
            "translation": _vec(x), "rotation": _z_rotation(angle) if angle else _IDENTITY}


def transforms_message(t_ns: int, q1: float, q2: float, geometry: ArmGeometry) -> bytes:
    """base → link1 (turns by q1) → link2 (l1 along link1's x, turns by q2) → tool (l2 along x)."""
    ts = stamp(t_ns)
    return json.dumps({"transforms": [
        _transform(ts, "base", "link1", 0.0, q1),
        _transform(ts, "link1", "link2", geometry.l1, q2),
        _transform(ts, "link2", "tool", geometry.l2, 0.0),
    ]}).encode()


def pack_transforms(recs: np.ndarray, geometry: ArmGeometry, origin_ns: int) -> Iterator[Message]:
    """One FrameTransforms per record, from its measured q; log time robot time (the writer adds
    the origin), the stamp inside the log time itself."""
    for t, (q1, q2) in zip(recs["t"].tolist(), recs["q"].tolist(), strict=True):
        t_ns = _robot_ns(t)
        yield t_ns, transforms_message(origin_ns + t_ns, q1, q2, geometry), t_ns, 0


def _entity(ts: dict, frame: str, ident: str, **primitives: list) -> dict[str, Any]:
    entity: dict[str, Any] = {"timestamp": ts, "frame_id": frame, "id": ident, "lifetime": stamp(0),
                              "frame_locked": True, "metadata": []}
    for kind in _PRIMITIVES:
        entity[kind] = primitives.get(kind, [])
    return entity


def _box(x: float, length: float, width: float, height: float, color: dict) -> dict[str, Any]:
    return {"pose": {"position": _vec(x), "orientation": _IDENTITY}, "size": _vec(length, width, height),
            "color": color}


def _column(radius: float, height: float, z: float = 0.0) -> dict[str, Any]:
    return {"pose": {"position": _vec(0.0, 0.0, z), "orientation": _IDENTITY},
            "size": _vec(2 * radius, 2 * radius, height), "bottom_scale": 1.0, "top_scale": 1.0,
            "color": _JOINT_COLOR}


def robot_message(t_ns: int, geometry: ArmGeometry) -> bytes:
    """The SR-800 as primitives, each entity locked to its frame (lifetime 0: for good)."""
    ts = stamp(t_ns)
    l1, l2 = geometry.l1, geometry.l2
    return json.dumps({"deletions": [], "entities": [
        _entity(ts, "base", "base", cylinders=[_column(0.09, 0.4, -0.2)]),
        _entity(ts, "link1", "link1", cubes=[_box(l1 / 2, l1, 0.12, 0.08, _LINK_COLOR)],
                cylinders=[_column(0.07, 0.1)]),
        _entity(ts, "link2", "link2", cubes=[_box(l2 / 2, l2, 0.09, 0.06, _LINK_COLOR)],
                cylinders=[_column(0.055, 0.09)]),
        _entity(ts, "tool", "tool", cylinders=[_column(0.015, 0.25, -0.1)]),
    ]}).encode()


def pack_robot(t_ns: int, geometry: ArmGeometry, origin_ns: int) -> Iterator[Message]:
    yield t_ns, robot_message(origin_ns + t_ns, geometry), t_ns, 0


def _line(points: np.ndarray, color: dict) -> dict[str, Any]:
    return {"type": 0, "pose": {"position": _vec(0.0), "orientation": _IDENTITY}, "thickness": 3.0,
            "scale_invariant": True, "points": [_vec(x, y) for x, y in points.tolist()], "color": color,
            "colors": [], "indices": []}


def paths_message(t_ns: int, segment: int, xy_ref: np.ndarray, xy: np.ndarray) -> bytes:
    """One segment of the reference and the measured tool paths (LINE_STRIP in the base frame).
    Segments have their own ids and live for good, so the scene keeps the whole path."""
    ts = stamp(t_ns)
    return json.dumps({"deletions": [], "entities": [
        _entity(ts, "base", f"reference/{segment}", lines=[_line(xy_ref, REFERENCE_COLOR)]),
        _entity(ts, "base", f"actual/{segment}", lines=[_line(xy, ACTUAL_COLOR)]),
    ]}).encode()


class PathTracer:
    """Cuts the tool paths into segments: the points of the records it is given (each segment
    starting at the previous one's last point, so the strips join)."""

    def __init__(self) -> None:
        self.segment = 0
        self._last: tuple[list[float], list[float]] | None = None

    def pack(self, recs: np.ndarray, origin_ns: int) -> Iterator[Message]:
        if not len(recs):
            return
        xy_ref, xy = recs["xy_ref"], recs["xy"]
        if self._last is not None:
            xy_ref = np.vstack([self._last[0], xy_ref])
            xy = np.vstack([self._last[1], xy])
        self._last = (xy_ref[-1].tolist(), xy[-1].tolist())
        t_ns = _robot_ns(float(recs["t"][-1]))
        self.segment += 1
        yield t_ns, paths_message(origin_ns + t_ns, self.segment, xy_ref, xy), t_ns, 0
