"""The reference's position, speed and acceleration where a torque computed now acts.

The loop hands a controller q_ref(k) and q_ref(k+1). On the CiA 402 bus τ(k) acts over
[t_{k+1}, t_{k+2}] (one period of dead time), so a feedforward is evaluated at the middle of
that period, t_{k+1.5}, on the parabola through q_ref(k−1), q_ref(k), q_ref(k+1): exact
for a quadratic path, off by O(T0² q⃛) (< 1e-9 rad/s² on the default ellipse) otherwise.
The reference starts at rest (the approach), so on the first step q_ref(k−1) = q_ref(k).
"""

from __future__ import annotations

import numpy as np


class ReferenceRates:
    """(q1, q2, q̇1, q̇2, q̈1, q̈2) of the reference at t_{k+1.5}, one step at a time."""

    def __init__(self, t0: float) -> None:
        self.t0 = t0
        self._prev = [0.0, 0.0]   # q_ref(k−1)
        self._fresh = True

    def reset(self) -> None:
        self._fresh = True

    def update(self, q_ref: np.ndarray, q_ref_next: np.ndarray) -> tuple[float, ...]:
        """(q1, q2, q̇1, q̇2, q̈1, q̈2) at t_{k+1.5} from q_ref(k), q_ref(k+1) and the last q_ref."""
        t0, h = self.t0, 1.5 * self.t0
        out = []
        for j in (0, 1):
            r0, r1 = float(q_ref[j]), float(q_ref_next[j])
            rm = r0 if self._fresh else self._prev[j]
            acc = (r1 - 2.0 * r0 + rm) / (t0 * t0)
            vel = (r1 - rm) / (2.0 * t0)          # at t_k
            out.append((r0 + h * vel + 0.5 * h * h * acc, vel + h * acc, acc))
            self._prev[j] = r0
        self._fresh = False
        (q1, v1, a1), (q2, v2, a2) = out
        return q1, q2, v1, v2, a1, a2
