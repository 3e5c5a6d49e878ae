"""bench/truth.py, which gives the README's identification table the arm's true tracking error beside
the measured one: it retraces a log's true path exactly, and refuses a log it cannot retrace."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.truth import true_positions, true_summary
from configs import load
from drivers.protocol import JointScaling
from hil.log.mcapio import read_log
from hil.offline.summary import inspect_log

ROOT = Path(__file__).resolve().parents[1]
PLANT = ("plant.scale.inertia=1.35", "plant.scale.viscous=0.8", "plant.payload_kg=2.4")


def hil_run(log: Path, *sets: str) -> None:
    args = [a for s in (*PLANT, *sets) for a in ("--set", s)]
    out = subprocess.run([sys.executable, "-m", "hil", "run", "--controller", "computed_torque", "--duration",
                          "4", "--no-progress", "--log", str(log), *args], capture_output=True, text=True,
                         cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr


def encoder_counts(q: np.ndarray) -> np.ndarray:
    """What the default joints' encoders read at the angles q (n, 2)."""
    scales = [JointScaling.from_config(j) for j in load(None, []).joints]
    return np.array([[s.rad_to_counts(x) for s, x in zip(scales, row, strict=True)] for row in q.tolist()])


def test_the_true_path_retraced_from_a_clean_log_is_its_encoder_bit_for_bit(tmp_path: Path) -> None:
    hil_run(tmp_path / "clean.mcap")
    log = read_log(tmp_path / "clean.mcap", frames=False)
    assert np.array_equal(encoder_counts(true_positions(log)), encoder_counts(log.records["q"]))
    moved = np.ptp(log.records["q"], axis=0)
    assert np.all(moved > 0.1)                     # the arm went somewhere: not a trivial match
    true = true_summary(log)                        # the same cycles as hil inspect's, its own error
    assert true["tracking_cycles"] == inspect_log(tmp_path / "clean.mcap")["tracking_cycles"] > 1900
    assert 0.0 < true["rms_cartesian_error_m"] < 1e-4


def test_with_encoder_noise_the_measured_path_is_the_true_one_plus_the_noise(tmp_path: Path) -> None:
    hil_run(tmp_path / "noisy.mcap", "plant.encoder_noise_counts=1")
    log = read_log(tmp_path / "noisy.mcap", frames=False)
    noise = encoder_counts(log.records["q"]) - encoder_counts(true_positions(log))
    assert abs(noise.mean()) < 0.05
    assert 0.95 < np.sqrt(np.mean(noise.astype(float) ** 2)) < 1.15   # round(N(0, 1)): 1.04 RMS


def test_a_log_whose_torque_is_not_all_that_acted_is_refused(tmp_path: Path) -> None:
    hil_run(tmp_path / "lossy.mcap", "faults.drop_rate=0.01")
    with pytest.raises(ValueError, match="records or samples missing"):
        true_positions(read_log(tmp_path / "lossy.mcap", frames=False))
