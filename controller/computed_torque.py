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
from controller import governor, nominal
from controller.arena import Arena, part
from controller.base import N_INTERNALS, Controller, ControlTask, Samples
from controller.governor import RecoveryGovernor, governed
from controller.pid import (
    _D,
    _E,
    _ITRY,
    _LIM,
    _N_CONST,
    _N_STATE,
    _P,
    _P_CORE_C,
    _P_CORE_ST,
    _P_GOVERNOR,
    _P_MODEL,
    _P_OUT,
    _P_RATES,
    _Q,
    _T0,
    _V,
    Gains,
    PidCore,
    bandwidth_rad_s,
    commit,
    configured_or_derived,
    core_update,
    hold,
    mid_pose_inertia,
)
from controller.reference_rates import N_STATE, ReferenceRates, rates_at
from numeric.jit import kernel

_P_ACCEL = _P_RATES + 1   # the arena's last part: the commanded acceleration v (rad/s²) per joint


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
        model = nominal.coefficients(task.model)
        arena = Arena([(_N_CONST,), (_N_STATE,), (4 + N_INTERNALS,), (governor.SIZE,), model.shape,
                       (N_STATE,), (2,)])
        self._arena = arena.buffer
        c, st, out, governor_buffer, self.model, rates, _ = arena.parts
        self.tau, self.s, self.internals = out[:2], out[2:4], out[4:]
        self.model[:] = model
        self.core = PidCore(kp, ki, kd, task.period_s, params.derivative_filter_hz, accel_limit, self.limit,
                            c, st)
        self.rates = ReferenceRates(task.period_s, rates)
        self.governor = RecoveryGovernor.of(params, task.period_s, governor_buffer)

    def reset(self, q0: np.ndarray) -> None:
        self.core.reset(q0)
        self.governor.reset()
        self.rates.reset()
        self.tau[:] = 0.0
        self.s[:] = 0.0
        self.internals[:] = 0.0

    def step(
        self, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray, tau_last: np.ndarray,
        samples: Samples,
    ) -> np.ndarray:
        _step(self._arena, q, q_ref, q_ref_next, samples.age)
        return self.tau


@kernel()
def _torque(st: np.ndarray, m: np.ndarray, v: np.ndarray,
            rates: tuple[float, float, float, float, float, float]) -> tuple[float, float]:
    """M̂(q) v + Ĉ(q, q̇) q̇ + f̂(q̇_ref), v = q̈_ref + P + I + D (I proposed); rates as
    ReferenceRates.update."""
    for j in range(2):
        v[j] = rates[4 + j] + st[_P + j] + st[_ITRY + j] + st[_D + j]
    t1, t2 = nominal.inverse_dynamics(m, st[_Q + 1], st[_V], st[_V + 1], v[0], v[1])
    f1, f2 = nominal.friction(m, st[_V], st[_V + 1])   # inverse_dynamics' f̂(q̇), replaced
    g1, g2 = nominal.friction(m, rates[2], rates[3])
    return t1 - f1 + g1, t2 - f2 + g2


@kernel("void(f8[::1], f8[:], f8[:], f8[:], i8[::1])")
def _step(arena: np.ndarray, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray,
          age: np.ndarray) -> None:
    """ComputedTorque.step over its arena in one compiled call: the governed reference, the
    core's update, the torque, conditional integration where it saturates, out = [τ, S, internals]."""
    c, st, out = part(arena, _P_CORE_C), part(arena, _P_CORE_ST), part(arena, _P_OUT)
    m, v = part(arena, _P_MODEL), part(arena, _P_ACCEL)
    r, rn = governed(part(arena, _P_GOVERNOR), q, q_ref, q_ref_next, age)
    core_update(c, st, q, r, age)
    rates = rates_at(part(arena, _P_RATES), c[_T0], r, rn)
    tau1, tau2 = _torque(st, m, v, rates)
    held = False
    for j in range(2):
        e, t, lim = st[_E + j], tau2 if j else tau1, c[_LIM + j]
        if (t > lim and e > 0.0) or (t < -lim and e < 0.0):
            hold(st, j)
            held = True
    if held:
        tau1, tau2 = _torque(st, m, v, rates)
    for j in range(2):
        t, lim = tau2 if j else tau1, c[_LIM + j]
        out[j] = min(max(t, -lim), lim)
        out[2 + j] = -st[_E + j]
        out[4 + j], out[6 + j], out[8 + j] = st[_P + j], st[_ITRY + j], st[_D + j]
        out[10 + j] = v[j]
    commit(st)
