"""controller/pid.py: PID baseline: derived gains follow the documented procedure and the loop
converges."""

import math

import numpy as np
import pytest
from closed_loop import config, run

from controller.base import ControlTask, Samples
from controller.pid import PID, derive_gains


def test_gains_follow_the_tuning_procedure() -> None:
    kp, ki, kd, w = derive_gains(config().controller.pid, ControlTask.of(config()))
    assert w == pytest.approx((math.pi / 6) / (3 * (1.5e-3 + 1 / (2 * math.pi * 100))))
    j = [1.7277 + 0.1908 * math.cos(1.6422857766804), 0.9184]
    assert kp == pytest.approx([3 * j[0] * w**2, 3 * j[1] * w**2])
    assert ki == pytest.approx([j[0] * w**3, j[1] * w**3])
    assert kd == pytest.approx([3 * j[0] * w - 31.8192, 3 * j[1] * w - 12.5783])
    tuned = config("controller.pid.bandwidth_hz=5.0", "controller.pid.kp=[1000.0, 0.0]")
    kp2, _, _, w2 = derive_gains(tuned.controller.pid, ControlTask.of(tuned))
    assert w2 == pytest.approx(2 * math.pi * 5)
    assert kp2[0] == 1000.0 and kp2[1] == pytest.approx(3 * j[1] * w2**2)


def test_pid_converges_in_closed_loop() -> None:
    r = run(config("controller.kind=pid"), duration_s=20.0)
    laps = r.lap_rms(10.0)
    assert laps[1] < 60e-6            # tens of µm at the tip after the approach
    assert np.abs(r.q - r.q_ref)[-5000:].max() < 5e-4
    assert np.all(np.isfinite(r.tau))


def test_anti_windup_holds_the_integrator_at_the_limit() -> None:
    cfg = config("controller.kind=pid", "safety.torque_limit_nm=[5.0, 5.0]")
    pid = PID(cfg.controller.pid, ControlTask.of(cfg))
    q = np.array([0.0, 0.0])
    pid.reset(q)
    ref = np.array([1.0, 1.0])
    for _ in range(5000):
        tau = pid.step(q, ref, ref, pid.tau, Samples())
    assert np.all(tau == 5.0)
    assert np.all(np.abs(pid.internals[2:4]) <= 5.0)
    assert np.all(pid.internals[2:4] == 0.0)  # frozen, not wound up
    # so leaving saturation is quick: once the derivative kick has decayed, a small error
    # gives a small torque
    for _ in range(50):
        tau = pid.step(q, q + 1e-5, q + 1e-5, pid.tau, Samples())
    assert np.all(np.abs(tau) < 1.0)
