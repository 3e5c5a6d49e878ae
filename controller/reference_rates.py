"""The reference's position, speed and acceleration where a torque computed now acts.

The loop hands a controller q_ref(k) and q_ref(k+1). On the CiA 402 bus τ(k) acts over
[t_{k+1}, t_{k+2}] (one period of dead time), so a feedforward is evaluated at the middle of
that period, t_{k+1.5}, on the parabola through q_ref(k−1), q_ref(k), q_ref(k+1): exact
for a quadratic path, off by O(T0² q⃛) (< 1e-9 rad/s² on the default ellipse) otherwise.
The reference starts at rest (the approach), so on the first step q_ref(k−1) = q_ref(k).
"""

from __future__ import annotations

import numpy as np

from numeric.jit import kernel

_PREV, _FRESH, N_STATE = 0, 2, 3   # the state: q_ref(k−1) per joint, 1 before the first step


class ReferenceRates:
    """(q1, q2, q̇1, q̇2, q̈1, q̈2) of the reference at t_{k+1.5}, one step at a time; its state
    is an array (`st`) a controller's compiled step hands to `rates_at` itself."""

    def __init__(self, t0: float, st: np.ndarray | None = None) -> None:
        """`st`: N_STATE float64s to hold the state (a controller's arena part); new if None."""
        self.t0 = t0
        self.st = np.zeros(N_STATE) if st is None else st
        self.reset()

    def reset(self) -> None:
        self.st[_FRESH] = 1.0

    def update(self, q_ref: np.ndarray, q_ref_next: np.ndarray) -> tuple[float, ...]:
        """(q1, q2, q̇1, q̇2, q̈1, q̈2) at t_{k+1.5} from q_ref(k), q_ref(k+1) and the last q_ref."""
        return rates_at(self.st, self.t0, q_ref, q_ref_next)


@kernel()
def rates_at(st: np.ndarray, t0: float, q_ref: np.ndarray,
             q_ref_next: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """ReferenceRates.update over its state `st`."""
    fresh = st[_FRESH] != 0.0
    q1, v1, a1 = _rates(q_ref[0], q_ref_next[0], q_ref[0] if fresh else st[_PREV], t0)
    q2, v2, a2 = _rates(q_ref[1], q_ref_next[1], q_ref[1] if fresh else st[_PREV + 1], t0)
    st[_PREV], st[_PREV + 1] = q_ref[0], q_ref[1]
    st[_FRESH] = 0.0
    return q1, q2, v1, v2, a1, a2


@kernel()
def _rates(r0: float, r1: float, rm: float, t0: float) -> tuple[float, float, float]:
    """One joint: position, speed and acceleration at t_{k+1.5} of the parabola through
    rm = q_ref(k−1), r0 = q_ref(k), r1 = q_ref(k+1)."""
    h = 1.5 * t0
    acc = (r1 - 2.0 * r0 + rm) / (t0 * t0)
    vel = (r1 - rm) / (2.0 * t0)          # at t_k
    return r0 + h * vel + 0.5 * h * h * acc, vel + h * acc, acc
