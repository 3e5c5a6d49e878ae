"""`hil replay`: re-run the logged controller and config on the logged encoder inputs.

The controller is rebuilt from the config in the log's metadata, reset at the logged start
pose, and fed each record's measured q, the reference recomputed from the config, and the
torque actually sent the cycle before. In lockstep its torques must be bit-identical to the
logged ones; any difference means the controller is not deterministic (or the code changed).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import configs
from configs import ConfigError
from controller.base import Samples
from controller.factory import make_controller
from controller.trajectory import JointReference
from hil.log.mcapio import LogError, read_log
from hil.log.record import EVENT_CONTROL_START, FLAG_STOPPING


def _start_pose(path: Path, start: dict) -> np.ndarray:
    """The logged start pose: the control-start event's q0_rad (one LogError line if it has none)."""
    try:
        q0 = np.array(json.loads(start["detail"])["q0_rad"], dtype=float).reshape(2)
        if not np.isfinite(q0).all():
            raise ValueError(f"q0_rad = {q0.tolist()}")
        return q0
    except (ValueError, TypeError, KeyError) as err:
        raise LogError(f"{path}: the {EVENT_CONTROL_START} event has no usable q0_rad ({err})") from None


def replay_log(path: Path) -> dict:
    log = read_log(path)
    stored = log.metadata.get("config")
    if not isinstance(stored, dict):
        raise LogError(f"{path}: no config in the log's metadata, cannot replay")
    try:
        config = configs.from_mapping(stored)
    except ConfigError as err:
        raise LogError(f"{path}: the log's config does not load here ({err}), cannot replay") from None
    start = next((e for e in log.events if e["kind"] == EVENT_CONTROL_START), None)
    if start is None:
        raise LogError(f"{path}: no {EVENT_CONTROL_START} event, cannot replay")
    q0 = _start_pose(path, start)
    rec = log.records[(log.records["flags"] & FLAG_STOPPING) == 0]  # control cycles only
    # A file without CRCs can carry damaged records: a robot time no run could have had (runs
    # last at most loop.duration_s <= 1e6 s, configs/schema.py) drives the reference to inf.
    bad = np.count_nonzero(~((rec["t"] >= 0.0) & (rec["t"] <= 2e6)))
    if bad:
        raise LogError(f"{path}: {bad} records have no finite robot time within a run's [0, 2e6] s, "
                       "cannot replay")
    controller = make_controller(config)
    reference = JointReference.of(config)
    controller.reset(q0.copy())
    reference.start(q0.copy())
    q = np.zeros(2)
    refs = np.zeros((3, 2))   # q_ref, q_ref_next, xy_ref: the rows the reference fills
    q_ref, q_ref_next, _ = refs
    tau_last = np.zeros(2)
    samples = Samples()
    n = len(rec)
    tau = np.zeros((n, 2))
    ref_diff = 0.0
    period = config.loop.period_s
    for i in range(n):
        q[:] = rec["q"][i]
        samples.age[:] = rec["missed"][i]   # cycles since each q was measured
        samples.kind[:] = (rec["samples"][i] & 3, rec["samples"][i] >> 2)
        index = round(float(rec["t"][i]) / period)
        reference.fill(index, refs)
        ref_diff = max(ref_diff, float(np.max(np.abs(q_ref - rec["q_ref"][i]))))
        tau[i] = controller.step(q, q_ref, q_ref_next, tau_last, samples)
        tau_last[:] = rec["tau_cmd"][i]
    logged = rec["tau_ctrl"]
    diff = float(np.max(np.abs(tau - logged))) if n else 0.0
    return {
        "log": str(path),
        "cycles": n,
        "controller": config.controller.kind,
        "pacing": config.loop.pacing,
        "max_abs_torque_diff_nm": diff,
        "max_abs_reference_diff_rad": ref_diff,
        "identical": bool(n and np.array_equal(tau, logged)),
    }


def format_replay(result: dict) -> str:
    lines = [
        f"replay of {result['log']} ({result['controller']}, {result['pacing']})",
        f"  cycles                  {result['cycles']}",
        f"  max |Δτ| (N·m)          {result['max_abs_torque_diff_nm']:.3e}",
        f"  max |Δq_ref| (rad)      {result['max_abs_reference_diff_rad']:.3e}",
        f"  identical               {result['identical']}",
    ]
    return "\n".join(lines)
