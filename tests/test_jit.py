"""numeric/jit.py: compiled kernels are cached, never stale, and locked to their signature."""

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


def step_in(tree: Path, cache_dir: Path | None = None) -> str:
    """The probe's output in `tree`, with its own cache (default) or a fresh one (cache_dir)."""
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    out = subprocess.run([sys.executable, "-c", STEP, str(ROOT / "configs/default.yaml")], cwd=tree,
                         capture_output=True, text=True, timeout=300, check=True, env=env)
    return out.stdout


def test_an_edit_to_a_called_kernel_recompiles_its_callers(tmp_path: Path) -> None:
    """numba checks a cached kernel against its own file only; _step (dtsmnac.py) calls
    nominal.py's kernels, so an edit there must not load the stale _step from the cache."""
    for pkg in ("configs", "controller", "drivers", "numeric"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = step_in(tmp_path)
    assert step_in(tmp_path) == before                      # loaded from the cache: same result
    assert list((tmp_path / "controller" / "__pycache__").glob("dtsmnac._step-*.nbi"))
    nominal = tmp_path / "controller" / "nominal.py"
    text = nominal.read_text()
    assert "M22_0 = 0.9184\n" in text
    nominal.write_text(text.replace("M22_0 = 0.9184\n", "M22_0 = 1.91840\n"))
    after = step_in(tmp_path)
    assert after != before
    assert after == step_in(tmp_path, cache_dir=tmp_path / "fresh")   # all of it recompiled


def test_a_loop_kernel_refuses_an_argument_it_was_not_compiled_for() -> None:
    """No compilation inside the loop: a wrong dtype or layout raises instead."""
    x, c, dist = np.zeros(4), np.ones(12), np.zeros((0, 6))
    _substeps(x, c, dist, 0.0, 0.0, 0.0, 1e-4, 0, 1)
    with pytest.raises(TypeError):
        _substeps(x.astype(np.float32), c, dist, 0.0, 0.0, 0.0, 1e-4, 0, 1)
    with pytest.raises(TypeError):
        _substeps(np.zeros(8)[::2], c, dist, 0.0, 0.0, 0.0, 1e-4, 0, 1)   # not contiguous
