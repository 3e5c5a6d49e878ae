"""controller/pid.py and controller/computed_torque.py: the practitioner's baselines, PID with
nominal feedforward and computed torque: their tuning follows the documented procedure, they
converge, are deterministic, are CLI choices, and `hil replay` reproduces their logged torques.
Their coasting on stale samples is tested with PID's in tests/test_sensor_faults.py."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from closed_loop import config, last_lap_um, run
from hypothesis import given
from hypothesis import strategies as st

from configs import CONTROLLERS
from controller import nominal
from controller.base import ControlTask, Samples
from controller.computed_torque import derive_gains as ct_gains
from controller.factory import make_controller
from controller.pid import derive_gains as pid_gains
from controller.reference_rates import ReferenceRates
from hil.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
BASELINES = ["pid_ff", "computed_torque"]
W = (math.pi / 6) / (3 * (1.5e-3 + 1 / (2 * math.pi * 100)))   # PID's default ω


def test_pid_ff_has_pids_gains_and_computed_torque_the_double_integrators() -> None:
    cfg = config()
    task = ControlTask.of(cfg)
    assert pid_gains(cfg.controller.pid_ff, task) == pid_gains(cfg.controller.pid, task)
    kp, ki, kd, w = ct_gains(cfg.controller.computed_torque, task)
    assert w == pytest.approx(W)
    assert kp == pytest.approx([3 * W**2] * 2) and ki == pytest.approx([W**3] * 2)
    assert kd == pytest.approx([3 * W] * 2)
    tuned = config("controller.computed_torque.bandwidth_hz=5.0", "controller.computed_torque.kd=[0.0, 77.0]")
    kp2, _, kd2, w2 = ct_gains(tuned.controller.computed_torque, ControlTask.of(tuned))
    assert w2 == pytest.approx(2 * math.pi * 5) and kp2[0] == pytest.approx(3 * w2**2)
    assert kd2 == [pytest.approx(3 * w2), 77.0]


@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6), st.floats(1e-4, 1e-2))
def test_reference_rates_are_exact_on_a_parabola(coef: list[float], t0: float) -> None:
    """q, q̇, q̈ at t_{k+1.5} from q_ref(k−1), q_ref(k), q_ref(k+1) of any quadratic path."""
    def path(t: float) -> np.ndarray:
        return np.array([coef[0] + coef[1] * t + coef[2] * t * t, coef[3] + coef[4] * t + coef[5] * t * t])
    rates = ReferenceRates(t0)
    rates.update(path(-t0), path(0.0))                    # primes q_ref(k−1)
    got = rates.update(path(0.0), path(t0))
    t = 1.5 * t0
    want = (*path(t), coef[1] + 2 * coef[2] * t, coef[4] + 2 * coef[5] * t, 2 * coef[2], 2 * coef[5])
    assert got == pytest.approx(want, rel=1e-6, abs=1e-6 / t0)


def test_pid_ff_adds_the_nominal_inverse_dynamics_of_the_reference_to_pids_torque() -> None:
    pid, ff = (make_controller(config(f"controller.kind={kind}")) for kind in ("pid", "pid_ff"))
    rates = ReferenceRates(config().loop.period_s)
    q = np.array([1.0, 1.0])
    pid.reset(q)
    ff.reset(q)
    refs = [q + 1e-6 * np.array([k * k, -2 * k * k]) for k in range(4)]   # speeding up from rest
    for k in range(3):
        tp = pid.step(q, refs[k], refs[k + 1], pid.tau, Samples()).copy()
        tf = ff.step(q, refs[k], refs[k + 1], ff.tau, Samples())
        _, q2, v1, v2, a1, a2 = rates.update(refs[k], refs[k + 1])
        want = nominal.inverse_dynamics(nominal.coefficients(config().model), q2, v1, v2, a1, a2)
        assert tf == pytest.approx(tp + np.array(want), rel=1e-12)
        assert ff.internals[6:8] == pytest.approx(want, rel=1e-12)
    assert abs(want[0]) > 1.0        # the feedforward is not negligible here


# --- closed loop ------------------------------------------------------------------------------


@pytest.mark.parametrize(("kind", "bound_um"), [("pid_ff", 6.0), ("computed_torque", 11.0)])
def test_converges_on_the_default_scenario_and_beats_plain_pid(kind: str, bound_um: float) -> None:
    r = run(config(f"controller.kind={kind}"), duration_s=22.0)
    pid = run(config("controller.kind=pid"), duration_s=22.0)
    assert last_lap_um(r) < bound_um
    assert last_lap_um(r) < last_lap_um(pid) / 2
    assert np.abs(r.q - r.q_ref)[-5000:].max() < 5e-4   # as PID: the stick at a reversal
    assert np.abs(r.tau).max() < 50.0        # far from the clamp (100 / 50 N·m)


@pytest.mark.parametrize("kind", BASELINES)
def test_torques_are_bit_identical_across_runs(kind: str) -> None:
    sets = (f"controller.kind={kind}", "plant.encoder_noise_counts=1")
    a, b = run(config(*sets), duration_s=3.0), run(config(*sets), duration_s=3.0)
    assert np.array_equal(a.tau, b.tau)
    assert np.abs(a.tau).max() > 1.0


# --- through the CLI --------------------------------------------------------------------------


def test_every_kind_is_a_cli_choice_and_named_in_the_docs() -> None:
    docs = (ROOT / "docs" / "controller.md").read_text()
    for kind in CONTROLLERS:
        assert build_parser().parse_args(["run", "--controller", kind]).controller == kind
        assert f"`{kind}`" in docs, kind
    assert set(BASELINES) <= set(CONTROLLERS)


def hil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("kind", BASELINES)
def test_hil_run_then_replay_is_identical(tmp_path: Path, kind: str) -> None:
    log = tmp_path / f"{kind}.mcap"
    out = hil("run", "--controller", kind, "--duration", "3", "--no-progress", "--log", str(log),
              "--set", "faults.drop_rate=0.01", "--set", "plant.encoder_noise_counts=1")
    assert out.returncode == 0, out.stderr
    replay = json.loads(hil("replay", str(log), "--json").stdout)
    assert replay["controller"] == kind and replay["cycles"] >= 3000
    assert replay["identical"], replay
