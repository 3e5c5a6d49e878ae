"""The emulated arm's true position behind a log: the emulator's plant run again under the logged torque.

A log holds what the encoders measured. With `plant.encoder_noise_counts` > 0 part of a run's
measured tracking error is the sensor's own noise, which no controller or model can remove; the
emulator knows where the arm really was, but the log (like a real robot's) does not. The
emulator's plant is deterministic and the drives report the torque that acted (torque actual in
TPDO1 at SYNC k: the torque over [t_k, t_k+1]), so integrating `SR800Plant.of(config)` from its
power-on pose under the logged `tau_act` retraces the arm's true path: on a clean log it gives the
logged encoder counts bit for bit (tests/test_truth.py). Only a lockstep run on the
embedded emulator with every record and every sample fresh retraces: a lost frame leaves a stale
torque in the log.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import configs
from controller.kinematics import forward
from drivers.sr800sim.plant import SR800Plant
from hil.log.mcapio import LogData
from hil.offline import analysis
from hil.offline.summary import clamp_of, period_of


def true_positions(log: LogData) -> np.ndarray:
    """q of the emulated arm at each record's SYNC (n, 2), rad; ValueError if the log cannot be retraced."""
    r = log.records
    cfg = configs.from_mapping(log.config)
    if cfg.bus.interface != "sr800sim" or cfg.loop.pacing != "lockstep":
        raise ValueError(f"{log.path}: not a lockstep run on the embedded emulator: no true path to retrace")
    k = r["k"]
    if len(r) == 0 or np.any(np.diff(k) != 1) or np.any(r["samples"] != 0):
        raise ValueError(f"{log.path}: records or samples missing: the logged torque is not all that acted")
    plant = SR800Plant.of(cfg)
    for _ in range(int(k[0])):     # SYNCs before the first record: the drives put out no torque yet
        plant.step((0.0, 0.0))
    q = np.empty((len(r), 2))
    for i, tau in enumerate(r["tau_act"].tolist()):
        q[i] = plant.q
        plant.step(tau)
    return q


def true_records(log: LogData) -> np.ndarray:
    """The log's records with q, e and xy of the true path: what the metrics of `hil inspect` read."""
    cfg = configs.from_mapping(log.config)
    q = true_positions(log)
    r = log.records.copy()
    l1, l2 = cfg.robot.l1_m, cfg.robot.l2_m
    r["q"], r["e"] = q, q - r["q_ref"]
    r["xy"] = [forward(q1, q2, l1, l2) for q1, q2 in q.tolist()]
    return r


def true_summary(log: LogData) -> dict[str, Any]:
    """`analysis.summarize` of the true path: the same cycles, laps and conventions as `hil inspect`."""
    return analysis.summarize(true_records(log), period_of(log), float(configs.get_dotted(
        log.config, "trajectory.period_s", 10.0)), "lockstep", clamp_of(log.config))
