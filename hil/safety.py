"""Safety checks and torque shaping: pure, per cycle, never optional.

`TorqueShaper` bounds what reaches the wire (clamp, slew); `SafetyMonitor` decides when a
run must end in a safe stop. Both work on plain floats so a cycle costs a few µs, and both
are deterministic, so lockstep reruns trip at the same cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers import protocol as p

KNOWN_STATES = (
    p.SW_NOT_READY, p.SW_SWITCH_ON_DISABLED, p.SW_READY_TO_SWITCH_ON, p.SW_SWITCHED_ON,
    p.SW_OPERATION_ENABLED, p.SW_QUICK_STOP_ACTIVE, p.SW_FAULT_REACTION_ACTIVE, p.SW_FAULT,
)
# The same states as two set lookups (masks 0x4F and 0x6F): the check runs every cycle.
_STATES_4F = frozenset(v for m, v in KNOWN_STATES if m == 0x4F)
_STATES_6F = frozenset(v for m, v in KNOWN_STATES if m == 0x6F)
assert len(_STATES_4F) + len(_STATES_6F) == len(KNOWN_STATES)

# Trip reasons (event kinds in the log).
TRIP_POSITION = "position_limit"
TRIP_SPEED = "speed_limit"
TRIP_ENCODER_TIMEOUT = "encoder_timeout"
TRIP_HEARTBEAT = "heartbeat_lost"
TRIP_DRIVE_FAULT = "drive_fault"
TRIP_DRIVE_DISABLED = "drive_disabled"
TRIP_EMCY = "emcy"
TRIP_BAD_VALUE = "bad_value"
TRIP_OVERRUNS = "overruns"
TRIP_BUS_OFF = "bus_off"


@dataclass(frozen=True)
class Trip:
    """Why a run must stop: the event kind and a one-line detail."""

    kind: str
    detail: str


class TorqueShaper:
    """Clamp to the safety limit and limit the change per cycle (slew)."""

    def __init__(self, limit_nm: list[float], slew_nm: list[float]) -> None:
        self.limit = (float(limit_nm[0]), float(limit_nm[1]))
        self.slew = (float(slew_nm[0]), float(slew_nm[1]))

    def shape(self, want: float, last: float, joint: int) -> float:
        """The torque to send for joint `joint` given the controller's wish and the last sent."""
        if want != want:  # NaN: hold nothing, send nothing
            return 0.0
        limit = self.limit[joint]
        slew = self.slew[joint]
        want = min(limit, max(-limit, want))
        return min(last + slew, max(last - slew, want))


class SafetyMonitor:
    """Limits on what the encoders report and how the drives behave.

    `check_joint` runs per joint and cycle; `reading_ok` rejects a single absurd encoder
    sample (a glitch) so that it counts as a missed frame instead of reaching the
    controller; persistent trouble trips through the missed-frame counter.
    """

    def __init__(self, config: dict) -> None:
        safety = config["safety"]
        margin = float(safety["position_margin_rad"])
        self.low = [float(j["position_limit_rad"][0]) + margin for j in config["joints"]]
        self.high = [float(j["position_limit_rad"][1]) - margin for j in config["joints"]]
        self.speed = [float(j["speed_limit_rad_s"]) for j in config["joints"]]
        self.period = float(config["loop"]["period_s"])
        self.absurd_step = float(safety["absurd_speed_rad_s"]) * self.period
        self.missed_trip = int(config["loop"]["missed_frames_trip"])
        self.overruns_trip = int(config["loop"]["overruns_trip"])
        self.heartbeat_timeout = float(config["protocol"]["heartbeat_timeout_ms"]) * 1e-3

    def reading_ok(self, q_new: float, q_last: float, periods: int = 1) -> bool:
        """False for a sample no real joint could produce `periods` after the last one."""
        return math.isfinite(q_new) and abs(q_new - q_last) <= self.absurd_step * periods

    def frame_ok(self, statusword: int, q_new: float, q_last: float, periods: int = 1) -> bool:
        """An encoder frame is believed only whole: a CiA 402 state and a plausible position."""
        known = (statusword & 0x4F) in _STATES_4F or (statusword & 0x6F) in _STATES_6F
        return known and self.reading_ok(q_new, q_last, periods)

    def pose_in_limits(self, q: list[float] | tuple[float, ...]) -> Trip | None:
        for j in range(2):
            if not self.low[j] <= q[j] <= self.high[j]:
                return Trip(
                    TRIP_POSITION,
                    f"joint {j + 1} at {q[j]:.4f} rad outside [{self.low[j]:.4f}, {self.high[j]:.4f}]",
                )
        return None

    def check_joint(self, j: int, q: float, dq: float, missed: int) -> Trip | None:
        if missed >= self.missed_trip:
            return Trip(TRIP_ENCODER_TIMEOUT, f"joint {j + 1}: no encoder frame for {missed} cycles")
        if not self.low[j] <= q <= self.high[j]:
            return Trip(
                TRIP_POSITION,
                f"joint {j + 1} at {q:.4f} rad outside [{self.low[j]:.4f}, {self.high[j]:.4f}]",
            )
        if abs(dq) > self.speed[j]:
            return Trip(TRIP_SPEED, f"joint {j + 1} at {dq:.3f} rad/s beyond {self.speed[j]:.3f}")
        return None

    def check_torque(self, tau0: float, tau1: float) -> Trip | None:
        if not (math.isfinite(tau0) and math.isfinite(tau1)):
            return Trip(TRIP_BAD_VALUE, f"controller returned torque ({tau0}, {tau1})")
        return None

    def check_heartbeat(self, node: int, age_s: float) -> Trip | None:
        if age_s > self.heartbeat_timeout:
            return Trip(TRIP_HEARTBEAT, f"node {node}: no heartbeat for {age_s * 1e3:.0f} ms")
        return None

    def check_overruns(self, consecutive: int) -> Trip | None:
        if consecutive >= self.overruns_trip:
            return Trip(TRIP_OVERRUNS, f"{consecutive} consecutive overruns")
        return None
