"""PID with computed-torque feedforward: the PID baseline plus the nominal model on the reference.

τ = PID(e) + τ_ff,  τ_ff = M̂(q_ref) q̈_ref + Ĉ(q_ref, q̇_ref) q̇_ref + f̂(q̇_ref)   (eqs. (1)-(2))

The model is the configured one (config `model`, controller/nominal.py; the paper's by
default), evaluated on the reference only (controller/reference_rates.py: at t_{k+1.5},
where τ(k) acts), never on the noisy measurement, so the feedforward adds no noise. The
feedback is PID's, gains and tuning procedure included (controller.pid_ff has PID's keys;
docs/controller.md); the feedforward is added inside PID's saturation check, so the
integrator's anti-windup sees the whole torque.
internals = [P1, P2, I1, I2, D1, D2, τ_ff1, τ_ff2] (N·m).
"""

from __future__ import annotations

import numpy as np

from configs.schema import PidConfig
from controller import nominal
from controller.arena import part
from controller.base import ControlTask
from controller.governor import governed
from controller.pid import _P_CORE_C, _P_CORE_ST, _P_GOVERNOR, _P_MODEL, _P_OUT, _P_RATES, _T0, PID, pid_law
from controller.reference_rates import N_STATE, ReferenceRates, rates_at
from numeric.jit import kernel


class PIDFeedforward(PID):
    """PID whose output carries the nominal inverse dynamics of the reference."""

    name = "pid_ff"

    def __init__(self, params: PidConfig, task: ControlTask) -> None:
        super().__init__(params, task)
        model, rates = self.arena_parts[_P_MODEL], self.arena_parts[_P_RATES]
        model[:] = nominal.coefficients(task.model)
        self.model = model
        self.rates = ReferenceRates(task.period_s, rates)
        self._law = _pid_ff_step

    def _parts(self, task: ControlTask) -> list[tuple[int, ...]]:
        return [nominal.coefficients(task.model).shape, (N_STATE,)]

    def reset(self, q0: np.ndarray) -> None:
        super().reset(q0)
        self.rates.reset()


@kernel("void(f8[::1], f8[:], f8[:], f8[:], i8[::1])")
def _pid_ff_step(arena: np.ndarray, q: np.ndarray, q_ref: np.ndarray, q_ref_next: np.ndarray,
                 age: np.ndarray) -> None:
    """PIDFeedforward.step over its arena in one compiled call: the governed reference, its
    rates at t_{k+1.5}, the model's inverse dynamics of them, then PID's law with them added."""
    c = part(arena, _P_CORE_C)
    r, rn = governed(part(arena, _P_GOVERNOR), q, q_ref, q_ref_next, age)
    _, q2, v1, v2, a1, a2 = rates_at(part(arena, _P_RATES), c[_T0], r, rn)
    ff1, ff2 = nominal.inverse_dynamics(part(arena, _P_MODEL), q2, v1, v2, a1, a2)
    pid_law(c, part(arena, _P_CORE_ST), part(arena, _P_OUT), q, r, age, ff1, ff2, True)
