"""The `model` section: its default is eq. (2) as printed, every model-based controller reads
it, and a model that is no arm (M̂ not positive definite over the workspace) is refused."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from configs import ConfigError, load, to_dict
from controller import nominal
from controller.base import ControlTask
from controller.factory import make_controller
from controller.pid import derive_gains

# eq. (2) as printed (docs/design.md §4): what the default must reproduce, float for float.
PRINTED = {"M11": (1.7277, 0.1908), "M12": (0.0918, 0.0954), "M21": (0.3340, 0.3418), "M22": 0.9184,
           "C11": 31.8192, "C22": 12.5783, "CS12": 0.0954, "CS21": 0.3418, "F": (1.0256, 1.7842)}


def test_the_default_model_is_eq_2_as_printed_bit_for_bit() -> None:
    m = nominal.coefficients(load().model)
    p = PRINTED
    assert (m[nominal.M11_0], m[nominal.M11_C]) == p["M11"]
    assert (m[nominal.M12_0], m[nominal.M12_C]) == p["M12"]
    assert (m[nominal.M21_0], m[nominal.M21_C]) == p["M21"]
    assert m[nominal.M22_0] == p["M22"]
    assert (m[nominal.B1], m[nominal.B2]) == (p["C11"], p["C22"])
    assert (m[nominal.C_S12], m[nominal.C_S21]) == (p["CS12"], p["CS21"])
    assert (m[nominal.FC1], m[nominal.FC2]) == p["F"]


def test_form_base_is_symmetric_and_its_coriolis_is_christoffels() -> None:
    """M̂ = M̂ᵀ and Ṁ − 2Ĉ skew-symmetric (Ĉ without its viscous diagonal)."""
    m = nominal.coefficients(load(None, ["model.form=base"]).model)
    v1, v2 = 0.7, -1.3
    for q2 in np.linspace(-2.5, 2.5, 11):
        m11, m12, m21, m22 = nominal.mass_matrix(m, float(q2))
        assert m12 == m21
        c11, c12, c21, c22 = nominal.coriolis(m, float(q2), v1, v2)
        c = np.array([[c11 - m[nominal.B1], c12], [c21, c22 - m[nominal.B2]]])
        bs = m[nominal.C_S12] * math.sin(q2)
        mdot = np.array([[-2.0 * bs * v2, -bs * v2], [-bs * v2, 0.0]])
        n = mdot - 2.0 * c
        assert np.allclose(n + n.T, 0.0, atol=1e-12)


@pytest.mark.parametrize("kind", ["pid", "pid_ff", "computed_torque", "dtsmnac"])
def test_every_model_based_controller_reads_the_model(kind: str) -> None:
    """A heavier model changes each controller's first torque on the same input."""
    q, q_ref = np.array([1.0, 1.0]), np.array([1.0001, 0.9999])
    from controller.base import Samples

    out = []
    for sets in ([], ["model.a1_kgm2=3.0", "model.a3_kgm2=1.8", "model.viscous_nms_rad=[20.0, 8.0]"]):
        ctrl = make_controller(load(None, [f"controller.kind={kind}", *sets]))
        ctrl.reset(q)
        samples = Samples()
        for _ in range(3):
            tau = ctrl.step(q, q_ref, q_ref, ctrl.tau, samples).copy()
        out.append(tau)
    assert not np.array_equal(out[0], out[1])


def test_pids_gain_rule_reads_the_models_inertia_and_damping() -> None:
    cfg = load(None, ["model.a3_kgm2=1.8368", "model.viscous_nms_rad=[31.8192, 0.0]"])
    kp, _, kd, w = derive_gains(cfg.controller.pid, ControlTask.of(cfg))
    assert kp[1] == pytest.approx(3.0 * 1.8368 * w * w)
    assert kd[1] == pytest.approx(3.0 * 1.8368 * w)
    assert all(type(g) is float for g in kp + kd)   # numpy scalars would slow every step


@pytest.mark.parametrize("sets", [
    ["model.form=base", "model.a3_kgm2=0.01"],                 # det < 0 at q2 = 0
    ["model.b_kgm2=2.0"],                                       # M11 < 0 near q2 = ±π
    ["model.form=base", "model.a2_kgm2=1.5"],
])
def test_a_model_that_is_no_arm_is_a_config_error_naming_the_key(sets: list[str]) -> None:
    with pytest.raises(ConfigError, match=r"config key 'model': the mass matrix is not positive definite"):
        load(None, sets)


def test_only_the_workspace_counts(tmp_path: Path) -> None:
    """det M̂ is smallest where |cos q2| is largest: at q2 = 0 (straight arm). A joint 2 kept
    away from 0 may carry a model that would fail there."""
    bad = ["model.form=base", "model.a1_kgm2=0.2", "model.a2_kgm2=0.1", "model.a3_kgm2=0.3",
           "model.b_kgm2=0.2"]
    with pytest.raises(ConfigError):
        load(None, bad)
    joints = load().joints
    lim = [math.pi / 2 - 0.2, math.pi / 2 + 0.2]
    profile = tmp_path / "bent.yaml"
    profile.write_text(yaml.safe_dump({"joints": [to_dict(joints[0]), {**to_dict(joints[1]),
                                                                      "position_limit_rad": lim}]}))
    cfg = load(profile, bad)
    assert cfg.model.form == "base"


def test_the_cli_says_it_in_one_line_and_exits_2() -> None:
    r = subprocess.run([sys.executable, "-m", "hil", "run", "--set", "model.form=base", "--set",
                        "model.a3_kgm2=0.01"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "model" in r.stderr and "Traceback" not in r.stderr
