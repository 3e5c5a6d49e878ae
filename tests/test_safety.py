"""Torque shaping and safety checks (pure)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from hil.config import load_config
from hil.safety import (
    TRIP_ENCODER_TIMEOUT,
    TRIP_HEARTBEAT,
    TRIP_OVERRUNS,
    TRIP_POSITION,
    TRIP_SPEED,
    SafetyMonitor,
    TorqueShaper,
)

CONFIG = load_config()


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
    m = SafetyMonitor(CONFIG)
    assert m.check_joint(0, 0.0, 0.0, 0) is None
    assert m.check_joint(0, 3.0, 0.0, 0).kind == TRIP_POSITION
    assert m.check_joint(1, 0.0, 3.5, 0).kind == TRIP_SPEED
    assert m.check_joint(1, 0.0, 0.0, CONFIG["loop"]["missed_frames_trip"]).kind == TRIP_ENCODER_TIMEOUT
    assert m.check_joint(1, 0.0, 0.0, CONFIG["loop"]["missed_frames_trip"] - 1) is None
    assert m.check_heartbeat(1, 0.301).kind == TRIP_HEARTBEAT
    assert m.check_heartbeat(1, 0.1) is None
    assert m.check_overruns(10).kind == TRIP_OVERRUNS
    assert m.check_torque(float("nan"), 0.0) is not None


def test_glitch_rejected_but_real_motion_accepted():
    m = SafetyMonitor(CONFIG)
    assert m.reading_ok(1.0 + 0.003, 1.0)       # 3 rad/s
    assert not m.reading_ok(1.0 + 0.2, 1.0)     # 200 rad/s: a glitch
    assert not m.reading_ok(float("nan"), 1.0)


def test_plausible_step_grows_with_the_periods_since_the_last_sample():
    m = SafetyMonitor(CONFIG)
    step = CONFIG["safety"]["absurd_speed_rad_s"] * CONFIG["loop"]["period_s"]
    assert not m.reading_ok(1.0 + 1.5 * step, 1.0, periods=1)
    assert m.reading_ok(1.0 + 1.5 * step, 1.0, periods=2)
    assert not m.frame_ok(0x1234, 1.0, 1.0)          # no CiA 402 state: garbage
    assert m.frame_ok(0x0627, 1.0, 1.0)              # operation enabled, vendor bits set
