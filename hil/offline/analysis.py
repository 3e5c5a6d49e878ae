"""Run metrics from a whole log: pure numpy over channel arrays, no I/O.

Conventions (documented in docs/logs.md):
- Tracking cycles are those with neither the approach flag (the smooth blend onto the
  trajectory is not tracking) nor the safe-stop ramp flag, and with a fresh sample of both
  joints: where a frame was lost or rejected the logged q is the last accepted one, and its
  distance to the current reference is no measurement of anything. Error metrics (RMS and
  max of the joint and Cartesian errors, laps) use tracking cycles only; torque and timing
  metrics use every cycle, since the actuators and the deadline do not care which phase it
  was; the share of cycles with the torque at the clamp counts every control cycle (all but
  the stop ramp): the clamp matters in the approach too.
- Laps start at the first tracking cycle and last trajectory.period_s; only full laps count.
  The last-lap metric is the last full lap, or all tracking cycles (flagged) when the run
  is shorter than one lap.
- A metric over no samples is null, never 0 (0 would read as a perfect run): the RMS and
  max errors, IAE / ISE, the torque metrics and the clamp share. (Timing percentiles of no
  samples stay 0: lockstep has no jitter by definition.)
- Integral metrics are rectangle sums over the cycles they use, each cycle weighing T0:
  IAE = Σ|e|·T0, ISE = Σe²·T0 over tracking cycles; control energy = Στ²·T0 and torque
  total variation = Σ|τ(k) − τ(k−1)| / ((n − 1)·T0), N·m/s, over control cycles, τ the
  torque sent (tau_cmd).
- Cycle jitter is |cycle_us − T0| (SYNC-to-SYNC interval against the period) under realtime
  pacing; lockstep has no deadline, so there it is zero by definition.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hil.log.record import FLAG_APPROACH, FLAG_STOPPING
from numeric.samples import FRESH, SAMPLE_KINDS


def percentiles(x: np.ndarray) -> dict[str, float]:
    """{p50, p99, p999, max} of a sample; zeros for an empty one."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return {"p50": 0.0, "p99": 0.0, "p999": 0.0, "max": 0.0}
    p50, p99, p999 = np.percentile(x, [50.0, 99.0, 99.9])
    return {"p50": float(p50), "p99": float(p99), "p999": float(p999), "max": float(x.max())}


def tracking_mask(records: np.ndarray) -> np.ndarray:
    measured = (records["missed"][:, 0] == 0) & (records["missed"][:, 1] == 0)
    return measured & ((records["flags"] & (FLAG_APPROACH | FLAG_STOPPING)) == 0)


def cartesian_error(records: np.ndarray) -> np.ndarray:
    """Euclidean tool-position error per cycle, m."""
    d = records["xy"] - records["xy_ref"]
    return np.hypot(d[:, 0], d[:, 1])


def rms(x: np.ndarray, axis: int = 0) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.shape[axis] == 0:
        return np.zeros(x.shape[:axis] + x.shape[axis + 1:])
    return np.sqrt(np.mean(np.square(x), axis=axis))


def lap_bounds(t: np.ndarray, lap_s: float, period_s: float) -> list[tuple[int, int]]:
    """Index ranges [start, end) of the full laps of a tracking time series `t` (sorted)."""
    if t.size == 0 or lap_s <= 0:
        return []
    t0 = t[0]
    n_full = int(np.floor((t[-1] - t0 + period_s) / lap_s + 1e-9))
    edges = t0 + lap_s * np.arange(n_full + 1)
    idx = np.searchsorted(t, edges - period_s / 2)
    return [(int(idx[i]), int(idx[i + 1])) for i in range(n_full)]


def _list(x: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(x).ravel()]


def torque_at_clamp_share(tau: np.ndarray, clamp_nm: Sequence[float],
                          unit_nm: Sequence[float]) -> list[float] | None:
    """Per joint, the share of rows of `tau` (N·m as sent) at the clamp; None without rows.

    What is sent is a whole number of drive units, so "at the clamp" is within half a unit.
    """
    if len(tau) == 0:
        return None
    at = np.abs(tau) >= np.asarray(clamp_nm, dtype=np.float64) - 0.5 * np.asarray(unit_nm, dtype=np.float64)
    return _list(at.mean(axis=0))


def integral_errors(e: np.ndarray, ce: np.ndarray, period_s: float) -> dict[str, Any]:
    """IAE and ISE of the joint errors `e` (n, 2) and the Cartesian error `ce` (n,), null without rows."""
    if len(ce) == 0:
        return {"iae_joint_error_rad_s": None, "ise_joint_error_rad2_s": None,
                "iae_cartesian_error_m_s": None, "ise_cartesian_error_m2_s": None}
    return {
        "iae_joint_error_rad_s": _list(np.abs(e).sum(axis=0) * period_s),
        "ise_joint_error_rad2_s": _list(np.square(e).sum(axis=0) * period_s),
        "iae_cartesian_error_m_s": float(ce.sum() * period_s),
        "ise_cartesian_error_m2_s": float(np.square(ce).sum() * period_s),
    }


def torque_effort(tau: np.ndarray, period_s: float) -> dict[str, Any]:
    """Per joint, control energy Στ²·T0 (N²·m²·s) and torque total variation (N·m/s) of the
    torques sent in consecutive control cycles `tau` (n, 2); null where there are too few."""
    tau = np.asarray(tau, dtype=np.float64)
    with np.errstate(over="ignore"):   # a damaged log's absurd torque: inf, not a warning
        energy = _list(np.square(tau).sum(axis=0) * period_s) if len(tau) else None
    steps = np.abs(np.diff(tau, axis=0)).sum(axis=0)
    tv = _list(steps / ((len(tau) - 1) * period_s)) if len(tau) > 1 else None
    return {"control_energy_nm2_s": energy, "torque_total_variation_nm_per_s": tv}


def summarize(records: np.ndarray, period_s: float, lap_s: float, pacing: str,
              clamp: tuple[Sequence[float], Sequence[float]] | None = None) -> dict[str, Any]:
    """The numeric part of `hil inspect`: errors, laps, torques, timing, bus, faults.

    `clamp` is (clamp_nm, unit_nm) per joint, for `torque_at_clamp_share` (null without it).
    """
    n = len(records)
    track = tracking_mask(records)
    control = (records["flags"] & FLAG_STOPPING) == 0
    at_clamp = None if clamp is None else torque_at_clamp_share(records["tau_cmd"][control], *clamp)
    e = records["e"][track]  # field by field: copying whole records of a 1-hour run costs 1 GB
    d = records["xy"][track] - records["xy_ref"][track]
    ce = np.hypot(d[:, 0], d[:, 1])
    laps = lap_bounds(records["t"][track], lap_s, period_s)
    per_lap = [float(rms(ce[a:b])) for a, b in laps]
    if laps:
        a, b = laps[-1]
        last_lap, last_lap_partial = float(rms(ce[a:b])), False
    else:
        last_lap, last_lap_partial = (float(rms(ce)) if ce.size else None), True
    cyc = records["cycle_us"]
    cyc = cyc[cyc > 0]
    jitter = np.abs(cyc - period_s * 1e6) if pacing == "realtime" else np.zeros(0)
    k = records["k"]
    # Frames missed while controlling; the stop ramp after a dead bus would only repeat them.
    missed = records["missed"][(records["flags"] & FLAG_STOPPING) == 0] > 0
    out: dict[str, Any] = {
        "cycles": int(np.count_nonzero((records["flags"] & FLAG_STOPPING) == 0)),
        "stop_cycles": int(np.count_nonzero(records["flags"] & FLAG_STOPPING)),
        "tracking_cycles": int(track.sum()),
        "missing_records": int(k[-1] - k[0] + 1 - n) if n else 0,
        "rms_joint_error_rad": _list(rms(e)) if len(e) else None,
        "max_joint_error_rad": _list(np.abs(e).max(axis=0)) if len(e) else None,
        "rms_cartesian_error_m": float(rms(ce)) if ce.size else None,
        "max_cartesian_error_m": float(ce.max()) if ce.size else None,
        "rms_cartesian_error_last_lap_m": last_lap,
        "last_lap_partial": last_lap_partial,
        **integral_errors(e, ce, period_s),
        "laps": len(laps),
        "per_lap_rms_cartesian_error_m": per_lap,
        "max_abs_torque_nm": _list(np.abs(records["tau_cmd"]).max(axis=0)) if n else None,
        "torque_at_clamp_share": at_clamp,
        **torque_effort(records["tau_cmd"][control], period_s),
        "compute_us": percentiles(records["compute_us"]),
        "cycle_jitter_us": percentiles(jitter),
        "wake_jitter_us": percentiles(records["wake_jitter_us"] if pacing == "realtime" else np.zeros(0)),
        "latency_us": percentiles(records["latency_us"]),
        "bus_load": {
            "mean": float(records["bus_load"].mean()) if n else 0.0,
            "max": float(records["bus_load"].max()) if n else 0.0,
        },
        "overruns": int(records["overruns"].sum(dtype=np.int64)),
        "missed_frames": int(missed.sum()),
        "missed_frames_per_node": [int(v) for v in missed.sum(axis=0)] if n else [0, 0],
        "stale_samples": stale_samples(records[(records["flags"] & FLAG_STOPPING) == 0]),
    }
    return out


def stale_samples(records: np.ndarray) -> dict[str, list[int]]:
    """Per kind (missing, late, rejected), how many cycles each joint had no fresh sample."""
    kinds = np.stack([records["samples"] & 3, records["samples"] >> 2], axis=1)
    return {name: [int(v) for v in np.count_nonzero(kinds == code, axis=0)]
            for code, name in enumerate(SAMPLE_KINDS) if code != FRESH}


def quadratic_error(records: np.ndarray) -> np.ndarray:
    """‖e‖² per cycle (joint space, rad²): the paper's "quadratic error" figure."""
    return np.sum(np.square(records["e"]), axis=1)
