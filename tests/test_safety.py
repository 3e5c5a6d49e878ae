"""hil/runtime/safety.py: torque shaping and safety checks (pure)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from configs import load as load_config
from drivers.cia402 import Cia402State
from drivers.hardware import JointState
from hil.runtime.safety import (
    TRIP_ENCODER_TIMEOUT,
    TRIP_HEARTBEAT,
    TRIP_OSCILLATION,
    TRIP_OVERRUNS,
    TRIP_POSITION,
    TRIP_SATURATED,
    TRIP_SPEED,
    TRIP_TRACKING,
    SafetyLimits,
    SafetyMonitor,
    TorqueShaper,
    Trip,
)

CONFIG = load_config()
CLAMP = CONFIG.safety.torque_limit_nm
SATURATION_CYCLES = 250    # safety.saturation_trip_s = 0.25 s at 1 ms
SWING = [0.5 * c for c in CLAMP]


@given(
    want=st.floats(allow_nan=True, allow_infinity=True),
    last=st.floats(min_value=-100, max_value=100),
)
def test_shaped_torque_is_clamped_and_slew_limited(want, last):
    shaper = TorqueShaper([100.0, 50.0], [5.0, 2.5])
    out = shaper.shape(want, last, 0)
    assert math.isfinite(out)
    assert -100.0 <= out <= 100.0
    if not math.isnan(want):
        assert abs(out - last) <= 5.0 + 1e-12 or abs(out) == 100.0


def test_slew_reaches_target_in_the_expected_number_of_cycles():
    shaper = TorqueShaper([100.0, 50.0], [5.0, 2.5])
    last, cycles = 0.0, 0
    while last != 40.0:
        last = shaper.shape(40.0, last, 0)
        cycles += 1
    assert cycles == 8


def test_monitor_trips():
    m = SafetyMonitor(SafetyLimits.of(CONFIG))
    assert m.check_joint(0, 0.0, 0.0, 0) is None
    assert m.check_joint(0, 3.0, 0.0, 0).kind == TRIP_POSITION
    assert m.check_joint(1, 0.0, 3.5, 0).kind == TRIP_SPEED
    assert m.check_joint(1, 0.0, 0.0, CONFIG.loop.missed_frames_trip).kind == TRIP_ENCODER_TIMEOUT
    assert m.check_joint(1, 0.0, 0.0, CONFIG.loop.missed_frames_trip - 1) is None
    assert m.check_heartbeat(1, 0.301).kind == TRIP_HEARTBEAT
    assert m.check_heartbeat(1, 0.1) is None
    assert m.check_overruns(10).kind == TRIP_OVERRUNS
    assert m.check_torque(float("nan"), 0.0) is not None


# --- check_control: tracking error, torque held at the clamp, oscillation ----------------------


def monitor(*sets: str) -> SafetyMonitor:
    m = SafetyMonitor(SafetyLimits.of(load_config(sets=list(sets))))
    m.reset_control()
    return m


def first_trip(m: SafetyMonitor, cycles) -> tuple[int, Trip] | None:
    """(cycle, trip) of the first trip over an iterable of (e0, e1, want0, want1, sent0, sent1)."""
    for k, args in enumerate(cycles):
        trip = m.check_control(*args)
        if trip is not None:
            return k, trip
    return None


def test_tracking_error_trips_on_the_first_cycle_beyond_the_bound_either_sign_and_joint():
    bound = CONFIG.safety.tracking_error_trip_rad
    assert bound == (0.02, 0.02)
    at_bound = [(0.02, -0.02, 0.0, 0.0, 0.0, 0.0)] * 5000
    assert first_trip(monitor(), at_bound) is None           # at the bound is not beyond it
    beyond = 0.02 + 1e-9
    k, trip = first_trip(monitor(), [*at_bound[:100], (0.0, -beyond, 0, 0, 0, 0)])
    assert (k, trip.kind) == (100, TRIP_TRACKING) and trip.detail.startswith("joint 2:")
    k, trip = first_trip(monitor(), [(0.0, 0.0, 0, 0, 0, 0)] * 7 + [(beyond, 0.0, 0, 0, 0, 0)])
    assert (k, trip.kind) == (7, TRIP_TRACKING) and trip.detail.startswith("joint 1:")
    off = monitor("safety.tracking_error_trip_rad=[.inf, .inf]")
    assert first_trip(off, [(1e3, -1e3, 0, 0, 0, 0)]) is None


def test_saturation_trips_on_the_250th_consecutive_cycle_at_the_clamp():
    held = [(0.0, 0.0, CLAMP[0], 0.0, 0.0, 0.0)] * 1000
    k, trip = first_trip(monitor(), held)
    assert (k, trip.kind) == (SATURATION_CYCLES - 1, TRIP_SATURATED)
    assert trip.detail == "joint 1: torque at the +100 N·m clamp for 0.250 s (blocked or stalled)"
    k, trip = first_trip(monitor(), [(0.0, 0.0, 0.0, -CLAMP[1], 0.0, 0.0)] * 1000)  # either sign, joint 2
    assert (k, trip.kind) == (SATURATION_CYCLES - 1, TRIP_SATURATED)
    assert trip.detail.startswith("joint 2: torque at the -50 N·m clamp")
    beyond = [(0.0, 0.0, 1e6, 0.0, 0.0, 0.0)] * 1000                                # a wish beyond it too
    assert first_trip(monitor(), beyond)[0] == SATURATION_CYCLES - 1


def test_saturation_just_short_of_the_window_or_just_inside_the_clamp_never_trips():
    just_short = [(0.0, 0.0, CLAMP[0], 0.0, 0.0, 0.0)] * (SATURATION_CYCLES - 1)
    inside = [(0.0, 0.0, CLAMP[0] * (1 - 1e-12), 0.0, 0.0, 0.0)]
    assert first_trip(monitor(), (just_short + inside) * 40) is None   # one cycle off resets the count
    assert first_trip(monitor(), inside * 10_000) is None
    alternating = [(0.0, 0.0, CLAMP[0], 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, CLAMP[1], 0.0, 0.0)]
    assert first_trip(monitor(), alternating * 1000) is None           # each joint counts its own cycles
    # from one clamp to the other is a swing (the oscillation trip's business), not a stall
    bang_bang = [(0.0, 0.0, CLAMP[0], 0.0, 0.0, 0.0)] * 200 + [(0.0, 0.0, -CLAMP[0], 0.0, 0.0, 0.0)] * 200
    assert first_trip(monitor(), bang_bang * 20) is None


def square_wave(half_period: int, amplitude: float, cycles: int, joint: int = 0):
    """The torque in force swinging between ±amplitude every half_period cycles (from + at k = 0)."""
    for k in range(cycles):
        sent = amplitude if (k // half_period) % 2 == 0 else -amplitude
        yield (0.0, 0.0, 0.0, 0.0, sent, 0.0) if joint == 0 else (0.0, 0.0, 0.0, 0.0, 0.0, sent)


def test_a_5_hz_bang_bang_at_the_clamp_trips_at_its_sixth_reversal():
    # reversals at k = 100, 200, ...; the sixth, 500 cycles after the first, is inside the 1 s window
    k, trip = first_trip(monitor(), square_wave(100, CLAMP[0], 5000))
    assert (k, trip.kind) == (600, TRIP_OSCILLATION)
    assert trip.detail == "joint 1: 6 torque reversals beyond ±50 N·m in 0.500 s: sustained oscillation"
    k, trip = first_trip(monitor(), square_wave(100, CLAMP[1], 5000, joint=1))
    assert (k, trip.kind) == (600, TRIP_OSCILLATION) and trip.detail.startswith("joint 2:")


def test_oscillation_just_under_the_thresholds_never_trips():
    # six reversals exactly one window apart (a 2.5 Hz swing) are not within the window ...
    assert first_trip(monitor(), square_wave(200, CLAMP[0], 20_000)) is None
    # ... one cycle faster they are: the sixth reversal, at 6 * 199
    assert first_trip(monitor(), square_wave(199, CLAMP[0], 20_000))[0] == 6 * 199
    # a fast swing just inside ±fraction·clamp is no reversal; at exactly ±fraction·clamp it is
    assert first_trip(monitor(), square_wave(10, SWING[0] * (1 - 1e-12), 20_000)) is None
    assert first_trip(monitor(), square_wave(10, SWING[0], 20_000))[0] == 60
    # five reversals (+ to −), a rest as long as the window, five more (− to +), ...: never six
    # in a window (the rest keeps the side it ended on, so each burst starts on that side)
    rest = [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)] * 1000
    burst = list(square_wave(10, CLAMP[0], 60))
    assert first_trip(monitor(), (burst + rest + list(square_wave(10, -CLAMP[0], 60)) + rest) * 10) is None
    # a burst ending on − and one starting on + 900 cycles later: that first swing is the sixth reversal
    assert first_trip(monitor(), burst + rest[:900] + burst)[0] == 60 + 900


def test_hysteresis_a_swing_back_to_the_same_side_is_no_reversal():
    levels = (CLAMP[0], 0.0, SWING[0] * 0.99, -SWING[0] * 0.99)
    up_down = [(0.0, 0.0, 0.0, 0.0, v, 0.0) for v in levels] * 5000
    assert first_trip(monitor(), up_down) is None


def test_the_oscillation_window_and_count_come_from_the_config():
    m = monitor("safety.oscillation_reversals=3", "safety.oscillation_window_s=0.05",
                "safety.oscillation_torque_fraction=1")
    assert first_trip(m, square_wave(26, CLAMP[0], 1000)) is None   # 2 × 26 = 52 cycles > 50
    m = monitor("safety.oscillation_reversals=3", "safety.oscillation_window_s=0.05",
                "safety.oscillation_torque_fraction=1")
    assert first_trip(m, square_wave(24, CLAMP[0], 1000))[0] == 3 * 24


def test_reset_control_forgets_the_history():
    m = monitor()
    assert first_trip(m, square_wave(100, CLAMP[0], 550)) is None    # five reversals
    assert first_trip(m, [(0.0, 0.0, CLAMP[0], 0.0, 0.0, 0.0)] * (SATURATION_CYCLES - 1)) is None
    m.reset_control()
    # after the reset: no earlier reversal counts, nor the earlier cycles at the clamp
    assert first_trip(m, [(0.0, 0.0, CLAMP[0], 0.0, -CLAMP[0], 0.0)] * (SATURATION_CYCLES - 1)) is None
    m.reset_control()
    k, trip = first_trip(m, square_wave(100, CLAMP[0], 5000))
    assert (k, trip.kind) == (600, TRIP_OSCILLATION)                # the same cycle as a fresh monitor


def reference_oscillation_trip(sent: list[float], swing: float, reversals: int, window: int) -> int | None:
    """The definition, written out naively: the first cycle at which the reversals seen in the
    last `window` cycles number `reversals`."""
    side, seen = 0, []
    for k, v in enumerate(sent):
        now = 1 if v >= swing else (-1 if v <= -swing else 0)
        if now and now != side:
            if side:
                seen.append(k)
                if sum(1 for r in seen if r > k - window) >= reversals:
                    return k
            side = now
    return None


@settings(max_examples=200)
@given(
    st.lists(st.sampled_from([-1.0, -0.6, -0.5, -0.3, 0.0, 0.3, 0.5, 0.6, 1.0]), max_size=400),
    st.integers(2, 8),
    st.integers(0, 60),
)
def test_oscillation_trips_exactly_where_the_naive_definition_does(levels, reversals, extra):
    window = reversals + extra  # in cycles; the config allows at most one reversal per cycle
    m = monitor(f"safety.oscillation_reversals={reversals}", f"safety.oscillation_window_s={window / 1000}")
    sent = [CLAMP[1] * v for v in levels]
    found = first_trip(m, [(0.0, 0.0, 0.0, 0.0, 0.0, v) for v in sent])
    expected = reference_oscillation_trip(sent, SWING[1], reversals, window)
    assert (found[0] if found else None) == expected
    assert found is None or found[1].kind == TRIP_OSCILLATION


_FLOATS = st.floats(allow_nan=True, allow_infinity=True)
_STATES = st.sampled_from(list(Cia402State))


@settings(max_examples=400, deadline=None)
@given(q=st.tuples(_FLOATS, _FLOATS), dq=st.tuples(_FLOATS, _FLOATS),
       missed=st.tuples(st.integers(0, 10), st.integers(0, 10)), states=st.tuples(_STATES, _STATES),
       fresh=st.tuples(st.booleans(), st.booleans()), ages=st.tuples(_FLOATS, _FLOATS),
       bus_off=st.booleans(), bus_down=st.sampled_from([None, "gone"]),
       emcy=st.sampled_from([None, (1, 0x7120, 0x21)]))
def test_the_fused_sensed_check_is_the_detailed_checks_in_their_order(q, dq, missed, states, fresh, ages,
                                                                      bus_off, bus_down, emcy):
    """check_sensed = check_joint(0) or check_joint(1) or check_drives, whatever the read says:
    the same trip (kind and message) or none."""
    m = SafetyMonitor(SafetyLimits.of(CONFIG))
    hw = JointState((1, 2))
    hw.dq[:], hw.missed[:], hw.drive_state[:], hw.fresh[:] = dq, missed, states, fresh
    hw.heartbeat_age[:], hw.bus_off, hw.bus_down, hw.emcy = ages, bus_off, bus_down, emcy
    want = Cia402State.OPERATION_ENABLED
    detailed = (m.check_joint(0, q[0], dq[0], missed[0]) or m.check_joint(1, q[1], dq[1], missed[1])
                or m.check_drives(hw, want))
    assert m.check_sensed(q[0], q[1], hw, want) == detailed


@settings(max_examples=300, deadline=None)
@given(cycles=st.lists(st.tuples(_FLOATS, _FLOATS, st.floats(-0.03, 0.03), st.floats(-0.03, 0.03),
                                 st.floats(-200, 200), st.floats(-200, 200)), min_size=1, max_size=40))
def test_the_fused_output_check_is_check_torque_then_check_control(cycles):
    """check_output over a run of cycles trips where check_torque, then check_control, does
    (two monitors fed the same cycles: the control watch has state)."""
    fused, detailed = SafetyMonitor(SafetyLimits.of(CONFIG)), SafetyMonitor(SafetyLimits.of(CONFIG))
    for tau0, tau1, e0, e1, sent0, sent1 in cycles:
        want = detailed.check_torque(tau0, tau1) or detailed.check_control(e0, e1, tau0, tau1, sent0, sent1)
        got = fused.check_output(tau0, tau1, e0, e1, sent0, sent1)
        assert got == want
        if got is not None:
            break
