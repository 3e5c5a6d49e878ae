"""The fixed layout of one cycle's log record.

One numpy structured dtype, ordered by descending field size so that its bytes are also a
valid CDR body (every field naturally aligned after the 4-byte CDR header). The loop fills a
preallocated record in place; the logger copies its bytes into the shared-memory ring; the
MCAP channel carries the same bytes behind the CDR header; offline tools read a whole
channel back with one `np.frombuffer`.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from controller.base import N_INTERNALS  # the record holds Controller.internals as they are

# (name, numpy type, count). Order: 8-byte fields, then 4-byte, then 2-byte, then 1-byte.
FIELDS: list[tuple[str, str, int]] = [
    ("t", "f8", 1),               # robot time of this cycle's SYNC, s (k * T0)
    ("q", "f8", 2),               # measured joint angles, rad
    ("q_ref", "f8", 2),           # reference joint angles, rad
    ("e", "f8", 2),               # q - q_ref, rad
    ("s", "f8", 2),               # sliding surface S(k) (PID: its own equivalent)
    ("tau_ctrl", "f8", 2),        # controller output before the safety clamp, N·m
    ("tau_cmd", "f8", 2),         # torque sent in the RPDO, N·m
    ("tau_act", "f8", 2),         # torque actual reported by the drive (TPDO1), N·m
    ("xy", "f8", 2),              # measured tool position (forward kinematics), m
    ("xy_ref", "f8", 2),          # Cartesian reference, m
    ("internals", "f8", N_INTERNALS),  # controller internals (F̂, Ĝ, δ̂ for DTSMNAC)
    ("k", "i8", 1),               # cycle index
    ("mono_ns", "i8", 1),         # monotonic clock at SYNC send, ns
    ("wake_jitter_us", "f4", 1),  # realtime: wake-up minus deadline; lockstep: 0
    ("compute_us", "f4", 1),      # decode + safety + controller + encode
    ("latency_us", "f4", 1),      # SYNC sent -> torque frames sent
    ("cycle_us", "f4", 1),        # previous SYNC to this SYNC (0 in the first cycle)
    ("bus_load", "f4", 1),        # share of the period the cycle's frames occupy on the wire
    ("missed", "u2", 2),          # consecutive cycles without this node's encoder frame (saturates)
    ("statusword", "u2", 2),      # CiA 402 statusword per drive
    ("overruns", "u2", 1),        # periods skipped after this cycle (realtime; saturates)
    ("flags", "u1", 1),           # bit0 approach phase, bit1 safe-stop ramp, bit2 torque-off
    ("samples", "u1", 1),         # this cycle's sample per joint (bits 0-1 joint 1, 2-3 joint 2):
                                  # 0 fresh, 1 missing, 2 late, 3 rejected (controller.base)
]

FLAG_APPROACH = 1
FLAG_STOPPING = 2
FLAG_TORQUE_OFF = 4


def _dtype() -> np.dtype:
    spec = [(name, typ, (n,)) if n > 1 else (name, typ) for name, typ, n in FIELDS]
    return np.dtype(spec)


CYCLE_DTYPE = _dtype()
RECORD_SIZE = CYCLE_DTYPE.itemsize
U16_MAX = 0xFFFF  # a u2 field's largest value: the overrun count saturates here, never a crash

_STRUCT_CODES = {"f8": "d", "f4": "f", "i8": "q", "u2": "H", "u1": "B"}
# The same layout as a struct: the loop fills its preallocated record with one pack_into of
# plain floats and ints, far cheaper per cycle than assigning numpy fields one by one.
RECORD_STRUCT = struct.Struct("<" + "".join(_STRUCT_CODES[t] * n for _, t, n in FIELDS))
assert RECORD_STRUCT.size == RECORD_SIZE

_ROS_TYPES = {"f8": "float64", "f4": "float32", "i8": "int64", "u2": "uint16", "u1": "uint8"}
CYCLE_SCHEMA_NAME = "sr800_hil/msg/Cycle"


def cycle_msgdef() -> str:
    """The ros2msg text of the record, field for field."""
    lines = []
    for name, typ, n in FIELDS:
        ros = _ROS_TYPES[typ]
        lines.append(f"{ros}[{n}] {name}" if n > 1 else f"{ros} {name}")
    return "\n".join(lines) + "\n"


def new_record() -> np.ndarray:
    """A zeroed record of shape () for the loop to fill in place."""
    return np.zeros((), dtype=CYCLE_DTYPE)


EVENT_CONTROL_START = "control_start"


def control_start_detail(q0: np.ndarray) -> str:
    """The event detail replay reads back: the pose the controller was reset at (exact floats)."""
    return json.dumps({"q0_rad": [float(q0[0]), float(q0[1])]})
