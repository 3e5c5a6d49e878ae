"""The arm in 3D in every log: the writer's part (hil.log.scene builds the messages).

Per drain the writer hands over the records it wrote; this writes the robot model once (at
robot time 0), FrameTransforms every `log.transforms_every` cycles and, every
`log.paths_every` cycles, a segment of the reference and measured tool paths made of those
same decimated points. It returns its bytes so the writer's count of the open chunk stays
an upper bound (hil.log.writer closes its chunks by that count)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from configs import Config
from hil.log import channels as ch
from hil.log.scene import ArmGeometry, PathTracer

# Bytes, from above: a FrameTransforms message, a path segment beside its points, a point of
# both lines (each JSON payload plus its MCAP record header).
TRANSFORMS_BOUND, SEGMENT_BOUND, POINT_BOUND = 1024, 2048, 160


def job(config: Config) -> dict[str, Any]:
    """What the writer process needs for the 3D channels, and the run's time origin."""
    return {"l1": config.robot.l1_m, "l2": config.robot.l2_m,
            "transforms_every": config.log.transforms_every, "paths_every": config.log.paths_every,
            "time_origin_ns": time.time_ns() if config.log.time_origin == "wall" else 0}


class ArmLog:
    """The 3D channels of one log (/robot, /tf, /paths)."""

    def __init__(self, out: Any, spec: dict[str, Any]):
        self.out, self.origin = out, spec["time_origin_ns"]
        self.geometry = ArmGeometry(spec["l1"], spec["l2"])
        self.tf_every, self.paths_every = spec["transforms_every"], spec["paths_every"]
        self.tracer = PathTracer()
        self.pending: list[np.ndarray] = []
        out.write(ch.ROBOT, 0, self.geometry, self.origin)

    def write(self, recs: np.ndarray) -> int:
        """The 3D messages of these records; returns their bytes (from above)."""
        sel = recs[recs["k"] % self.tf_every == 0]
        n = 0
        if len(sel):
            self.out.write(ch.TRANSFORMS, sel, self.geometry, self.origin)
            self.pending.append(sel)
            n = len(sel) * TRANSFORMS_BOUND
        if np.any(recs["k"] % self.paths_every == 0):
            n += self.finish()
        return n

    def finish(self) -> int:
        """The last path segment (what is pending); returns its bytes."""
        if not self.pending:
            return 0
        recs, self.pending = np.concatenate(self.pending), []
        self.out.write(ch.PATHS, self.tracer, recs, self.origin)
        return SEGMENT_BOUND + (len(recs) + 1) * POINT_BOUND
