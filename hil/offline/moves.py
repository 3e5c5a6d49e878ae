"""pick_place's metrics from a log: per move and over moves, pure numpy, no I/O.

The moves are timed by the same schedule the reference and the plant use
(numeric/pick_place.py), built from the config the log stored. Per move, in trajectory time
(docs/logs.md, "pick_place metrics"):
- settle_time_s: from the planned arrival until the tool stays within
  trajectory.pick_place.settle_tolerance_m of the target for the rest of the dwell; 0 if it
  never leaves it after arriving, null if it is still outside at the dwell's last cycle;
- overshoot_m: the largest excursion past the target along the move's direction, over the
  move and its dwell (0 when the tool never passes it);
- end_of_dwell_error_m: the distance to the target at the dwell's last cycle;
- peak_error_m: the largest tracking error |xy − xy_ref| while moving.
Only moves whose move and dwell lie within the tracking cycles count (not in the approach,
not in the stop ramp; a lost frame inside one leaves out just that cycle). Aggregates are the
max and median over them and the max over the last lap's two moves, null without moves;
settling aggregates cover the moves that settled (`moves_unsettled` counts the others).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hil.offline.analysis import tracking_mask
from numeric.pick_place import Move, Schedule

PER_MOVE = ("settle_time_s", "overshoot_m", "end_of_dwell_error_m", "peak_error_m")
KEYS = ("moves", "moves_unsettled", *(f"move_{name}" for name in PER_MOVE))


def not_applicable() -> dict[str, Any]:
    """The keys of a log whose path is not pick_place: every one null."""
    return dict.fromkeys(KEYS)


def one_move(mv: Move, t: np.ndarray, xy: np.ndarray, xy_ref: np.ndarray, tolerance_m: float,
             half: float) -> dict[str, Any] | None:
    """The metrics of move `mv` from tracking cycles (t, xy, xy_ref), None unless the move and
    its dwell lie within them (cycles are at most `half` a period off the move's times)."""
    if not (mv.start_s >= t[0] - half and mv.dwell_end_s <= t[-1] + 3.0 * half):
        return None
    a, b, c = np.searchsorted(t, [mv.start_s - half, mv.end_s - half, mv.dwell_end_s - half])
    if b == a or c == b:
        return None
    target, origin = np.asarray(mv.target), np.asarray(mv.origin)
    direction = (target - origin) / np.linalg.norm(target - origin)
    past = (xy[a:c] - target) @ direction
    dist = np.hypot(*(xy[b:c] - target).T)
    outside = np.flatnonzero(dist > tolerance_m)
    if outside.size == 0:
        settle: float | None = 0.0
    elif outside[-1] == c - b - 1:
        settle = None
    else:
        settle = float(t[b + outside[-1] + 1] - mv.end_s)
    move_error = np.hypot(*(xy[a:b] - xy_ref[a:b]).T)
    return {"index": mv.index, "lap": mv.index // 2, "to": "place" if mv.to_place else "pick",
            "start_s": mv.start_s, "end_s": mv.end_s, "settle_time_s": settle,
            "overshoot_m": float(max(past.max(), 0.0)), "end_of_dwell_error_m": float(dist[-1]),
            "peak_error_m": float(move_error.max())}


def move_metrics(records: np.ndarray, schedule: Schedule, tolerance_m: float,
                 period_s: float) -> dict[str, Any]:
    """Every complete move's metrics and their aggregates (the module's docstring)."""
    track = tracking_mask(records)
    t, xy, xy_ref = records["t"][track], records["xy"][track], records["xy_ref"][track]
    moves = []
    if t.size and np.isfinite(t[[0, -1]]).all():
        # every move that can end within the run (and no more than there are cycles: a bound on
        # a damaged log's times)
        for m in range(min(2 * int(max(t[-1], 0.0) // schedule.period_s) + 2, t.size)):
            found = one_move(schedule.move(m), t, xy, xy_ref, tolerance_m, 0.5 * period_s)
            if found is not None:
                moves.append(found)
    laps = [mv["lap"] for mv in moves]
    full = [lap for lap in set(laps) if laps.count(lap) == 2]
    last = [mv for mv in moves if full and mv["lap"] == max(full)]
    out: dict[str, Any] = {"moves": moves,
                           "moves_unsettled": sum(mv["settle_time_s"] is None for mv in moves)}
    for name in PER_MOVE:
        out[f"move_{name}"] = {"max": _max(moves, name), "median": _median(moves, name),
                               "last_lap_max": _max(last, name)}
    return out


def _values(moves: list[dict[str, Any]], name: str) -> list[float]:
    return [mv[name] for mv in moves if mv[name] is not None]


def _max(moves: list[dict[str, Any]], name: str) -> float | None:
    v = _values(moves, name)
    return max(v) if v else None


def _median(moves: list[dict[str, Any]], name: str) -> float | None:
    v = _values(moves, name)
    return float(np.median(v)) if v else None
