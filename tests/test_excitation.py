"""`trajectory.kind: excitation`: a periodic Fourier series per joint, within its limits, well
conditioned for identification, followed by every controller (PID safely at the defaults and
on configs/robot-can0.yaml's limits), and refused in one line when it cannot identify the arm."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from configs import load
from controller.trajectory import JointReference
from numeric.excitation import design
from tests.closed_loop import run

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = "trajectory.kind=excitation"


def hil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil", *args], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)


def test_the_design_keeps_its_limits_starts_at_its_centre_and_is_well_conditioned() -> None:
    cfg = load(None, [EXCITATION])
    ex_cfg, lap = cfg.trajectory.excitation, cfg.trajectory.period_s
    ex = design(ex_cfg, lap)
    t = np.linspace(0.0, 2.0 * lap, 40001)
    q, v, a = ex.rates(t)
    for j in (0, 1):
        assert np.max(np.abs(q[:, j] - ex_cfg.centre_rad[j])) <= ex_cfg.amplitude_rad[j] * (1 + 1e-3)
        assert np.max(np.abs(v[:, j])) <= ex_cfg.max_speed_rad_s[j] * (1 + 1e-3)
        assert np.max(np.abs(a[:, j])) <= ex_cfg.max_accel_rad_s2[j] * (1 + 1e-3)
    assert q[0] == pytest.approx(ex_cfg.centre_rad, abs=1e-12)          # the approach ends at the centre
    assert np.allclose(q[:20000], q[20000:40000], atol=1e-9)           # periodic
    assert ex.condition < 5.0
    assert design(ex_cfg, lap) is ex                                   # one design per config


def test_the_reference_is_the_series_in_joint_space_and_its_tool_point() -> None:
    cfg = load(None, [EXCITATION, "trajectory.approach_s=0.0"])
    ref = JointReference.of(cfg)
    ref.start(np.array(cfg.trajectory.excitation.centre_rad))
    ex = design(cfg.trajectory.excitation, cfg.trajectory.period_s)
    refs = np.zeros((3, 2))
    q_ref, q_next, xy = refs
    for k in (0, 1234, 7777):
        ref.fill(k, refs)
        q, _, _ = ex.rates(np.array([k * 1e-3]))
        assert q_ref == pytest.approx(q[0], abs=1e-12)
        l1, l2 = cfg.robot.l1_m, cfg.robot.l2_m
        a = q_ref.sum()
        want = (l1 * math.cos(q_ref[0]) + l2 * math.cos(a), l1 * math.sin(q_ref[0]) + l2 * math.sin(a))
        assert xy == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("kind", ["pid", "pid_ff", "computed_torque", "dtsmnac"])
def test_every_controller_follows_it(kind: str) -> None:
    cfg = load(None, [EXCITATION, f"controller.kind={kind}"])
    r = run(cfg, duration_s=6.0)
    assert np.max(np.abs(r.q - r.q_ref)) < 1e-3
    assert np.all(np.max(np.abs(r.tau), axis=0) < 0.6 * np.array(cfg.safety.torque_limit_nm))


def test_pid_follows_the_robot_profiles_low_limit_excitation_on_the_emulator(tmp_path: Path) -> None:
    log = tmp_path / "robot-excitation.mcap"
    out = hil("run", "--config", "configs/robot-can0.yaml", "--controller", "pid", "--set", EXCITATION,
              "--duration", "20", "--no-progress", "--log", str(log), "--set", "bus.interface=sr800sim",
              "--set", "bus.channel=sr800", "--set", "loop.pacing=lockstep",
              "--set", "realtime.require=false")
    assert out.returncode == 0, out.stderr
    assert "config check: trajectory.excitation accepted" in out.stderr and "condition number" in out.stderr
    result = json.loads(hil("inspect", str(log), "--json").stdout)
    assert result["exit_reason"] == "done"
    assert max(result["torque_at_clamp_share"]) == 0.0
    assert max(result["max_joint_error_rad"]) < 1e-3


@pytest.mark.parametrize(("sets", "key"), [
    (["trajectory.excitation.amplitude_rad=[3.0, 0.5]"], "trajectory.excitation.amplitude_rad[0]"),
    (["trajectory.excitation.max_speed_rad_s=[1.0, 9.0]"], "trajectory.excitation.max_speed_rad_s[1]"),
    (["trajectory.excitation.harmonics=1", "trajectory.excitation.candidates=1"], "trajectory.excitation"),
    (["trajectory.excitation.amplitude_rad=[0.0, 0.5]"], "trajectory.excitation.amplitude_rad[0]"),
])
def test_bad_excitation_settings_are_one_line_and_exit_2(sets: list[str], key: str) -> None:
    args = [a for s in sets for a in ("--set", s)]
    out = hil("run", "--set", EXCITATION, *args, "--duration", "1", "--no-progress")
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "config key 'trajectory.excita" in out.stderr, out.stderr
    assert key.rpartition(".")[2] in out.stderr
