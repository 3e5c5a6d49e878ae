"""pyproject.toml (the wheel's contents): a non-editable install must carry every file the code
reads at run time (a robot PC may `pip install` the project instead of using the README's
editable venv)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NEEDED = ("configs/default.yaml", "configs/robot-can0.yaml", "configs/sr800.dbc", "numeric/jit.py",
          "hil/runtime/loop.py", "hil/log/mcapio.py", "hil/offline/summary.py", "drivers/canopen_master.py",
          "hil/live/sr800-hil.json")


def test_the_wheel_carries_the_configs_the_dbc_and_the_entry_points(tmp_path: Path) -> None:
    # built from a copy: setuptools leaves build/ in the tree it builds, which a later build reuses
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "logs", "__pycache__", ".*_cache", ".hypothesis", "*.mcap"))
    out = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(src)],
                   check=True, capture_output=True)
    (wheel,) = out.glob("*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        entry_points = next(z.read(n).decode() for n in names if n.endswith("entry_points.txt"))
    missing = [n for n in NEEDED if n not in names]
    assert not missing, missing
    # CI's User-Mode Linux tooling (and its C shim) stays in the repository
    assert not [n for n in names if n.endswith(".c") or n.startswith(("tools/", "tests/", "bench/"))]
    assert "sr800sim = drivers.sr800sim.bus:SR800SimBus" in entry_points
    assert "hil = hil.entry:main" in entry_points
