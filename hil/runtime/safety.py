"""Safety checks and torque shaping: pure, per cycle, never optional.

`TorqueShaper` bounds what reaches the wire (clamp, slew); `SafetyMonitor` decides when a
run must end in a safe stop. Both work on plain floats so a cycle costs a few µs, and both
are deterministic, so lockstep reruns trip at the same cycle. Besides what the encoders and
drives report, the monitor watches what the control does (`check_control`): the tracking
error, a torque held at the clamp (a blocked arm) and a limit cycle, which the position and
speed limits see late or never (a blocked arm reaches neither).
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
TRIP_TRACKING = "tracking_error"
TRIP_SATURATED = "torque_saturated"
TRIP_OSCILLATION = "oscillation"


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


class _ControlWatch:
    """One joint's control-behaviour trips; its state is a few numbers and a fixed ring.

    The ring holds the cycles of the last `reversals` torque reversals, so "that many
    within the window" is one comparison with its oldest entry, and nothing grows.
    """

    __slots__ = ("joint", "bound", "clamp", "saturation_cycles", "swing", "window", "period",
                 "ring", "oldest", "side", "saturated")

    def __init__(self, joint: int, bound: float, clamp: float, saturation_cycles: int, swing: float,
                 reversals: int, window: int, period: float) -> None:
        self.joint = joint
        self.bound = bound
        self.clamp = clamp
        self.saturation_cycles = saturation_cycles
        self.swing = swing
        self.window = window
        self.period = period
        self.ring = [0] * reversals
        self.reset()

    def reset(self) -> None:
        # -window: an empty slot is never inside the window of a cycle k >= 0
        ring = self.ring
        for i in range(len(ring)):
            ring[i] = -self.window
        self.oldest = 0      # ring slot of the oldest of the last `reversals` reversals
        self.side = 0        # +1 / -1: the torque was last at or beyond +swing / -swing; 0: neither yet
        # consecutive cycles with the wish at the clamp, negative at -clamp: a bang-bang swing
        # from one clamp to the other is an oscillation, not a stall
        self.saturated = 0

    def check(self, k: int, e: float, want: float, sent: float) -> Trip | None:
        """This joint's cycle k: tracking error e, the controller's wish, the torque in force."""
        if abs(e) > self.bound:
            return self._trip(TRIP_TRACKING, f"tracking error {e * 1e3:.3f} mrad beyond "
                                             f"±{self.bound * 1e3:.3f} mrad")
        if want >= self.clamp:
            self.saturated = max(self.saturated, 0) + 1
        elif want <= -self.clamp:
            self.saturated = min(self.saturated, 0) - 1
        else:
            self.saturated = 0
        if abs(self.saturated) >= self.saturation_cycles:
            at = math.copysign(self.clamp, self.saturated)
            held = abs(self.saturated) * self.period
            return self._trip(TRIP_SATURATED, f"torque at the {at:+g} N·m clamp for {held:.3f} s "
                                              "(blocked or stalled)")
        side = 1 if sent >= self.swing else (-1 if sent <= -self.swing else 0)
        if side == 0 or side == self.side:
            return None
        previous, self.side = self.side, side
        if previous == 0:  # the first swing beyond ±swing is not a reversal yet
            return None
        ring, oldest = self.ring, self.oldest
        ring[oldest] = k
        oldest = oldest + 1 if oldest + 1 < len(ring) else 0
        self.oldest = oldest
        span = k - ring[oldest]  # from the oldest of the last len(ring) reversals to this one
        if span < self.window:
            return self._trip(TRIP_OSCILLATION, f"{len(ring)} torque reversals beyond ±{self.swing:g} N·m "
                                                f"in {span * self.period:.3f} s: sustained oscillation")
        return None

    def _trip(self, kind: str, what: str) -> Trip:
        return Trip(kind, f"joint {self.joint + 1}: {what}")


class SafetyMonitor:
    """Limits on what the encoders report, how the drives behave and what the control does.

    `check_joint` runs per joint and cycle; `frame_ok` judges the frames of the start pose
    (during control hil.runtime.encoder_gate judges the position); persistent trouble trips
    through the missed-frame counter. `check_control`
    runs once per control cycle after the controller step; `reset_control` starts it afresh.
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
        # windows in seconds in the config (validated >= one period), in cycles here
        saturation = round(float(safety["saturation_trip_s"]) / self.period)
        window = round(float(safety["oscillation_window_s"]) / self.period)
        fraction = float(safety["oscillation_torque_fraction"])
        reversals = int(safety["oscillation_reversals"])
        self._watch = tuple(
            _ControlWatch(j, float(bound), float(clamp), saturation, fraction * float(clamp), reversals,
                          window, self.period)
            for j, (bound, clamp) in enumerate(
                zip(safety["tracking_error_trip_rad"], safety["torque_limit_nm"], strict=True))
        )
        self._k = 0

    def reading_ok(self, q_new: float, q_last: float, periods: int = 1) -> bool:
        """False for a sample no real joint could produce `periods` after the last one."""
        return math.isfinite(q_new) and abs(q_new - q_last) <= self.absurd_step * periods

    @staticmethod
    def state_known(statusword: int) -> bool:
        """A statusword that is some CiA 402 state: anything else is a garbage frame."""
        return (statusword & 0x4F) in _STATES_4F or (statusword & 0x6F) in _STATES_6F

    def frame_ok(self, statusword: int, q_new: float, q_last: float, periods: int = 1) -> bool:
        """Before control, with no speed known yet: a CiA 402 state and a position no faster
        than absurd_speed_rad_s from the last (during control the glitch gate judges it)."""
        return self.state_known(statusword) and self.reading_ok(q_new, q_last, periods)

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

    def reset_control(self) -> None:
        """Forget the previous control's history: called at control start."""
        self._k = 0
        for watch in self._watch:
            watch.reset()

    def check_control(self, e0: float, e1: float, want0: float, want1: float,
                      sent0: float, sent1: float) -> Trip | None:
        """Tracking error e = q - q_ref beyond its bound; the controller's wish `want` at the
        same clamp for the saturation window; the torque in force `sent` (what the drives apply, so
        a wish the slew limit smooths away does not count) reversing beyond ±fraction of the
        clamp `oscillation_reversals` times within the oscillation window."""
        k = self._k
        self._k = k + 1
        w0, w1 = self._watch
        return w0.check(k, e0, want0, sent0) or w1.check(k, e1, want1, sent1)

    def check_heartbeat(self, node: int, age_s: float) -> Trip | None:
        if age_s > self.heartbeat_timeout:
            return Trip(TRIP_HEARTBEAT, f"node {node}: no heartbeat for {age_s * 1e3:.0f} ms")
        return None

    def check_overruns(self, consecutive: int) -> Trip | None:
        if consecutive >= self.overruns_trip:
            return Trip(TRIP_OVERRUNS, f"{consecutive} consecutive overruns")
        return None
