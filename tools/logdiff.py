"""Are two bridge logs the same run? Compares every cycle record field (wall-clock stamps
and timing columns excepted) and every raw CAN frame (id, length, direction, payload).

The check behind "bit-identical before and after" for lockstep runs:
    python -m tools.logdiff A.mcap B.mcap      # exit 0 when identical, 1 when not
"""

from __future__ import annotations

import sys

import numpy as np

from hil.log.mcapio import read_log

# Record fields a lockstep run determines (the rest are wall-clock stamps and timings).
RUN_FIELDS = ("t", "q", "q_ref", "e", "s", "tau_ctrl", "tau_cmd", "tau_act", "xy", "xy_ref",
              "internals", "k", "missed", "statusword", "flags", "samples")
FRAME_FIELDS = ("can_id", "dlc", "direction", "data")


def differences(path_a: str, path_b: str) -> list[str]:
    """What differs between the two logs' runs; empty when they are the same run."""
    a, b = read_log(path_a), read_log(path_b)
    out = []
    if len(a.records) != len(b.records):
        out.append(f"records: {len(a.records)} vs {len(b.records)}")
    else:
        out += [f"record field {f}" for f in RUN_FIELDS if not np.array_equal(a.records[f], b.records[f])]
    if len(a.frames) != len(b.frames):
        out.append(f"frames: {len(a.frames)} vs {len(b.frames)}")
    else:
        out += [f"frame field {f}" for f in FRAME_FIELDS if not np.array_equal(a.frames[f], b.frames[f])]
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m tools.logdiff A.mcap B.mcap", file=sys.stderr)
        return 2
    diff = differences(*argv)
    print("identical" if not diff else "DIFFERENT: " + ", ".join(diff))
    return 1 if diff else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
