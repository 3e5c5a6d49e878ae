"""controller/governor.py, the recovery governor: exact arithmetic alone, and in the closed loop
the jolts it exists for, a payload picked up at moments the one-step law alone cannot take."""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_loop import config, run
from hypothesis import given
from hypothesis import strategies as st

from controller.governor import RecoveryGovernor

T0 = 1e-3
FRESH = np.zeros(2, dtype=np.int64)
# 1 → 5 kg at 13.688 s of robot time, 1 → 4.5 kg at 17.088 s: the two pick-ups that tripped the
# law without the governor (issue 26), in the harness's clock (hil run's at_s 13.7 and 17.1)
PICK_13 = "plant.payload_change=[{at_s: 13.688, payload_kg: 5}]"
PICK_17 = "plant.payload_change=[{at_s: 17.088, payload_kg: 4.5}]"
OFF = "controller.dtsmnac.recovery_band=[.inf, .inf]"


def governor(band: float = 1e-3, hz: float = 20.0, limit: float = 0.5) -> RecoveryGovernor:
    return RecoveryGovernor((band, band), (limit, limit), hz, T0)


def test_off_it_hands_the_law_the_reference_itself() -> None:
    g = governor(band=math.inf)
    q, r, rn = np.array([1.0, 2.0]), np.array([0.5, 0.5]), np.array([0.6, 0.6])
    assert not g.enabled
    out, out_next = g.references(q, r, rn, FRESH)
    assert out is r and out_next is rn


@given(e=st.floats(-0.05, 0.05), band=st.floats(1e-5, 1e-2))
def test_an_error_beyond_the_band_moves_the_reference_to_the_bands_edge(e: float, band: float) -> None:
    g = governor(band=band)
    q, r, rn = np.array([e, -e]), np.zeros(2), np.zeros(2)
    out, _ = g.references(q, r, rn, FRESH)
    if abs(e) <= band:   # inside: exactly the reference
        assert out.tolist() == [0.0, 0.0] and g.interventions == 0
    else:                # outside: the law sees exactly the band
        assert q[0] - out[0] == pytest.approx(math.copysign(band, e), abs=1e-15)
        assert q[1] - out[1] == pytest.approx(-math.copysign(band, e), abs=1e-15)
        assert g.interventions == 2


def test_the_offset_then_decays_as_the_critically_damped_pair() -> None:
    """After one intervention (e = 5 mrad, band 1 mrad: d = 4 mrad, no speed), with the arm
    following the governed reference, d(t) = d0 e^{−ωt}(1 + ωt) exactly."""
    hz, d0 = 20.0, 4e-3
    g = governor(hz=hz)
    zero = np.zeros(2)
    g.references(np.array([5e-3, 0.0]), zero, zero, FRESH)
    assert g.offset[0] == pytest.approx(d0, abs=1e-18)
    w = 2 * math.pi * hz
    arm = np.array([d0, 0.0])
    for k in range(1, 200):
        out, out_next = g.references(arm, zero, zero, FRESH)
        arm = out.copy()
        t = k * T0
        assert out[0] == pytest.approx(d0 * math.exp(-w * t) * (1 + w * t), rel=1e-9, abs=1e-15)
        assert out_next[0] == pytest.approx(d0 * math.exp(-w * (t + T0)) * (1 + w * (t + T0)), rel=1e-9,
                                            abs=1e-15)
    assert g.interventions == 1


def test_the_offset_never_exceeds_its_limit() -> None:
    """A stalled arm: the reference runs away and the governor follows it only up to its limit,
    so the law meets the rest of the error (and the saturation trip can see the stall)."""
    g = governor(band=1e-3, limit=5e-3)
    arm, rn = np.zeros(2), np.zeros(2)
    for k in range(200):
        r = np.full(2, 1e-4 * k)
        out, _ = g.references(arm, r, rn, FRESH)
    assert g.offset.tolist() == [-5e-3, -5e-3]
    assert (arm - out).tolist() == pytest.approx((arm - r + 5e-3).tolist(), abs=1e-15)  # the rest


def test_a_stale_sample_moves_nothing() -> None:
    g = governor()
    out, _ = g.references(np.array([0.5, 0.5]), np.zeros(2), np.zeros(2), np.array([3, 1], dtype=np.int64))
    assert out.tolist() == [0.0, 0.0] and g.interventions == 0


def test_inside_the_band_the_law_is_bit_identical_to_the_law_without_it() -> None:
    on, off = run(config(), 6.0), run(config(OFF), 6.0)
    assert on.controller.governor.interventions == 0
    assert np.array_equal(on.tau, off.tau)


@pytest.mark.parametrize("pick", [PICK_13, PICK_17])
def test_a_pick_up_the_law_alone_cannot_take_ends_in_a_limit_cycle_without_the_governor(pick: str) -> None:
    r = run(config(pick, OFF), 20.0)
    assert np.max(np.abs(r.q - r.q_ref)) > 0.02   # the tracking-error trip's threshold


@pytest.mark.parametrize("pick", [PICK_13, PICK_17])
def test_with_the_governor_the_law_rides_it_out_and_is_steady_again_a_lap_later(pick: str) -> None:
    r = run(config(pick), 32.0)
    err = r.cartesian_error()
    assert np.max(np.abs(r.q - r.q_ref)) < 0.005
    assert np.sqrt(np.mean(err[12_000:22_000] ** 2)) < 30e-6    # the lap holding the pick-up
    assert np.sqrt(np.mean(err[22_000:32_000] ** 2)) < 6e-6     # the next one: steady again
    assert np.all(np.max(np.abs(r.tau), axis=0) < [100.0, 50.0])   # never at the clamp
    assert r.controller.governor.interventions > 0


def test_300_s_of_pick_and_place_keep_the_weights_bounded_and_every_lap_at_its_level() -> None:
    """30 laps of the pick_place task: 30 parts picked up and 30 put down, the controller never
    told. The weights stay inside their ball and off its wall, no lap drifts from the second."""
    r = run(config("trajectory.kind=pick_place"), 300.0)
    bound = config().controller.dtsmnac.bound_f
    assert np.all(np.isfinite(r.tau)) and np.all(np.isfinite(r.weights))
    assert r.weights.max() <= bound + 1e-12 and r.weights[-10_000:].max() < 0.5 * bound
    per_lap = r.lap_rms(10.0)[1:]                 # lap 0 holds the approach
    assert max(per_lap) < 1.2 * per_lap[0], per_lap
    assert np.max(np.abs(r.q - r.q_ref)) < 1e-3
