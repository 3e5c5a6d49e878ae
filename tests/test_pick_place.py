"""`trajectory.kind: pick_place`: the reference, its schedule, the plant's gripper and the
config's checks, with numbers."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import configs
from configs.schema import MIN_JERK_PEAK_ACCEL, MIN_JERK_PEAK_SPEED
from controller.kinematics import inverse
from controller.trajectory import JointReference
from drivers.sr800sim.plant import SR800Plant
from numeric.pick_place import Schedule, fraction, min_jerk

HIL = str(Path(sys.executable).with_name("hil"))
PP = ["trajectory.kind=pick_place"]


def load(*sets: str) -> configs.Config:
    return configs.load(None, [*PP, *sets])


def boundaries(c: configs.Config) -> list[float]:
    """Where the lap's segments meet: dwell → move → dwell → move → next lap."""
    d, t, p = c.trajectory.pick_place.dwell_s, c.trajectory.move_s(), c.trajectory.period_s
    return [d, d + t, 2 * d + t, p, p + d]


def test_min_jerk_is_the_approach_quintic_with_its_end_conditions():
    assert (min_jerk(0.0), min_jerk(0.5), min_jerk(1.0)) == (0.0, 0.5, 1.0)
    h = 1e-5
    for u in (0.0, 1.0):   # speed and acceleration vanish at both ends
        assert abs(min_jerk(u + h) - 2 * min_jerk(u) + min_jerk(u - h)) / h**2 < 1e-3


def test_reference_is_continuous_in_position_speed_and_acceleration_at_every_boundary():
    c = load()
    ref = JointReference.of(c)
    distance = 0.6
    for tb in boundaries(c):
        p = np.array([ref.xy(tb + k * 1e-3) for k in (-2, -1, 0, 1, 2)])
        assert np.hypot(*(p[3] - p[1])) < 1e-9                        # position: no step
        speed = np.hypot(*(p[3] - p[1]).T) / 2e-3
        accel = np.abs(p[4] - 2 * p[2] + p[0]).max() / (2e-3) ** 2
        assert speed < 1e-6 * distance and accel < 1e-3               # at rest, not accelerating
    # and far from a boundary the move is well under way
    mid = c.trajectory.pick_place.dwell_s + c.trajectory.move_s() / 2
    assert ref.xy(mid) == pytest.approx((0.0, 0.45), abs=1e-12)


def test_peak_speed_and_acceleration_are_the_closed_forms():
    c = load("trajectory.period_s=4.0")
    ref, d, t_move = JointReference.of(c), c.trajectory.pick_place.dwell_s, c.trajectory.move_s()
    h = 1e-4
    t = d + np.arange(0.0, t_move + h / 2, h)
    xy = np.array([ref.xy(float(x)) for x in t])
    v = np.hypot(*np.diff(xy, axis=0).T) / h
    a = np.abs(np.diff(xy[:, 0], 2)) / h**2
    distance = 0.6
    assert v.max() == pytest.approx(MIN_JERK_PEAK_SPEED * distance / t_move, rel=1e-6)
    assert a.max() == pytest.approx(MIN_JERK_PEAK_ACCEL * distance / t_move**2, rel=1e-4)
    assert (MIN_JERK_PEAK_SPEED, round(MIN_JERK_PEAK_ACCEL, 4)) == (1.875, 5.7735)


def test_dwells_stand_exactly_still_at_the_two_places():
    c = load()
    ref, d, p = JointReference.of(c), c.trajectory.pick_place.dwell_s, c.trajectory.period_s
    t_move = c.trajectory.move_s()
    for lap in range(3):
        for k in range(500):
            t = lap * p + k * 1e-3
            assert ref.xy(t) == (0.30, 0.45)
            assert ref.xy(t + d + t_move) == (-0.30, 0.45)


def test_every_point_of_the_lap_is_reachable_and_the_mid_pose_is_halfway():
    c = load()
    ref = JointReference.of(c)
    for t in np.linspace(0.0, c.trajectory.period_s, 2001):
        inverse(*ref.xy(float(t)), 0.45, 0.35, 1)
    assert c.trajectory.mid_point() == (0.0, 0.45)
    assert configs.load().trajectory.mid_point() == (0.0, 0.55)   # the ellipse's centre_m


def test_fill_starts_at_rest_at_the_pick_place_when_there_is_no_approach():
    c = load("trajectory.approach_s=0")
    ref = JointReference.of(c)
    refs = np.zeros((3, 2))
    q, qn, xy = refs   # the rows fill writes: q_ref(k), q_ref(k+1), the Cartesian reference
    ref.start(np.zeros(2))
    assert ref.fill(0, refs) is False
    assert tuple(xy) == (0.30, 0.45) and tuple(q) == tuple(qn) == inverse(0.30, 0.45, 0.45, 0.35, 1)


# --- the schedule and the plant's gripper ------------------------------------------------------


def test_schedule_grips_grip_s_after_each_arrival_from_the_first_lap_after_the_approach():
    s = Schedule.of(load().trajectory)                 # lap 10 s, dwell 0.5, move 4.5, approach 2
    assert [s.grip(e) for e in range(4)] == [(10.15, True), (15.15, False), (20.15, True), (25.15, False)]
    early = Schedule.of(load("trajectory.approach_s=0").trajectory)
    assert early.grip(0) == (0.15, True) and early.grip(1) == (5.15, False)
    m = s.move(3)                                      # lap 1's move back to the pick place
    assert (m.start_s, m.end_s, m.dwell_end_s) == (15.5, 20.0, 20.5)
    assert (m.origin, m.target) == ((-0.3, 0.45), (0.3, 0.45))


def payloads(c: configs.Config, seconds: float) -> list[tuple[float, float]]:
    """(robot time, payload) at each change of the plant's payload, zero torque."""
    p = SR800Plant.of(c)
    seen = [(0.0, p.payload_kg)]
    for _ in range(round(seconds / p.period_s)):
        p.step(np.zeros(2))
        if p.payload_kg != seen[-1][1]:
            seen.append((round(p.t, 6), p.payload_kg))
    return seen


def test_plant_picks_the_part_up_and_puts_it_down_by_itself():
    assert payloads(load(), 26.0) == [(0.0, 1.0), (10.151, 5.0), (15.151, 1.0), (20.151, 5.0), (25.151, 1.0)]
    assert payloads(configs.load(), 26.0) == [(0.0, 1.0)]             # the ellipse grips nothing


def test_payload_change_still_works_beside_the_gripper():
    c = load("plant.payload_change=[{at_s: 12.0, payload_kg: 2.0}]", "plant.part_kg=3.0")
    assert payloads(c, 21.0) == [(0.0, 1.0), (10.151, 4.0), (12.001, 5.0), (15.151, 2.0), (20.151, 5.0)]


def momentum(p: SR800Plant) -> tuple[float, float]:
    m11, m12, m22 = p.mass_matrix(float(p.q[1]))
    v1, v2 = float(p.dq[0]), float(p.dq[1])
    return m11 * v1 + m12 * v2, m12 * v1 + m22 * v2


def test_gripping_on_the_move_conserves_momentum():
    c = load("trajectory.approach_s=0", "plant.scale.viscous=0", "plant.scale.coulomb=0")
    p = SR800Plant.of(c)
    p.dq[:] = (0.2, -0.1)
    while p.t < 0.1498:                            # grip at 0.15: step up to just before it
        p.step(np.zeros(2), 1e-4)
    before, speed = momentum(p), float(p.dq[0])
    while p.payload_kg == 1.0:
        p.step(np.zeros(2), 1e-4)
    assert p.payload_kg == 5.0 and p.t < 0.1504
    assert momentum(p) == pytest.approx(before, rel=1e-3)
    assert abs(float(p.dq[0])) < 0.8 * abs(speed)  # the heavier arm is slower


# --- the config's checks -----------------------------------------------------------------------

REFUSED = [
    (["trajectory.period_s=3"], "trajectory.period_s", "at least 3.632 s"),
    (["trajectory.pick_place.max_speed_m_s=0.1"], "trajectory.period_s", "at least 23.5 s"),
    (["trajectory.pick_place.grip_s=0.5"], "trajectory.pick_place.grip_s", "shorter than"),
    (["trajectory.pick_place.pick_m=[0.9, 0.0]"], "trajectory.pick_place.pick_m", "out of reach"),
    (["trajectory.pick_place.place_m=[0.05, 0.0]"], "trajectory.pick_place.place_m", "out of reach"),
    (["trajectory.pick_place.pick_m=[0.3, 0.05]", "trajectory.pick_place.place_m=[-0.3, 0.05]"],
     "trajectory.pick_place.place_m", "passes within 0.1 m of the base"),
    (["trajectory.pick_place.place_m=[0.3, 0.45]"], "trajectory.pick_place.place_m", "must differ"),
    (["trajectory.pick_place.dwell_s=0"], "trajectory.pick_place.dwell_s", "must be in (0"),
]


@pytest.mark.parametrize(("sets", "key", "problem"), REFUSED)
def test_each_refusal_is_one_line_naming_the_key(sets, key, problem):
    with pytest.raises(configs.ConfigError) as err:
        load(*sets)
    line = str(err.value)
    assert "\n" not in line and f"config key {key!r}" in line and problem in line, line


@pytest.mark.parametrize(("sets", "key", "problem"), [REFUSED[0], REFUSED[3]])
def test_the_cli_refuses_with_exit_2(sets, key, problem, tmp_path):
    args = [a for s in [*PP, *sets] for a in ("--set", s)]
    r = subprocess.run([HIL, "run", "--no-progress", *args, "--log", str(tmp_path / "x.mcap")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert key in r.stderr and problem in r.stderr and not (tmp_path / "x.mcap").exists()


PLACE = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))


@given(PLACE, PLACE, st.floats(0.1, 40.0), st.floats(0.01, 3.0), st.floats(0.0, 3.0))
@settings(max_examples=60)
def test_any_places_and_times_are_refused_in_one_line_or_give_a_lap_within_the_limits(
        pick, place, period, dwell, grip):
    sets = [f"trajectory.pick_place.pick_m=[{pick[0]!r}, {pick[1]!r}]",
            f"trajectory.pick_place.place_m=[{place[0]!r}, {place[1]!r}]",
            f"trajectory.period_s={period!r}", f"trajectory.pick_place.dwell_s={dwell!r}",
            f"trajectory.pick_place.grip_s={grip!r}"]
    try:
        c = load(*sets)
    except configs.ConfigError as err:
        line = str(err)
        assert "\n" not in line and ("'trajectory.period_s'" in line or "'trajectory.pick_place." in line)
        return
    ref = JointReference.of(c)                       # every point reachable (the constructor checks)
    pp, t_move = c.trajectory.pick_place, c.trajectory.move_s()
    distance = math.dist(pick, place)
    assert grip < dwell and t_move > 0
    assert MIN_JERK_PEAK_SPEED * distance / t_move <= pp.max_speed_m_s * (1 + 1e-9)
    assert MIN_JERK_PEAK_ACCEL * distance / t_move**2 <= pp.max_accel_m_s2 * (1 + 1e-9)
    assert ref.xy(0.0) == pytest.approx(pick) and ref.xy(dwell + t_move) == pytest.approx(place)
    assert 0.0 <= fraction(period * 0.37, period, dwell, t_move) <= 1.0
