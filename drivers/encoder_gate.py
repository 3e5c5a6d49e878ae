"""Which encoder samples a real joint could have produced: the glitch gate.

During control a sample is believed only if it lies where the joint can be, given where it
was last seen (the last accepted sample q_a and the speed v_a measured there) and how long
ago that was (n periods, dt = n T0): within

    |q − (q_a + v_a dt)| ≤ ½ a_max dt² + margin    and    |q − q_a| ≤ v_max dt + margin,

a_max and v_max being the joint's acceleration and speed limits (safety.max_accel_rad_s2,
joints[].speed_limit_rad_s) and `margin` the encoder noise the gate must let through
(safety.encoder_gate_counts). Anything else is a glitch: the hardware interface reports the
sample as rejected and the joint as having no sample this cycle. The window grows with n, so
a joint whose estimate went wrong is re-acquired after a few samples (and the encoder
timeout trips long before the window could admit nonsense).

Before control no speed is known yet: the start pose's samples need only be finite and no
faster than safety.absurd_speed_rad_s from the previous one (`plausible_at_start`), and the
pose is taken only once consecutive samples agree within the noise margin (`at_rest`): an
arm still coasting after the last run's safe stop is waited for, not assumed still.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


class EncoderGate:
    """Plausibility of each joint's new sample against its last accepted one (pure)."""

    def __init__(self, period_s: float, max_accel: Sequence[float], max_speed: Sequence[float],
                 margin_rad: Sequence[float], absurd_speed: float) -> None:
        self.period = period_s
        self.half_accel = [0.5 * float(a) for a in max_accel]
        self.max_speed = [float(v) for v in max_speed]
        self.margin = [float(m) for m in margin_rad]
        self.absurd_step = float(absurd_speed) * period_s

    def plausible(self, j: int, q_new: float, q_last: float, speed_last: float, periods: int) -> bool:
        """Whether joint j can be at q_new `periods` after it was at q_last moving at speed_last."""
        dt = periods * self.period
        margin = self.margin[j]
        step = q_new - q_last
        return (abs(step - speed_last * dt) <= self.half_accel[j] * dt * dt + margin
                and abs(step) <= self.max_speed[j] * dt + margin)

    def at_rest(self, j: int, q_new: float, q_last: float) -> bool:
        """Whether joint j moved no more than the encoder noise margin since the last frame: a
        start pose is taken only from an arm at rest (the controller starts from rest)."""
        return abs(q_new - q_last) <= self.margin[j]

    def plausible_at_start(self, q_new: float, q_last: float, periods: int = 1) -> bool:
        """Before control: False for a sample no real joint could produce `periods` after the
        last one (NaN, or a jump beyond the absurd speed; a NaN q_last fails too)."""
        return math.isfinite(q_new) and abs(q_new - q_last) <= self.absurd_step * periods
