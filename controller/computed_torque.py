"""Computed torque: PID in acceleration on the arm feedback-linearised by the nominal model.

    τ = M̂(q) (q̈_ref + Kp e + Ki Σe T0 + Kd ė) + Ĉ(q, q̇) q̇ + f̂(q̇_ref),   e = q_ref − q

M̂, Ĉ, f̂ are the configured model (config `model`, controller/nominal.py; eq. (2) by default); q̇_ref and
q̈_ref are the reference's at t_{k+1.5}, where τ(k) acts (controller/reference_rates.py); q̇ and ė are
PID's filtered differences, and a stale sample coasts as in PID (the PID arithmetic is
controller.pid.PidCore, in rad/s² here). Coulomb friction's sign is the reference's speed, not the
measured one: a joint stuck at a reversal measures q̇ = 0, so f̂(q̇) = 0 just when the breakaway needs
it (and on a noisy q̇ the sign chatters); f̂(q̇_ref) switches when the reference turns, as pid_ff's does.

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

    def _torque(self, rates: tuple[float, ...], i: list[float]) -> tuple[float, float]:
        """M̂(q) v + Ĉ(q, q̇) q̇ + f̂(q̇_ref), v = q̈_ref + P + I + D; rates as ReferenceRates.update."""
        core, v, m = self.core, self._v, self.model
        for j in (0, 1):
            v[j] = rates[4 + j] + core.p[j] + i[j] + core.d[j]
        t1, t2 = nominal.inverse_dynamics(m, core.q[1], core.v[0], core.v[1], v[0], v[1])
        f1, f2 = nominal.friction(m, core.v[0], core.v[1])   # inverse_dynamics' f̂(q̇), replaced
        g1, g2 = nominal.friction(m, rates[2], rates[3])
        return t1 - f1 + g1, t2 - f2 + g2

    def step(
        self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, tau_last: np.ndarray,
        samples: Samples,
    ) -> np.ndarray:
        core, out, internals, lim = self.core, self.tau, self.internals, self.limit
        if self.governor.enabled:   # else the law's inputs are the reference itself
            q_ref, q_ref_next = self.governor.references(q, q_ref, q_ref_next, samples.age)
        core.update(q, q_ref, samples.age.tolist())
        rates = self.rates.update(q_ref, q_ref_next)
        tau = self._torque(rates, core.i_try)
        held = False
        for j in (0, 1):
            e = core.e[j]
            if (tau[j] > lim[j] and e > 0.0) or (tau[j] < -lim[j] and e < 0.0):
                core.hold(j)
                held = True
        if held:
            tau = self._torque(rates, core.i_try)
        for j in (0, 1):
            out[j] = min(max(tau[j], -lim[j]), lim[j])
            self.s[j] = -core.e[j]
            internals[j], internals[2 + j], internals[4 + j] = core.p[j], core.i_try[j], core.d[j]
            internals[6 + j] = self._v[j]
        core.commit()
        return out
