"""drivers/encoder_gate.py and the controllers: control that survives real sensors: lost, late and
rejected encoder samples, and noise.

Each controller coasts on its own prediction for a joint whose sample is stale; the loop
tells it which samples are stale (controller.base.Samples), rejects physically impossible
ones (drivers.encoder_gate, in the hardware interface) and logs what became of every sample.
"""

from __future__ import annotations

import random
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
from closed_loop import config, last_lap_um, run
from hypothesis import given
from hypothesis import strategies as st

from configs import Config, to_dict
from controller.base import Samples
from controller.factory import make_controller
from controller.trajectory import JointReference
from drivers.canopen_master import DriveLink
from drivers.encoder_gate import EncoderGate
from drivers.protocol import ProtocolIds
from hil.log.mcapio import read_log
from hil.offline.analysis import torque_at_clamp_share
from hil.offline.summary import clamp_of, inspect_log
from numeric.samples import FRESH, LATE, MISSING, REJECTED

NOISE_2 = "plant.encoder_noise_counts=2"


def lost_samples(rate: float, cycles: int, seed: int = 1) -> frozenset[tuple[int, int]]:
    rng = random.Random(seed)
    return frozenset((k, j) for k in range(1, cycles) for j in (0, 1) if rng.random() < rate)


def clamp_share(r, cfg: Config) -> float:
    """The larger joint's share of cycles at the clamp, as `hil inspect` counts it."""
    return max(torque_at_clamp_share(r.tau, *clamp_of(to_dict(cfg))))


# --- the controllers coast on a stale sample ------------------------------------------------


@pytest.mark.parametrize("kind", ["dtsmnac", "pid", "pid_ff", "computed_torque"])
def test_two_percent_lost_samples_cost_almost_nothing(kind: str) -> None:
    cfg = config(f"controller.kind={kind}")
    lost = lost_samples(0.02, 22_000)
    clean = last_lap_um(run(cfg, duration_s=22.0))
    lossy_run = run(cfg, duration_s=22.0, lost=lost)
    lossy = last_lap_um(lossy_run, lost)
    assert lossy <= 1.15 * clean, (lossy, clean)
    assert clamp_share(lossy_run, cfg) == 0.0


class _Blind:
    """Samples that always claim to be fresh: the controller differences the stale q."""

    def __init__(self, samples: Samples) -> None:
        self.kind, self.age = samples.kind, np.zeros(2, dtype=np.int64)


def test_without_being_told_dtsmnac_shakes_on_the_same_losses() -> None:
    """The test above can fail: differencing a stale sample is what used to limit-cycle."""
    cfg = config()
    ctrl = make_controller(cfg)
    step = ctrl.step
    ctrl.step = lambda q, r, n, t, samples: step(q, r, n, t, _Blind(samples))  # type: ignore[method-assign]
    r = run(cfg, duration_s=22.0, controller=ctrl, lost=lost_samples(0.02, 22_000))
    assert clamp_share(r, cfg) > 0.05


def test_dtsmnac_treats_a_stale_sample_exactly_as_its_own_prediction() -> None:
    cfg = config()
    ref = JointReference.of(cfg)
    a, b = make_controller(cfg), make_controller(cfg)
    q0 = np.array(cfg.plant.q0_rad, dtype=float)
    for c in (a, b):
        c.reset(q0)
    ref.start(q0)
    refs, tau = np.zeros((3, 2)), np.zeros(2)
    qr, qn, _ = refs
    fresh, stale = Samples(), Samples()
    stale.age[1], stale.kind[1] = 1, MISSING
    q = q0.copy()
    for k in range(400):
        ref.fill(k, refs)
        q[:] = qr + 1e-5 * np.sin(0.1 * k)
        if k == 399:
            predicted = q.copy()
            predicted[1] = a._est[3]          # q̂(k|k−1) of joint 2
            ta = a.step(q, qr, qn, tau, stale).copy()
            tb = b.step(predicted, qr, qn, tau, fresh).copy()
            assert np.array_equal(ta, tb)
            assert np.array_equal(a.weights(), b.weights())
            return
        a.step(q, qr, qn, tau, fresh)
        tau[:] = b.step(q, qr, qn, tau, fresh)


@pytest.mark.parametrize("kind", ["pid", "pid_ff", "computed_torque"])
def test_pid_and_its_kin_extrapolate_a_stale_sample_with_the_filtered_speed(kind: str) -> None:
    cfg = config(f"controller.kind={kind}")
    told, truth, blind = (make_controller(cfg) for _ in range(3))
    q = np.array([1.0, 1.0])
    for c in (told, truth, blind):
        c.reset(q)
    fresh, stale = Samples(), Samples()
    stale.age[:], stale.kind[:] = 1, MISSING
    for _ in range(500):                       # tracking a reference at 0.5 rad/s, 0.1 mrad behind
        q += 0.5e-3
        ref = q + 1e-4
        for c in (told, truth, blind):
            c.step(q, ref, ref + 0.5e-3, c.tau, fresh)
    lost_q = q.copy()
    q += 0.5e-3
    ref = q + 1e-4
    told.step(lost_q, ref, ref + 0.5e-3, told.tau, stale)   # this cycle's frame was lost
    truth.step(q, ref, ref + 0.5e-3, truth.tau, fresh)      # what the encoder would have said
    blind.step(lost_q, ref, ref + 0.5e-3, blind.tau, fresh)  # differencing the stale sample
    coast_err = np.abs(told.tau - truth.tau)
    blind_err = np.abs(blind.tau - truth.tau)
    assert np.all(coast_err < 0.01 * blind_err), (coast_err, blind_err)


# --- encoder noise ----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 2])
def test_two_counts_of_encoder_noise_give_no_limit_cycle(seed: int) -> None:
    sets = (NOISE_2, f"faults.seed={seed}")
    dts_cfg, pid_cfg = config(*sets), config(*sets, "controller.kind=pid")
    dts, pid = run(dts_cfg, duration_s=22.0), run(pid_cfg, duration_s=22.0)
    assert clamp_share(dts, dts_cfg) == 0.0
    assert last_lap_um(dts) <= 100.0
    assert last_lap_um(dts) <= last_lap_um(pid)


def test_the_papers_deadbeat_reaching_law_limit_cycles_under_one_count_of_noise() -> None:
    """Why reaching_memory > 0: with μ = 0 (the paper's law (25)) the same noise shakes."""
    cfg = config("plant.encoder_noise_counts=1",
                 "controller.dtsmnac={reaching_memory: [0.0, 0.0], kd: [100.0, 100.0], observer_hz: 30.0}")
    shaking = run(cfg, duration_s=12.0)
    assert clamp_share(shaking, cfg) > 0.05


# --- the glitch gate --------------------------------------------------------------------------

GATE = EncoderGate(1e-3, [200.0, 200.0], [3.0, 3.0], [30 * 1.534e-5, 30 * 1.534e-5], 50.0)


@given(st.floats(-2.5, 2.5), st.floats(-3.0, 3.0), st.floats(-200.0, 200.0), st.integers(1, 5),
       st.floats(-25.0, 25.0))
def test_the_gate_passes_any_motion_within_the_limits(q0: float, v: float, a: float, n: int,
                                                      noise_counts: float) -> None:
    dt = n * 1e-3
    v_end = max(-3.0, min(3.0, v + a * dt))
    a_used = (v_end - v) / dt                 # the speed limit caps the acceleration
    q1 = q0 + v * dt + 0.5 * a_used * dt * dt + noise_counts * 1.534e-5
    assert GATE.plausible(0, q1, q0, v, n)


@given(st.floats(-2.5, 2.5), st.floats(-3.0, 3.0), st.integers(1, 5), st.floats(1.01, 1e6),
       st.sampled_from([-1.0, 1.0]))
def test_the_gate_rejects_what_no_joint_could_do(q0: float, v: float, n: int, excess: float,
                                                 sign: float) -> None:
    dt = n * 1e-3
    bound = 100.0 * dt * dt + 30 * 1.534e-5
    assert not GATE.plausible(0, q0 + v * dt + sign * excess * bound, q0, v, n)
    assert not GATE.plausible(0, float("nan"), q0, v, n)


def test_a_late_frame_flags_its_drive_only() -> None:
    bus = can.Bus(interface="virtual", channel="test-late", receive_own_messages=False)
    peer = can.Bus(interface="virtual", channel="test-late")
    link = DriveLink(bus, ProtocolIds())
    try:
        tpdo2 = link.ids.tpdo1(link.drives[1].node)
        peer.send(can.Message(arbitration_id=tpdo2, data=bytes(8), is_extended_id=False))
        link.send_sync()                      # drains the frame of the previous SYNC: late
        assert [d.late for d in link.drives] == [False, True]
        assert link.counters.late == 1
        assert not any(d.fresh for d in link.drives)
        link.send_sync()
        assert [d.late for d in link.drives] == [False, False]
    finally:
        bus.shutdown()
        peer.shutdown()


# --- through the emulator ---------------------------------------------------------------------


def hil_run(tmp_path: Path, *sets: str) -> tuple[subprocess.CompletedProcess, Path]:
    log = tmp_path / "run.mcap"
    args = [sys.executable, "-m", "hil.cli", "run", "--no-progress", "--duration", "4", "--log", str(log)]
    for s in sets:
        args += ["--set", s]
    return subprocess.run(args, capture_output=True, text=True, timeout=300), log


def test_glitches_are_rejected_counted_and_logged(tmp_path: Path) -> None:
    out, path = hil_run(tmp_path, "faults.encoder_glitch_rate=0.005", "faults.drop_rate=0.005")
    assert out.returncode == 0, out.stderr
    log = read_log(path)
    kinds = np.stack([log.records["samples"] & 3, log.records["samples"] >> 2], axis=1)
    rejected, missing = int(np.sum(kinds == REJECTED)), int(np.sum(kinds == MISSING))
    assert rejected > 0 and missing > 0
    assert int(np.sum(kinds == LATE)) == 0
    summary = log.summary
    assert summary["glitches"] == rejected
    assert summary["missed_frames"] == missing
    stale = inspect_log(path)["stale_samples"]
    assert sum(stale["rejected"]) == rejected and sum(stale["missing"]) == missing
    assert stale["late"] == [0, 0]
    stale = kinds != FRESH
    assert np.array_equal(log.records["missed"] > 0, stale)    # age is logged with the kind
    # the controller coasted: no cycle near the clamp, tracking unharmed
    assert float(np.max(np.abs(log.records["tau_cmd"]))) < 40.0
