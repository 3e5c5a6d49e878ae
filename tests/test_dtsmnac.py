"""controller/dtsmnac.py: DTSMNAC in the closed-loop harness (and once through `hil run`):
accuracy, learning, boundedness, determinism, and one test per errata choice that fails if it
is reversed."""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from closed_loop import config, run

import configs
from configs import ConfigError
from controller import rbf
from controller.base import Samples
from controller.dtsmnac import _UPS, _ZETA, fill_upsilon
from controller.factory import make_controller
from controller.rbf import RBFLayer
from controller.trajectory import JointReference

ROOT = Path(__file__).resolve().parents[1]
LAP = 10.0
# lap-periodic 8 N·m on joint 1: the nominal model cannot explain it, the nets can learn it
SINE = ("plant.disturbance=[{joint: 1, kind: sine, start_s: 0, duration_s: 1000, "
        "amplitude_nm: 8, freq_hz: 0.1}]")
# 1 → 5 kg picked up at 12 s of the emulator's clock, which in `hil run` runs 12 start-up cycles
# ahead of the loop's robot time: the pick-up lands 12 ms before the lap [12 s, 22 s), the last
# full lap of the default 30 s run, so that lap holds the whole pick-up transient
PICKUP = "plant.payload_change=[{at_s: 11.988, payload_kg: 5}]"
ALL_FRESH = Samples()
DEFAULTS = config().controller.dtsmnac


def laps(r, start_s: float = 2.0) -> list[float]:
    """RMS Cartesian error per full lap from the end of the approach, as `hil inspect` cuts them."""
    ce = r.cartesian_error()
    a, n = int(round(start_s / 1e-3)), int(round(LAP / 1e-3))
    return [float(np.sqrt(np.mean(ce[i : i + n] ** 2))) for i in range(a, ce.size - n + 1, n)]


def frozen(*sets: str) -> dict:
    return config(*sets, "controller.dtsmnac={adapt: false}")


@functools.cache
def lap_rms(*sets: str, duration_s: float = 32.0) -> list[float]:
    """laps() of one harness run, shared by the tests that compare against it."""
    return laps(run(config(*sets), duration_s=duration_s))


def test_beats_pid_by_five_and_learns_lap_to_lap_on_the_default_scenario() -> None:
    dts = laps(run(config(), duration_s=42.0))
    pid = laps(run(config("controller.kind=pid"), duration_s=22.0))
    assert dts[-1] < 100e-6
    assert dts[1] <= pid[1] / 5          # the last lap of the 30 s `hil run`
    assert all(b < a for a, b in zip(dts, dts[1:], strict=False)), dts


def test_adaptation_beats_frozen_weights_on_a_lap_periodic_disturbance() -> None:
    ad = laps(run(config(SINE), duration_s=32.0))
    fr = laps(run(frozen(SINE), duration_s=32.0))
    assert ad[-1] < 0.75 * fr[-1], (ad, fr)
    assert ad[-1] < ad[0]


def test_adaptation_beats_frozen_weights_on_a_mid_run_payload_pick_up() -> None:
    """A payload is an inertia change the nominal model cannot explain. Ĝ learns it from the
    large torques of the recovery, F̂ the new torque along the path; frozen weights cannot."""
    ad = lap_rms(PICKUP)
    fr = lap_rms(PICKUP, "controller.dtsmnac={adapt: false}")
    # the pick-up lap (the last lap of the 30 s `hil run`): 15.85 against 16.52 µm; the first lap
    # without the transient, where what was learnt shows: 4.15 against 4.41 µm (gamma_g 5e-4)
    assert ad[1] < fr[1], (ad, fr)
    assert ad[2] < 0.95 * fr[2], (ad, fr)
    assert ad[2] < 5e-6                     # back near the floor


def test_clipped_surface_sum_stops_the_pick_up_overshoot() -> None:
    """With the paper's unclipped Σe the ~600 µrad pick-up error winds up λΣe and S → 0 drives
    e through an overshoot of the same size: the frozen law's pick-up lap is >5 % worse."""
    clipped = lap_rms(PICKUP, "controller.dtsmnac={adapt: false}")
    wound = lap_rms(PICKUP, "controller.dtsmnac={adapt: false, integral_clip: 1.0}")
    assert clipped[1] < 0.95 * wound[1], (clipped, wound)
    assert clipped[2] < 1.05 * wound[2], (clipped, wound)   # and costs nothing once it is over


def test_weights_and_torques_stay_bounded_for_300_s() -> None:
    r = run(config(), duration_s=300.0)
    assert np.all(np.isfinite(r.tau)) and np.all(np.isfinite(r.weights))
    assert max(laps(r)) < 6e-6           # no limit cycle, no drift: every lap near the floor
    assert r.weights.max() <= DEFAULTS.bound_f + 1e-12
    assert r.weights[-10_000:].max() < 0.5 * DEFAULTS.bound_f   # σ-modification: not at the wall
    assert np.abs(r.tau[3000:]).max(axis=0) == pytest.approx([24.0, 11.0], rel=0.25)


def test_flipped_update_sign_makes_learning_hurt() -> None:
    """(39)-(41) read literally as updates of θ̂ (the sign of θ̃) must be worse than frozen."""
    cfg = config(SINE)
    good = laps(run(cfg, duration_s=22.0))
    flipped = make_controller(cfg)
    flipped.update_sign = -1.0
    bad = laps(run(cfg, duration_s=22.0, controller=flipped))
    fr = laps(run(frozen(SINE), duration_s=22.0))
    assert good[-1] < fr[-1] < bad[-1], (good, fr, bad)


def test_update_pairs_the_error_with_the_regressor_of_two_cycles_back() -> None:
    """ν(k) measures the torque computed at k − 2 (dead time + step ahead): the update at k
    must use ξ(ζ(k − 2)), built from q_ref(k − 2) and q_ref(k − 1), not ξ(ζ(k − 1)) or ξ(ζ(k))."""
    cfg = config("controller.dtsmnac={leakage: 0.0}")
    c = make_controller(cfg)
    layer = RBFLayer(c._zeta_net.centres[: c.m], c._zeta_net.widths[: c.m])
    out = np.zeros(c.m)
    qc, iv = c._qc, 1.0 / (1e-3 * c.params.velocity_scale)

    def xi(r2: np.ndarray, r1: np.ndarray) -> np.ndarray:
        """ξ_F of the step whose q_ref(j + 2) = r2 and q_ref(j + 1) = r1."""
        x = np.array([r2[0] - qc[0], r2[1] - qc[1], (r2[0] - r1[0]) * iv, (r2[1] - r1[1]) * iv])
        rbf.activate(layer.table, x, out)
        return out.copy()

    ref = JointReference.of(cfg)
    ref.start(np.array(cfg.plant.q0_rad, dtype=float))
    k0, n = 5000, 12                      # on the path, after the approach
    rs = np.zeros((n + 1, 2))
    refs = np.zeros((3, 2))
    for j in range(n + 1):
        ref.fill(k0 + j, refs)
        rs[j] = refs[0]
    c.reset(rs[0])
    tau = np.zeros(2)
    for k in range(n):
        before = c.net_f.theta.copy()
        q_meas = rs[k] + (1.5e-5 if k % 3 else -1.5e-5)
        nu = q_meas - np.array(c._est[2:4])
        c.step(q_meas, rs[k], rs[k + 1], tau, ALL_FRESH)
        tau[:] = c.tau
        if k < 2:
            assert np.array_equal(c.net_f.theta, before)
            continue
        sig = nu / 1e-5
        sig = sig / (1.0 + DEFAULTS.kappa * sig * sig)       # the robust update signal
        step = (c.net_f.theta - before) / (DEFAULTS.gamma_f * sig[:, None])
        assert np.allclose(step, xi(2 * rs[k - 1] - rs[k - 2], rs[k - 1]), rtol=1e-9, atol=0.0)
        for newer in (xi(2 * rs[k] - rs[k - 1], rs[k]), xi(2 * rs[k + 1] - rs[k], rs[k + 1])):
            assert not np.allclose(step, newer, rtol=1e-6, atol=0.0)


def test_torques_are_bit_identical_across_runs() -> None:
    a = run(config(SINE), duration_s=3.0)
    b = run(config(SINE), duration_s=3.0)
    assert np.array_equal(a.tau, b.tau)
    assert np.array_equal(a.controller.weights(), b.controller.weights())
    assert np.abs(a.controller.weights()).max() > 0.0   # the weights did move


def test_g_projection_keeps_g_hat_invertible_under_adversarial_input() -> None:
    """Without the bound_g/√m ball, |g| could exceed 1 and Ĝ = diag(1 + g) G_nom turn singular."""
    cfg = config("controller.dtsmnac={gamma_g: 1000.0, bound_g: 0.5}")
    c = make_controller(cfg)
    rng = np.random.default_rng(7)
    path = c._zeta_net.centres[: c.m, :2] + np.array(c._qc)   # near the nets' centres
    c.reset(path[0])
    tau = np.zeros(2)
    g_max = 0.0
    for k in range(3000):
        qr = path[k % c.m] + rng.normal(0.0, 0.02, 2)
        qn = qr + rng.normal(0.0, 5e-4, 2)
        qm = qr + rng.normal(0.0, 0.05, 2)
        tau[:] = rng.uniform(-100.0, 100.0, 2)
        c.step(qm, qr, qn, tau, ALL_FRESH)
        g = c.net_g.y
        g_max = max(g_max, float(np.abs(g).max()))
        assert np.all(np.abs(g) <= 0.5 + 1e-12)
        g_hat = c.internals[2:6].reshape(2, 2) * 1e-6
        assert abs(np.linalg.det(g_hat)) > 0.0
        assert np.all(np.linalg.norm(c.net_g.theta, axis=1) <= 0.5 / np.sqrt(c.m) + 1e-12)
    assert g_max > 0.1                  # the net was driven hard, yet |g_i| ≤ bound_g < 1
    assert np.isfinite(c.tau).all()


def test_hil_run_dtsmnac_end_to_end(tmp_path: Path) -> None:
    log = tmp_path / "dtsmnac.mcap"
    cmd = [sys.executable, "-m", "hil.cli", "run", "--controller", "dtsmnac", "--no-progress",
           "--log", str(log)]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, timeout=300)
    out = subprocess.run([sys.executable, "-m", "hil.cli", "inspect", str(log), "--json"],
                         cwd=ROOT, check=True, capture_output=True, text=True, timeout=120)
    d = json.loads(out.stdout)
    assert d["complete"] and not d["last_lap_partial"]
    per_lap = d["per_lap_rms_cartesian_error_m"]
    assert d["rms_cartesian_error_last_lap_m"] < 6e-6
    assert per_lap[-1] < per_lap[0]


def test_unknown_key_and_bad_values_are_named() -> None:
    for bad, key in (("{gamm_f: 1.0}", "gamm_f"), ("{bound_g: 1.0}", "bound_g"),
                     ("{leakage: 1.0}", "leakage"), ("{lambda: [40, -1]}", r"lambda\[1\]")):
        with pytest.raises(ConfigError, match=f"controller.dtsmnac.{key}"):
            config(f"controller.dtsmnac={bad}")
    with pytest.raises(ValueError, match="controller.dtsmnac.centres_f"):
        make_controller(config("controller.dtsmnac={neurons: 3, centres_f: [[0, 0, 0, 0]]}"))
    assert make_controller(config("controller.dtsmnac={neurons: 7}")).m == 7


def test_delta_net_learns_within_its_ball_and_keeps_tracking() -> None:
    """δ̂ (28) is off by default (γ_δ = 0); switched on, with a history of n = 3 surfaces, its
    weights move, stay in ‖θ_δ,i‖ ≤ bound_delta, and the tracking stays near the floor."""
    cfg = config(SINE, "controller.dtsmnac={gamma_delta: 0.001, history: 3, bound_delta: 0.05}")
    r = run(cfg, duration_s=22.0)
    c = r.controller
    theta_d = c.net_d.theta
    assert np.abs(theta_d).max() > 0.0
    assert np.all(np.linalg.norm(theta_d, axis=1) <= 0.05 + 1e-12)
    assert np.all(np.isfinite(r.tau))
    assert laps(r)[-1] < 10e-6


def test_upsilon_is_the_surface_history_torque_and_reference_scaled() -> None:
    """υ(k) = [Ŝ(k+1), S(k), S(k−1), S(k−2), τ(k−1), q_ref(k+2) − q_mid] of (28), scaled."""
    c = make_controller(config("controller.dtsmnac={history: 3}"))
    ss, ts = c.params.s_scale, c.params.torque_scale
    d = c._ups_net.d
    history = c._st[_UPS + d :]
    history[:] = [1e-5, 2e-5, 3e-5, 4e-5, 5e-5, 6e-5]   # S(k−1), S(k−2), S(k−3)
    fill_upsilon(c._c, c._st, 7e-5, 8e-5, 9e-5, 1e-4, 10.0, -20.0, 0.1, -0.2)
    expect = [7e-5 / ss, 8e-5 / ss, 9e-5 / ss, 1e-4 / ss, 1e-5 / ss, 2e-5 / ss, 3e-5 / ss, 4e-5 / ss,
              10.0 / ts, -20.0 / ts, 0.1, -0.2]
    assert d == len(expect)
    assert c._st[_UPS : _UPS + d].tolist() == pytest.approx(expect, rel=1e-15)


# --- the paper's configuration (configs/dtsmnac-paper.yaml) ---------------------------------

PAPER = ROOT / "configs" / "dtsmnac-paper.yaml"


def paper(*sets: str):
    return configs.load(PAPER, list(sets))


def test_the_state_regressor_is_the_predicted_state_the_law_evaluates_f_at() -> None:
    """regressor: state — ζ(k) = [q̂(k+1) − q_mid, (q̂(k+1) − q(k))/(T0 v_s)] with q(k) the
    filtered one; reference (the default) keeps ζ on q_ref(k+2)."""
    cfg = config("controller.dtsmnac={regressor: state}")
    c = make_controller(cfg)
    ref = JointReference.of(cfg)
    q0 = np.array(cfg.plant.q0_rad, dtype=float)
    c.reset(q0)
    ref.start(q0)
    refs, tau = np.zeros((3, 2)), np.zeros(2)
    qr, qn, _ = refs
    for k in range(300):
        ref.fill(k, refs)
        tau[:] = c.step(qr + 1e-5 * np.sin(0.1 * k), qr, qn, tau, ALL_FRESH)
    x, y = c._st[2:4], c._st[0:2]          # q̂(k+1) and the filtered q(k) of the last step
    want = np.r_[x - c._qc, (x - y) / (1e-3 * c.params.velocity_scale)]
    assert c._st[_ZETA : _ZETA + 4] == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert not np.allclose(want[:2], 2 * qn - qr - c._qc, rtol=0.0, atol=1e-6)   # not the reference


def test_centres_off_the_path_are_seeded_uniform_and_leave_deltas_draw_alone() -> None:
    on, off = (make_controller(config(f"controller.dtsmnac={{centres_on_path: {b}, neurons: 5}}"))
               for b in ("true", "false"))
    cf = off._zeta_net.centres
    assert cf.shape == (10, 4) and np.all(np.abs(cf) <= 1.0)
    assert not np.allclose(cf, on._zeta_net.centres)
    assert np.array_equal(off._ups_net.centres, on._ups_net.centres)
    again = make_controller(config("controller.dtsmnac={centres_on_path: false, neurons: 5}"))
    assert np.array_equal(again._zeta_net.centres, cf)


def test_the_paper_configuration_tracks_the_default_scenario_without_a_trip() -> None:
    cfg = paper()
    p = cfg.controller.dtsmnac
    assert (p.s_weight, p.composite, p.regressor, p.reaching_memory) == (1.0, 0.0, "state", (0.0, 0.0))
    assert min(p.eta) > 0.0 and min(p.delta) > 0.0 and p.gamma_delta > 0.0
    r = run(cfg, duration_s=32.0)
    per_lap = laps(r)
    assert max(per_lap) < 4.5e-6, per_lap
    assert np.abs(r.q - r.q_ref).max() < 1e-3 and np.abs(r.tau).max() < 50.0
    assert np.abs(r.controller.net_d.theta).max() > 0.0      # δ̂ learnt


def test_without_the_encoder_filter_the_papers_law_hits_the_clamp_at_once() -> None:
    """Why the profile keeps the α-β filter: at 10 kHz it passes q(k) through as measured."""
    cfg = paper("controller.dtsmnac.observer_hz=10000.0")
    r = run(cfg, duration_s=1.0)
    at_clamp = np.abs(r.tau) >= np.array(cfg.safety.torque_limit_nm) - 1e-9
    assert np.any(at_clamp[:300]) and np.mean(at_clamp) > 0.5


def test_hil_run_of_the_paper_profile_is_done_and_replays_identically(tmp_path: Path) -> None:
    log = tmp_path / "paper.mcap"
    cmd = [sys.executable, "-m", "hil.cli", "run", "--config", str(PAPER), "--no-progress", "--log", str(log)]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, timeout=300)
    inspect = subprocess.run([sys.executable, "-m", "hil.cli", "inspect", str(log), "--json"],
                             cwd=ROOT, check=True, capture_output=True, text=True, timeout=120)
    d = json.loads(inspect.stdout)
    assert d["exit_reason"] == "done" and d["rms_cartesian_error_last_lap_m"] < 4.5e-6
    replay = subprocess.run([sys.executable, "-m", "hil.cli", "replay", str(log), "--json"],
                            cwd=ROOT, check=True, capture_output=True, text=True, timeout=300)
    assert json.loads(replay.stdout)["identical"]
