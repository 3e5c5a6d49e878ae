"""numeric/jit.py and numeric/aot.py: the kernels are never stale, locked to their signature,
and the ahead-of-time module computes exactly what numba's JIT computes."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.sr800sim.plant import _substeps

ROOT = Path(__file__).resolve().parents[1]

# one DTSMNAC step from rest, printed exactly: it goes through the compiled _step, which calls
# the nominal model's kernels in another file
STEP = """
import sys, numpy as np
sys.path.insert(0, '.')
import configs
from controller.base import Samples
from controller.factory import make_controller
c = make_controller(configs.load(sys.argv[1]))
q = np.array([1.0, 1.0])
c.reset(q)
print(repr(c.step(q, q + 1e-6, q + 2e-6, np.zeros(2), Samples()).tolist() + c.internals.tolist()))
"""


def step_in(tree: Path, cache_dir: Path | None = None, kernels: str = "jit") -> str:
    """The probe's output in `tree` on numba's JIT with its own cache (default) or a fresh
    one (cache_dir), or with kernels="aot" on whatever module the tree has built."""
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("HIL_KERNELS", None)
    if kernels == "jit":
        env["HIL_KERNELS"] = "jit"
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    out = subprocess.run([sys.executable, "-c", STEP, str(ROOT / "configs/default.yaml")], cwd=tree,
                         capture_output=True, text=True, timeout=300, check=True, env=env)
    return out.stdout


# An edit to one of nominal.py's kernels that changes DTSMNAC's torque.
EDIT = ("    c = math.cos(q2)\n", "    c = math.cos(q2) * 1.5\n")


def test_an_edit_to_a_called_kernel_recompiles_its_callers(tmp_path: Path) -> None:
    """numba checks a cached kernel against its own file only; _step (dtsmnac.py) calls
    nominal.py's kernels, so an edit there must not load the stale _step from the cache."""
    copy_pure_tree(tmp_path)
    before = step_in(tmp_path)
    assert step_in(tmp_path) == before                      # loaded from the cache: same result
    assert list((tmp_path / "controller" / "__pycache__").glob("dtsmnac._step-*.nbi"))
    nominal = tmp_path / "controller" / "nominal.py"
    text = nominal.read_text()
    assert EDIT[0] in text
    nominal.write_text(text.replace(*EDIT))
    after = step_in(tmp_path)
    assert after != before
    assert after == step_in(tmp_path, cache_dir=tmp_path / "fresh")   # all of it recompiled


def copy_pure_tree(dest: Path) -> None:
    for pkg in ("configs", "controller", "drivers", "numeric"):
        shutil.copytree(ROOT / pkg, dest / pkg, ignore=shutil.ignore_patterns("__pycache__", "_aot_*"))


def in_tree(tree: Path, code: str, **env: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, capture_output=True, text=True,
                         timeout=300, check=True, env={**os.environ, **env})
    return out.stdout


KERNELS_USED = ("import sys; sys.path.insert(0, '.'); import numeric.jit as j, controller.dtsmnac, "
                "drivers.sr800sim.plant; "
                "print('ahead-of-time' if j.aot_in_use() else 'numba JIT', 'numba' in sys.modules)")


def test_the_ahead_of_time_module_is_used_without_numba_and_an_edit_makes_it_stale(tmp_path: Path) -> None:
    """Built, it replaces numba entirely (no numba import at all); after an edit to any pure
    source its stamp no longer matches, so the edited code runs on the JIT, never the old
    machine code."""
    copy_pure_tree(tmp_path)
    assert in_tree(tmp_path, KERNELS_USED) == "numba JIT True\n"
    jit_step = step_in(tmp_path)
    subprocess.run([sys.executable, "-m", "numeric.aot"], cwd=tmp_path, check=True, timeout=600,
                   capture_output=True)
    assert len(list((tmp_path / "numeric").glob("_aot_*.so"))) == 1
    assert in_tree(tmp_path, KERNELS_USED) == "ahead-of-time False\n"
    assert step_in(tmp_path, kernels="aot") == jit_step
    nominal = tmp_path / "controller" / "nominal.py"
    nominal.write_text(nominal.read_text().replace(*EDIT))
    assert in_tree(tmp_path, KERNELS_USED) == "numba JIT True\n"
    assert step_in(tmp_path, kernels="aot") != jit_step


def test_the_stamp_covers_every_pure_source_subpackages_included() -> None:
    """The emulator's plant kernel lives in drivers/sr800sim: an edit there must make the
    ahead-of-time module stale too (the stamp once read only the packages' top level)."""
    from numeric import jit

    stamped = {name for name, _ in jit._sources_stamp()}
    for pure in ("drivers/sr800sim/plant.py", "drivers/sr800sim/drive.py", "controller/trajectory.py",
                 "numeric/jit.py"):
        assert pure in stamped


def test_a_loop_kernel_refuses_an_argument_it_was_not_compiled_for() -> None:
    """No compilation inside the loop: a wrong dtype or layout raises instead."""
    x, c, dist = np.zeros(4), np.ones(12), np.zeros((0, 6))
    _substeps(x, c, dist, 0.0, 0.0, 0.0, 1e-4, 0, 1)
    with pytest.raises(TypeError):
        _substeps(x.astype(np.float32), c, dist, 0.0, 0.0, 0.0, 1e-4, 0, 1)
    with pytest.raises(TypeError):
        _substeps(np.zeros(8)[::2], c, dist, 0.0, 0.0, 0.0, 1e-4, 0, 1)   # not contiguous


def test_the_guard_names_the_kernel_the_argument_and_what_it_got() -> None:
    from numeric.jit import argument_types, guarded

    assert argument_types("UniTuple(f8, 2)(f8, f8[:, ::1], i8[::1])") == ["f8", "f8[:, ::1]", "i8[::1]"]
    calls = []
    f = guarded(lambda *a: calls.append(a) or 7, "probe", "void(f8, f8[:, ::1], i8[:])")
    assert f(1.0, np.zeros((2, 3)), np.zeros(4, np.int64)[::2]) == 7 and len(calls) == 1
    strided = r"probe: argument 1 must be f8\[:, ::1\], got float64\[2-D, strided\]"
    with pytest.raises(TypeError, match=strided):
        f(1.0, np.zeros((3, 2)).T, np.zeros(2, np.int64))
    with pytest.raises(TypeError, match=r"argument 2 must be i8\[:\], got float64\[1-D, C\]"):
        f(1.0, np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(TypeError, match="argument 1 must be f8\\[:, ::1\\], got list"):
        f(1.0, [[0.0]], np.zeros(2, np.int64))
    assert len(calls) == 1


RUN = ["-m", "hil", "run", "--no-progress", "--duration", "2", "--set", "faults.drop_rate=0.02",
       "--set", "plant.encoder_noise_counts=1", "--set", "faults.encoder_glitch_rate=0.005"]


@pytest.mark.parametrize("controller", ["dtsmnac", "pid", "pid_ff", "computed_torque"])
def test_runs_on_the_ahead_of_time_kernels_are_bit_identical_to_runs_on_the_jit(tmp_path: Path,
                                                                                 controller: str) -> None:
    """The default path (built by scripts/setup; built here if missing) against numba's JIT:
    every record and frame of a noisy, lossy run is the same."""
    subprocess.run([sys.executable, "-m", "numeric.aot"], cwd=ROOT, check=True, timeout=600,
                   capture_output=True)
    logs = {}
    for kernels in ("aot", "jit"):
        env = {k: v for k, v in os.environ.items() if k != "HIL_KERNELS"}
        if kernels == "jit":
            env["HIL_KERNELS"] = "jit"
        logs[kernels] = tmp_path / f"{kernels}.mcap"
        subprocess.run([sys.executable, *RUN, "--controller", controller, "--log", str(logs[kernels])],
                       cwd=ROOT, env=env, check=True, timeout=300, capture_output=True)
    diff = subprocess.run([sys.executable, "-m", "tools.logdiff", str(logs["aot"]), str(logs["jit"])],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert diff.stdout.strip().splitlines()[-1] == "identical", diff.stdout
