"""`hil identify`: the emulator's true base parameters from excitation runs on plants off
nominal (inertia, friction scaled, payloads, encoder noise), their torque predicted on runs
not fitted on, a profile every controller loads and that makes the model-based controllers
track better than the paper's constants, and bad logs refused in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from configs import load, override
from drivers.sr800sim.plant import COULOMB, VISCOUS, SR800Plant
from hil.offline.identify import Identified
from numeric.identification import correlation_length, fit, smooth
from numeric.regressor import PARAMETERS, regressor
from tests.closed_loop import last_lap_um, run

ROOT = Path(__file__).resolve().parents[1]
CUTOFF_HZ = 10.0

# Plants off nominal that no other test names: (inertia, viscous, coulomb scales, payload kg, noise counts)
PLANTS = [(1.22, 0.83, 1.37, 2.6, 0.0), (0.91, 1.27, 0.74, 0.35, 0.0), (1.08, 1.06, 1.61, 3.3, 1.0)]
TRACKING_PLANT = (1.35, 0.8, 1.6, 2.4, 0.0)   # heavier, less viscous, more Coulomb: where a model matters


def plant_sets(inertia: float, viscous: float, coulomb: float, payload: float, noise: float) -> list[str]:
    return [f"plant.scale.inertia={inertia}", f"plant.scale.viscous={viscous}",
            f"plant.scale.coulomb={coulomb}", f"plant.payload_kg={payload}",
            f"plant.encoder_noise_counts={noise}"]


def true_parameters(sets: list[str]) -> np.ndarray:
    """The emulated plant's base parameters, in PARAMETERS order."""
    cfg = load(None, sets)
    return np.array(SR800Plant(cfg.plant, cfg.robot, cfg.loop.period_s).base_parameters())


def test_the_plants_base_parameters_are_its_mass_matrix_and_friction() -> None:
    sets = plant_sets(*PLANTS[0])
    cfg = load(None, sets)
    p = SR800Plant(cfg.plant, cfg.robot, cfg.loop.period_s)
    a1, a2, a3 = p.mass_matrix(np.pi / 2)
    sv, sc = cfg.plant.scale.viscous, cfg.plant.scale.coulomb
    want = [a1, a2, a3, p.mass_matrix(0.0)[1] - a2, VISCOUS[0] * sv, VISCOUS[1] * sv, COULOMB[0] * sc,
            COULOMB[1] * sc]
    assert true_parameters(sets) == pytest.approx(want, rel=1e-12)


def smoothed_run(sets: list[str], duration_s: float):
    """A closed-loop PID run on the emulator's plant, smoothed as `hil identify` smooths a log:
    the torque over [t_k, t_k+1] is the one sent at k − 1 (what the drive reports at SYNC k)."""
    r = run(load(None, ["controller.kind=pid", *sets]), duration_s=duration_s)
    tau_act = np.vstack([np.zeros((1, 2)), r.tau[:-1]])
    return smooth(r.q, tau_act, np.ones(r.q.shape, dtype=bool), 0.001, CUTOFF_HZ)


@pytest.mark.parametrize("plant", PLANTS, ids=lambda p: "-".join(map(str, p)))
def test_identifies_the_true_base_parameters_and_predicts_a_run_it_did_not_see(plant: tuple) -> None:
    sets = plant_sets(*plant)
    found = smoothed_run(["trajectory.kind=excitation", *sets], 32.0)
    f = fit(*found.rows(), correlation_length(CUTOFF_HZ, 0.001))
    truth = true_parameters(sets)
    error = np.abs(f.theta / truth - 1.0)
    report = dict(zip(PARAMETERS, np.round(100 * error, 3), strict=True))
    assert np.all(error[:4] < 0.05), report     # inertial: 5 %
    assert np.all(error[4:] < 0.10), report     # friction: 10 %
    assert f.condition < 10.0
    other = smoothed_run(["trajectory.kind=eight", *sets], 12.0)   # another path, never fitted
    pred = regressor(other.q[:, 1], other.v, other.a) @ f.theta
    err = (other.tau - pred)[other.use]
    assert np.sqrt(np.mean(err ** 2) / np.mean(other.tau[other.use] ** 2)) < 0.05


@pytest.fixture(scope="module")
def identified() -> dict[str, object]:
    """The `model` section `hil identify` would write from a PID excitation run on TRACKING_PLANT, as
    dotted keys."""
    found = smoothed_run(["trajectory.kind=excitation", *plant_sets(*TRACKING_PLANT)], 32.0)
    f = fit(*found.rows(), correlation_length(CUTOFF_HZ, 0.001))
    return {f"model.{k}": v for k, v in Identified((), CUTOFF_HZ, f).model().items()}


@pytest.mark.parametrize(("kind", "better_by"), [("computed_torque", 2.0), ("pid_ff", 2.0), ("dtsmnac", 1.0)])
def test_the_identified_model_tracks_better_than_the_papers(identified: dict[str, object], kind: str,
                                                            better_by: float) -> None:
    """The issue's bar on clean encoders (measured 2.43×, 2.72×, 1.57×): the last lap's RMS error with the
    paper's constants over the one with the identified model."""
    cfg = load(None, [f"controller.kind={kind}", *plant_sets(*TRACKING_PLANT)])
    paper = last_lap_um(run(cfg, duration_s=22.0))
    ours = last_lap_um(run(override(cfg, identified), duration_s=22.0))
    assert paper / ours >= better_by, (paper, ours)


def hil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil", *args], capture_output=True, text=True, timeout=600,
                          cwd=ROOT)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An excitation run and an ellipse run of one off-nominal plant, as logs."""
    d = tmp_path_factory.mktemp("identify")
    sets = [a for s in plant_sets(1.17, 0.91, 1.45, 1.9, 0.5) for a in ("--set", s)]
    for name, extra in (("excitation", ["--set", "trajectory.kind=excitation", "--duration", "22"]),
                        ("ellipse", ["--duration", "12"])):
        log = str(d / f"{name}.mcap")
        out = hil("run", "--controller", "pid", *sets, *extra, "--no-progress", "--log", log)
        assert out.returncode == 0, out.stderr
    return d


def test_the_command_writes_a_profile_every_controller_loads_and_validates_it(runs: Path) -> None:
    profile = runs / "arm.yaml"
    out = hil("identify", str(runs / "excitation.mcap"), "--out", str(profile),
              "--validate", str(runs / "ellipse.mcap"), "--json")
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert set(r["parameters"]) == set(PARAMETERS)
    assert all(p["std"] > 0.0 for p in r["parameters"].values())
    assert r["condition_number"] < 10.0 and "torque actual" in r["torque"]
    assert r["validation"]["relative_error"] < 0.05
    assert Path(r["validation"]["plot"]).stat().st_size > 10_000
    text = profile.read_text()
    assert text.startswith("# Identified by `hil identify`") and str(runs / "excitation.mcap") in text
    cfg = load(profile)
    assert cfg.model.form == "base"
    truth = true_parameters(plant_sets(1.17, 0.91, 1.45, 1.9, 0.5))
    got = np.array([cfg.model.a1_kgm2, cfg.model.a2_kgm2, cfg.model.a3_kgm2, cfg.model.b_kgm2,
                    *cfg.model.viscous_nms_rad, *cfg.model.coulomb_nm])
    assert np.all(np.abs(got / truth - 1.0) < [0.05] * 4 + [0.1] * 4)
    human = hil("identify", str(runs / "excitation.mcap"), "--out", str(runs / "again.yaml"))
    assert human.returncode == 0 and "condition number" in human.stdout and "viscous1" in human.stdout


@pytest.mark.parametrize(("sets", "says"), [
    (["--duration", "3"], "too short"),
    (["--duration", "8", "--set", "trajectory.kind=excitation",
      "--set", "trajectory.excitation.centre_rad=[0.9, 1.0]",
      "--set", "trajectory.excitation.amplitude_rad=[1.0, 1e-4]"], "joint 2 never moved"),
    (["--duration", "10", "--set", "trajectory.period_s=5000"], "no excitation"),
])
def test_a_log_that_cannot_identify_the_arm_is_one_line_and_exit_2(tmp_path: Path, sets: list[str],
                                                                    says: str) -> None:
    log = tmp_path / "bad.mcap"
    assert hil("run", "--controller", "pid", *sets, "--no-progress", "--log", str(log)).returncode == 0
    out = hil("identify", str(log), "--out", str(tmp_path / "p.yaml"))
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and says in out.stderr, out.stderr
    assert not (tmp_path / "p.yaml").exists()


def test_not_a_log_is_one_line_and_exit_2(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    out = hil("identify", str(junk), "--out", str(tmp_path / "p.yaml"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1
