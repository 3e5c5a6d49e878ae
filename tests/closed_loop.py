"""Test harness: the bridge + emulator cycle of the embedded target, without the CAN bus.

Per cycle k, exactly as the CiA 402 SYNC drives and the loop do it:
1. SYNC k: the drive latches its encoder: q(k) = counts_to_rad(floor(q_true / count)).
2. The loop fills q_ref(k), q_ref(k+1) and runs the controller with the torque sent at k−1.
3. The wish is clamped to safety.torque_limit_nm, slew-limited against the last sent torque
   (safety.torque_slew_nm_per_cycle), quantised to 0.1 % of rated torque and saturated at
   the drive's max torque: that is τ(k) on the wire.
4. The plant integrates [t_k, t_{k+1}] with the torque active since SYNC k, which is the
   last frame before it: τ(k−1). So τ(k) acts over [t_{k+1}, t_{k+2}] (one period dead time).

`lost` (a set of (cycle, joint)) takes those samples away as a lost or rejected frame does
in the loop: the controller keeps the last accepted q and is told its age. Encoder noise
(plant.encoder_noise_counts) is added as the emulator adds it, from the same seeded stream.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np

import configs
from configs import Config
from controller.base import Controller, Samples
from controller.factory import make_controller
from controller.kinematics import forward
from controller.trajectory import JointReference
from drivers.protocol import JointScaling
from drivers.sr800sim.plant import SR800Plant
from hil.runtime.safety import TorqueShaper
from numeric.samples import FRESH, MISSING


def config(*sets: str) -> Config:
    """configs/default.yaml with `--set KEY=VALUE` overrides, validated like the CLI does."""
    return configs.load(None, list(sets))


@dataclass
class Run:
    """Per-cycle arrays of one closed-loop run (row k = cycle k)."""

    t: np.ndarray         # robot time of SYNC k (s)
    q: np.ndarray         # measured (quantised) joint angles (rad)
    q_ref: np.ndarray     # joint reference (rad)
    xy: np.ndarray        # forward kinematics of the measured q (m)
    xy_ref: np.ndarray    # Cartesian reference (m)
    tau: np.ndarray       # torque sent on the wire at k (N·m)
    weights: np.ndarray   # max |weight| of the controller after step k (0 if it has none)
    controller: Controller

    def cartesian_error(self) -> np.ndarray:
        return np.hypot(*(self.xy - self.xy_ref).T)

    def lap_rms(self, period_s: float) -> list[float]:
        """RMS Cartesian error (m) per lap [n T, (n+1) T)."""
        per_lap = int(round(period_s / (self.t[1] - self.t[0])))
        err = self.cartesian_error()
        return [float(np.sqrt(np.mean(err[i : i + per_lap] ** 2))) for i in range(0, len(err), per_lap)]


def run(cfg: Config, duration_s: float | None = None, controller: Controller | None = None,
        lost: frozenset[tuple[int, int]] = frozenset()) -> Run:
    """Run the configured controller (or `controller`) against the emulator's true plant."""
    period = cfg.loop.period_s
    n = int(round((duration_s or cfg.loop.duration_s) / period))
    ctrl = controller if controller is not None else make_controller(cfg)
    plant = SR800Plant(cfg.plant, cfg.robot, period)
    ref = JointReference(cfg.trajectory, cfg.robot, period)
    scales = [JointScaling.from_config(j) for j in cfg.joints]
    shaper = TorqueShaper(cfg.safety.torque_limit_nm, cfg.safety.torque_slew_nm_per_cycle)
    noise = cfg.plant.encoder_noise_counts
    noise_rng = random.Random(f"{cfg.faults.seed}:encoder")
    samples = Samples()
    l1, l2 = cfg.robot.l1_m, cfg.robot.l2_m
    out = {name: np.zeros((n, 2)) for name in ("q", "q_ref", "xy", "xy_ref", "tau")}
    wmax = np.zeros(n)
    q, refs = np.zeros(2), np.zeros((3, 2))
    q_ref, q_ref_next, xy_ref = refs
    tau_sent = np.zeros(2)
    active = np.zeros(2)

    def latch(k: int) -> None:
        for j, sc in enumerate(scales):
            counts = sc.rad_to_counts(float(plant.q[j]))
            if noise > 0.0:
                counts += round(noise_rng.gauss(0.0, noise))
            if (k, j) in lost:
                samples.age[j] += 1
            else:
                q[j] = sc.counts_to_rad(counts)
                samples.age[j] = 0
            samples.kind[j] = MISSING if samples.age[j] else FRESH

    latch(0)
    samples.set_fresh()
    ctrl.reset(q)
    ref.start(q)
    for k in range(n):
        if k:
            latch(k)
        ref.fill(k, refs)
        want = ctrl.step(q, q_ref, q_ref_next, tau_sent, samples)
        active[:] = tau_sent
        for j, sc in enumerate(scales):
            w = shaper.shape(float(want[j]), float(tau_sent[j]), j)
            tau_sent[j] = sc.units_to_nm(sc.nm_to_units(w))
        out["q"][k], out["q_ref"][k], out["xy_ref"][k], out["tau"][k] = q, q_ref, xy_ref, tau_sent
        out["xy"][k] = forward(float(q[0]), float(q[1]), l1, l2)
        w_now = ctrl.weights()
        if w_now is not None:
            wmax[k] = np.max(np.abs(w_now))
        plant.step(active, period)
    return Run(t=np.arange(n) * period, weights=wmax, controller=ctrl, **out)


LAP_CYCLES = 10_000  # one lap of the ellipse at 1 kHz
APPROACH = 2_000  # the approach before the first lap


def last_lap_um(r, lost: frozenset[tuple[int, int]] = frozenset()) -> float:
    """RMS Cartesian error of the second lap, [12 s, 22 s), over the cycles with a measurement."""
    err = r.cartesian_error()
    keep = np.ones(err.size, dtype=bool)
    for k, _ in lost:
        keep[k] = False
    lap = slice(APPROACH + LAP_CYCLES, APPROACH + 2 * LAP_CYCLES)
    return float(np.sqrt(np.mean(err[lap][keep[lap]] ** 2))) * 1e6
