"""Computed torque: PID in acceleration on the arm feedback-linearised by the nominal model.

    τ = M̂(q) (q̈_ref + Kp e + Ki Σe T0 + Kd ė) + Ĉ(q, q̇) q̇ + f̂(q̇),   e = q_ref − q

M̂, Ĉ, f̂ are the configured model (config `model`, controller/nominal.py; eq. (2) by default); q̈_ref is the
reference's at t_{k+1.5}, where τ(k) acts (controller/reference_rates.py); q̇ and ė are
PID's filtered differences, and a stale sample coasts as in PID (the PID arithmetic is
controller.pid.PidCore, in rad/s² here).

Tuning (controller.computed_torque.kp/ki/kd = 0 means "derive"): if the model were exact each
joint would be a double integrator s²; the triple pole at −ω of s³ + Kd s² + Kp s + Ki gives
Kd = 3ω, Kp = 3ω², Ki = ω³, with PID's ω (the same 30° phase budget to dead time, hold and
derivative filter: 56.45 rad/s by default; bandwidth_hz > 0 overrides). These are PID's
gains divided by J, but for Kd, where the model's damping b is now cancelled instead of
counted on. Anti-windup as PID: a joint's integrator freezes while its torque is at
safety.torque_limit_nm and its error pushes further; the integral is clipped to the
acceleration the clamp gives at the mid pose (limit / J).
internals = [P1, P2, I1, I2, D1, D2, v1, v2]: the terms and the commanded acceleration, rad/s².
The reference passes the recovery governor first (controller/governor.py; off by default).
"""

from __future__ import annotations

import numpy as np

from configs.schema import ComputedTorqueConfig
from controller import nominal
from controller.base import Controller, ControlTask, Samples
from controller.governor import RecoveryGovernor
from controller.pid import Gains, PidCore, bandwidth_rad_s, configured_or_derived, mid_pose_inertia
from controller.reference_rates import ReferenceRates


def derive_gains(params: ComputedTorqueConfig, task: ControlTask) -> Gains:
    """(kp, ki, kd, ω) per joint in 1/s², 1/s³, 1/s; a configured non-zero gain replaces the derived one."""
    w = bandwidth_rad_s(params.bandwidth_hz, task.period_s, params.derivative_filter_hz)
    return (configured_or_derived(params.kp, [3.0 * w * w] * 2),
            configured_or_derived(params.ki, [w ** 3] * 2),
            configured_or_derived(params.kd, [3.0 * w] * 2), w)


class ComputedTorque(Controller):
    """Feedback linearisation on the nominal model with a PID outer loop per joint."""

    name = "computed_torque"

    def __init__(self, params: ComputedTorqueConfig, task: ControlTask) -> None:
        super().__init__()
        self.limit = list(task.torque_limit_nm)
        kp, ki, kd, _ = derive_gains(params, task)
        accel_limit = [lim / j for lim, j in zip(self.limit, mid_pose_inertia(task), strict=True)]
        self.core = PidCore(kp, ki, kd, task.period_s, params.derivative_filter_hz, accel_limit)
        self.rates = ReferenceRates(task.period_s)
        self.model = nominal.coefficients(task.model)
        self._v = [0.0, 0.0]
        self.governor = RecoveryGovernor.of(params, task.period_s)

    def reset(self, q0: np.ndarray) -> None:
        self.core.reset(q0)
        self.governor.reset()
        self.rates.reset()
        self.tau[:] = 0.0
        self.s[:] = 0.0
        self.internals[:] = 0.0

    def _torque(self, acc: tuple[float, float], i: list[float]) -> tuple[float, float]:
        core, v = self.core, self._v
        for j in (0, 1):
            v[j] = acc[j] + core.p[j] + i[j] + core.d[j]
        return nominal.inverse_dynamics(self.model, core.q[1], core.v[0], core.v[1], v[0], v[1])

    def step(
        self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, tau_last: np.ndarray,
        samples: Samples,
    ) -> np.ndarray:
        core, out, internals, lim = self.core, self.tau, self.internals, self.limit
        q_ref, q_ref_next = self.governor.references(q, q_ref, q_ref_next, samples.age)
        core.update(q, q_ref, samples.age.tolist())
        rates = self.rates.update(q_ref, q_ref_next)
        acc = (rates[4], rates[5])
        tau = self._torque(acc, core.i_try)
        held = False
        for j in (0, 1):
            e = core.e[j]
            if (tau[j] > lim[j] and e > 0.0) or (tau[j] < -lim[j] and e < 0.0):
                core.hold(j)
                held = True
        if held:
            tau = self._torque(acc, core.i_try)
        for j in (0, 1):
            out[j] = min(max(tau[j], -lim[j]), lim[j])
            self.s[j] = -core.e[j]
            internals[j], internals[2 + j], internals[4 + j] = core.p[j], core.i_try[j], core.d[j]
            internals[6 + j] = self._v[j]
        core.commit()
        return out
