"""DTSMNAC in the closed-loop harness: accuracy, boundedness, determinism, errata choices."""

import numpy as np
import pytest
from closed_loop import config, run

from controller.dtsmnac import DEFAULTS, DTSMNAC, dtsmnac_params


def test_beats_pid_by_five_on_the_default_scenario() -> None:
    dts = run(config()).lap_rms(10.0)
    pid = run(config("controller.kind=pid")).lap_rms(10.0)
    assert dts[-1] < 100e-6
    assert dts[-1] <= pid[-1] / 5
    assert dts[-1] < 6e-6        # a fraction of a count at the tip (1 count ≈ 12 µm)


def test_weights_and_torques_stay_bounded_for_300_s() -> None:
    r = run(config(), duration_s=300.0)
    assert np.all(np.isfinite(r.tau)) and np.all(np.isfinite(r.weights))
    laps = r.lap_rms(10.0)
    assert max(laps[1:]) < 10e-6
    p = DEFAULTS
    assert r.weights.max() <= max(p["bound_f"], p["bound_delta"]) + 1e-12
    assert np.abs(r.tau[2000:]).max(axis=0) == pytest.approx([26.0, 13.0], rel=0.25)


def test_flipped_update_sign_worsens_tracking() -> None:
    """(39)-(41) read literally as updates of θ̂ (the sign of θ̃) make learning hurt."""
    cfg = config("controller.dtsmnac={gamma_f: 0.01}")
    good = run(cfg, duration_s=20.0).lap_rms(10.0)
    flipped = DTSMNAC(cfg)
    flipped.update_sign = -1.0
    bad = run(cfg, duration_s=20.0, controller=flipped).lap_rms(10.0)
    assert bad[-1] > 1.5 * good[-1]


def test_torques_are_bit_identical_across_runs() -> None:
    a = run(config(), duration_s=3.0)
    b = run(config(), duration_s=3.0)
    assert np.array_equal(a.tau, b.tau)
    assert np.array_equal(a.controller.weights(), b.controller.weights())


def test_g_projection_keeps_g_hat_invertible_under_adversarial_input() -> None:
    cfg = config("controller.dtsmnac={gamma_g: 1000.0, bound_g: 0.5}")
    c = DTSMNAC(cfg)
    rng = np.random.default_rng(7)
    q = np.array([1.0, 1.5])
    c.reset(q)
    tau = np.zeros(2)
    for _ in range(3000):
        qm = q + rng.normal(0.0, 0.05, 2)
        qr = q + rng.normal(0.0, 0.05, 2)
        tau[:] = rng.uniform(-100.0, 100.0, 2)
        c.step(qm, qr, qr, tau)
        g_hat = c.internals[2:6].reshape(2, 2) * 1e-6
        assert abs(np.linalg.det(g_hat)) > 0.0
        assert np.all(np.linalg.norm(c.theta_g, axis=1) <= 0.5 / np.sqrt(c.m) + 1e-12)
    # the net was driven hard: Ĝ moved, yet |g_i| ≤ bound_g keeps it invertible
    assert np.abs(c.theta_g).max() > 0.05
    assert np.isfinite(c.tau).all()


def test_unknown_key_and_bad_values_are_named() -> None:
    with pytest.raises(ValueError, match="controller.dtsmnac.gamm_f"):
        dtsmnac_params({"gamm_f": 1.0})
    with pytest.raises(ValueError, match="controller.dtsmnac.bound_g"):
        dtsmnac_params({"bound_g": 1.0})
    assert dtsmnac_params({"neurons": 7})["neurons"] == 7
