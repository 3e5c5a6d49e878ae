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

from configs import Config
from configs.schema import SafetyConfig
from drivers.cia402 import Cia402State
from drivers.hardware import JointState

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
TRIP_BUS_DOWN = "bus_down"  # the interface went down or away, the socket closed, sends fail for a period
TRIP_TRACKING = "tracking_error"
TRIP_SATURATED = "torque_saturated"
TRIP_OSCILLATION = "oscillation"


@dataclass(frozen=True)
class Trip:
    """Why a run must stop: the event kind and a one-line detail."""

    kind: str
    detail: str


@dataclass(frozen=True)
class SafetyLimits:
    """What the safety checks are told, gathered once from four sections where the run is
    assembled: the monitor's own section (safety.*), the joints' position window (its margin
    applied) and speed limits, the loop's period and trip counts, the drives' heartbeat
    timeout."""

    safety: SafetyConfig
    low_rad: tuple[float, float]   # the joints' position window, narrowed by the margin
    high_rad: tuple[float, float]
    speed_rad_s: tuple[float, float]
    period_s: float
    missed_frames_trip: int        # loop.*: cycles in a row without an encoder frame, overruns
    overruns_trip: int
    heartbeat_timeout_s: float     # protocol.heartbeat_timeout_ms

    @classmethod
    def of(cls, config: Config) -> SafetyLimits:
        margin = config.safety.position_margin_rad
        j1, j2 = config.joints
        return cls(config.safety,
                   (j1.position_limit_rad[0] + margin, j2.position_limit_rad[0] + margin),
                   (j1.position_limit_rad[1] - margin, j2.position_limit_rad[1] - margin),
                   (j1.speed_limit_rad_s, j2.speed_limit_rad_s),
                   config.loop.period_s, config.loop.missed_frames_trip, config.loop.overruns_trip,
                   config.protocol.heartbeat_timeout_ms * 1e-3)


class TorqueShaper:
    """Clamp to the safety limit and limit the change per cycle (slew)."""

    def __init__(self, limit_nm: list[float], slew_nm: list[float]) -> None:
        self.limit = (float(limit_nm[0]), float(limit_nm[1]))
        self.slew = (float(slew_nm[0]), float(slew_nm[1]))

    def shape(self, want: float, last: float, joint: int) -> float:
        """The torque to send for joint `joint` given the controller's wish and the last sent."""
        if want != want:  # NaN: hold nothing, send nothing
            return 0.0
        # min(limit, max(-limit, want)), then min(last + slew, max(last - slew, that)),
        # written as the comparisons the builtins make (a third of their cost, same floats)
        limit = self.limit[joint]
        if not want > -limit:
            want = -limit
        if not want < limit:
            want = limit
        bound = last - self.slew[joint]
        if not want > bound:
            want = bound
        bound = last + self.slew[joint]
        return want if want < bound else bound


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

    `check_joint` runs per joint and cycle (which samples to believe is the hardware
    interface's call, drivers.encoder_gate: persistent trouble trips through the missed-frame
    counter); `check_drives` turns what the hardware reports of the drives into trips;
    `check_control` runs once per control cycle after the controller step; `reset_control`
    starts it afresh.
    """

    def __init__(self, limits: SafetyLimits) -> None:
        safety = limits.safety
        self.low = list(limits.low_rad)
        self.high = list(limits.high_rad)
        self.speed = list(limits.speed_rad_s)
        self.period = limits.period_s
        self.missed_trip = limits.missed_frames_trip
        self.overruns_trip = limits.overruns_trip
        self.heartbeat_timeout = limits.heartbeat_timeout_s
        # windows in seconds in the config (validated >= one period), in cycles here
        saturation = round(safety.saturation_trip_s / self.period)
        window = round(safety.oscillation_window_s / self.period)
        fraction = safety.oscillation_torque_fraction
        self._watch = tuple(
            _ControlWatch(j, bound, clamp, saturation, fraction * clamp, safety.oscillation_reversals,
                          window, self.period)
            for j, (bound, clamp) in enumerate(
                zip(safety.tracking_error_trip_rad, safety.torque_limit_nm, strict=True))
        )
        self._k = 0
        w0, w1 = self._watch
        # check_output's steady cycle: per joint |e| within its bound, the wish inside ±clamp,
        # the torque in force inside ±swing (then a watch only clears its saturation count)
        self._steady = (w0.bound, w1.bound, w0.clamp, w1.clamp, w0.swing, w1.swing)

    def pose_in_limits(self, q: list[float] | tuple[float, ...]) -> Trip | None:
        for j in range(2):
            if not self.low[j] <= q[j] <= self.high[j]:
                return Trip(
                    TRIP_POSITION,
                    f"joint {j + 1} at {q[j]:.4f} rad outside [{self.low[j]:.4f}, {self.high[j]:.4f}]",
                )
        return None

    def check_sensed(self, q0: float, q1: float, hw: JointState, wanted: Cia402State) -> Trip | None:
        """check_joint of both joints, then check_drives: what the cycle's read says, in one
        call. The steady cycle is only the comparisons, all of them passing; where any fails
        (or is NaN) the checks above run in their order and name the trip."""
        missed, dq, low, high, speed = hw.missed, hw.dq, self.low, self.high, self.speed
        state, fresh, age, timeout = hw.drive_state, hw.fresh, hw.heartbeat_age, self.heartbeat_timeout
        if (missed[0] < self.missed_trip and missed[1] < self.missed_trip
                and low[0] <= q0 <= high[0] and low[1] <= q1 <= high[1]
                and abs(dq[0]) <= speed[0] and abs(dq[1]) <= speed[1]
                and hw.bus_down is None and not hw.bus_off and hw.emcy is None
                and (state[0] == wanted or not fresh[0]) and (state[1] == wanted or not fresh[1])
                and age[0] <= timeout and age[1] <= timeout):
            return None
        return (self.check_joint(0, q0, dq[0], missed[0]) or self.check_joint(1, q1, dq[1], missed[1])
                or self.check_drives(hw, wanted))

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

    def check_output(self, tau0: float, tau1: float, e0: float, e1: float,
                     sent0: float, sent1: float) -> Trip | None:
        """check_torque, then check_control: what the controller asked for, in one call. The
        steady cycle is only comparisons (a joint whose wish is inside its clamp and whose
        torque in force is inside ±swing can trip nothing but the tracking error); anything
        else goes through the watches, which name the trip."""
        if tau0 - tau0 == 0.0 and tau1 - tau1 == 0.0:  # both finite (inf - inf and NaN are NaN)
            bound0, bound1, clamp0, clamp1, swing0, swing1 = self._steady
            if (-bound0 <= e0 <= bound0 and -bound1 <= e1 <= bound1
                    and -clamp0 < tau0 < clamp0 and -clamp1 < tau1 < clamp1
                    and -swing0 < sent0 < swing0 and -swing1 < sent1 < swing1):
                self._k += 1
                w0, w1 = self._watch
                w0.saturated = w1.saturated = 0
                return None
            return self.check_control(e0, e1, tau0, tau1, sent0, sent1)
        return self.check_torque(tau0, tau1)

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

    def check_drives(self, hw: JointState, wanted: Cia402State) -> Trip | None:
        """This cycle's facts about the drives: the bus gone, bus-off, an EMCY reporting an error, a drive
        whose accepted frame shows another CiA 402 state than `wanted` (fault, or disabled),
        a drive heartbeat older than the timeout."""
        if hw.bus_down is not None:
            return Trip(TRIP_BUS_DOWN, hw.bus_down)
        if hw.bus_off:
            return Trip(TRIP_BUS_OFF, "CAN controller reported bus-off")
        if hw.emcy is not None:
            node, code, register = hw.emcy
            return Trip(TRIP_EMCY, f"node {node}: EMCY 0x{code:04X}, error register 0x{register:02X}")
        for i in (0, 1):
            state = hw.drive_state[i]
            if hw.fresh[i] and state != wanted:
                kind = TRIP_DRIVE_FAULT if state == Cia402State.FAULT else TRIP_DRIVE_DISABLED
                return Trip(kind, f"node {hw.nodes[i]}: drive in '{state.label}'")
            trip = self.check_heartbeat(hw.nodes[i], hw.heartbeat_age[i])
            if trip is not None:
                return trip
        return None

    def check_heartbeat(self, node: int, age_s: float) -> Trip | None:
        if age_s > self.heartbeat_timeout:
            return Trip(TRIP_HEARTBEAT, f"node {node}: no heartbeat for {age_s * 1e3:.0f} ms")
        return None

    def check_overruns(self, consecutive: int) -> Trip | None:
        if consecutive >= self.overruns_trip:
            return Trip(TRIP_OVERRUNS, f"{consecutive} consecutive overruns")
        return None
