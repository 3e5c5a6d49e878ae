"""Cycle pacing: lockstep (as fast as the bus answers) or absolute deadlines in real time.

Real-time pacing follows ros2_control's controller manager: deadlines are `start + i·T` on
the monotonic clock, a late cycle counts the periods it missed and skips ahead to the next
future deadline instead of bursting catch-up cycles.
"""

from __future__ import annotations

import time

from configs.schema import LoopConfig


class LockstepPacer:
    """Next cycle as soon as this one ends; time is the cycle count times the period."""

    def __init__(self, period_s: float) -> None:
        self.period_ns = round(period_s * 1e9)
        self.index = -1

    def start(self) -> None:
        self.index = -1

    def wait(self) -> int:
        """Begin the next cycle; returns the wake-up jitter in ns (always 0 here)."""
        self.index += 1
        return 0

    def finish(self) -> int:
        """End the cycle; returns the number of periods skipped (always 0 here)."""
        return 0


class RealtimePacer:
    """Absolute deadlines on CLOCK_MONOTONIC: sleep until shortly before, then spin."""

    def __init__(self, period_s: float, spin_us: float) -> None:
        from hil.runtime.rtsetup import sleep_until

        self.sleep_until = sleep_until
        self.period_ns = round(period_s * 1e9)
        self.spin_ns = round(spin_us * 1e3)
        self.index = -1
        self.deadline = 0

    def start(self) -> None:
        self.deadline = time.monotonic_ns() + self.period_ns
        self.index = -1

    def wait(self) -> int:
        woke = self.sleep_until(self.deadline, self.spin_ns)
        self.index += 1
        return woke - self.deadline

    def finish(self) -> int:
        now = time.monotonic_ns()
        nxt = self.deadline + self.period_ns
        if now <= nxt:
            self.deadline = nxt
            return 0
        missed = (now - self.deadline) // self.period_ns
        self.deadline += (missed + 1) * self.period_ns
        self.index += missed
        return int(missed)


def make_pacer(loop: LoopConfig) -> LockstepPacer | RealtimePacer:
    if loop.pacing == "realtime":
        return RealtimePacer(loop.period_s, loop.spin_us)
    return LockstepPacer(loop.period_s)
