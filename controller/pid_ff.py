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
from controller.base import ControlTask
from controller.pid import PID
from controller.reference_rates import ReferenceRates


class PIDFeedforward(PID):
    """PID whose output carries the nominal inverse dynamics of the reference."""

    name = "pid_ff"

    def __init__(self, params: PidConfig, task: ControlTask) -> None:
        super().__init__(params, task)
        self.rates = ReferenceRates(task.period_s)
        self.model = nominal.coefficients(task.model)

    def reset(self, q0: np.ndarray) -> None:
        super().reset(q0)
        self.rates.reset()

    def feedforward(self, q_ref: np.ndarray, q_ref_next: np.ndarray) -> tuple[float, float]:
        _, q2, v1, v2, a1, a2 = self.rates.update(q_ref, q_ref_next)
        return nominal.inverse_dynamics(self.model, q2, v1, v2, a1, a2)
