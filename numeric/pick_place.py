"""The pick-and-place lap's timing, shared by the reference (controller/), the emulator's plant
(drivers/) and the log's analysis (hil/offline/), none of which may import another's.

One lap of trajectory.period_s P, in lap time τ = t mod P, with dwell d and move time
T = (P − 2d)/2 (TrajectoryConfig.move_s):

    [0, d)          at the pick place; the part is gripped at τ = grip_s
    [d, d + T)      move to the place place, σ = s((τ − d)/T)
    [d + T, 2d + T) at the place place; the part is let go at τ = d + T + grip_s
    [2d + T, P)     move back, σ = 1 − s((τ − 2d − T)/T)

σ is the fraction of the way from pick to place, s(u) = 10u³ − 15u⁴ + 6u⁵ the minimum-jerk
quintic (zero speed and acceleration at both ends), so every segment joins the next with
matching position, speed and acceleration. Move m (m = 0, 1, ...) is the m-th of these, lap m // 2.
Pure and deterministic: plain floats, no state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from configs.schema import TrajectoryConfig
from numeric.jit import kernel


@kernel()
def min_jerk(u: float) -> float:
    """s(u) = 10u³ − 15u⁴ + 6u⁵ for u in [0, 1]."""
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


@kernel()
def fraction(t: float, period: float, dwell: float, move: float) -> float:
    """σ(t): how far along from the pick place (0) to the place place (1) the lap is at t."""
    tau = t - period * math.floor(t / period)
    if tau < dwell:
        return 0.0
    tau -= dwell
    if tau < move:
        return min_jerk(tau / move)
    tau -= move
    if tau < dwell:
        return 1.0
    return 1.0 - min_jerk(min((tau - dwell) / move, 1.0))


@dataclass(frozen=True)
class Move:
    """One move of the lap and the dwell after it, in trajectory time (s)."""

    index: int
    start_s: float
    end_s: float                 # planned arrival
    dwell_end_s: float           # the next move starts here
    origin: tuple[float, float]
    target: tuple[float, float]

    @property
    def to_place(self) -> bool:
        return self.index % 2 == 0


@dataclass(frozen=True)
class Schedule:
    """The lap's times from a pick_place trajectory config."""

    pick: tuple[float, float]
    place: tuple[float, float]
    period_s: float
    dwell_s: float
    move_s: float
    grip_s: float
    approach_s: float

    @classmethod
    def of(cls, tr: TrajectoryConfig) -> Schedule:
        pp = tr.pick_place
        return cls(pp.pick_m, pp.place_m, tr.period_s, pp.dwell_s, tr.move_s(), pp.grip_s, tr.approach_s)

    def move(self, m: int) -> Move:
        """Move m: to the place place when m is even, back to the pick place when odd."""
        lap, back = divmod(m, 2)
        start = lap * self.period_s + self.dwell_s + back * (self.move_s + self.dwell_s)
        origin, target = (self.place, self.pick) if back else (self.pick, self.place)
        end = start + self.move_s
        return Move(m, start, end, end + self.dwell_s, origin, target)

    def first_lap_gripped(self) -> int:
        """The first lap whose arrival at the pick place (lap × P) is not inside the approach:
        before it the arm is still blending onto the path from wherever it started."""
        return math.ceil(self.approach_s / self.period_s - 1e-9)

    def grip(self, e: int) -> tuple[float, bool]:
        """Gripper event e (0, 1, ...): (trajectory time, whether the part is held after it).
        Even events close at the pick place, odd ones open at the place place."""
        lap, opens = divmod(e, 2)
        lap += self.first_lap_gripped()
        at = lap * self.period_s + self.grip_s + opens * (self.dwell_s + self.move_s)
        return at, not opens
