"""The core install as a robot PC gets it (issue 29): a fresh virtualenv with the wheel and only
the core dependencies (no extra) runs a loop, reads its log and checks the machine; every
command that needs an extra says in one line which one, exit 2, never a traceback."""

from __future__ import annotations

import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from hil.extras import EXTRAS

ROOT = Path(__file__).resolve().parents[1]
CORE = {"python-can", "numpy", "numba", "pyyaml", "mcap", "zstandard"}
OPTIONAL = {"matplotlib", "pyarrow", "optuna", "distributed", "dask", "websockets", "foxglove-sdk", "pandas"}

pytestmark = pytest.mark.slow


def _wheel(tmp: Path) -> Path:
    src = tmp / "src"   # built from a copy: setuptools leaves build/ in the tree it builds
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "logs", "__pycache__", ".*_cache", ".hypothesis", "*.mcap",
        "_aot_*"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp / "wheel"),
                    str(src)], check=True, capture_output=True)
    (wheel,) = (tmp / "wheel").glob("*.whl")
    return wheel


@pytest.fixture(scope="module")
def core(tmp_path_factory) -> Path:
    """A venv with `pip install sr800-hil` (from the wheel): the core dependencies only. Its
    bin/ folder."""
    tmp = tmp_path_factory.mktemp("core")
    env = tmp / "venv"
    venv.create(env, with_pip=True)
    py = env / "bin" / "python"
    subprocess.run([py, "-m", "pip", "install", "-q", str(_wheel(tmp))], check=True, capture_output=True)
    return env / "bin"


def hil(core: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([core / "hil", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def one_line(r: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    return r.stderr.strip()


def test_the_core_install_has_no_extra(core: Path) -> None:
    listed = subprocess.run([core / "python", "-m", "pip", "list", "--format", "freeze"], capture_output=True,
                            text=True, check=True).stdout.lower()
    names = {line.split("==")[0].replace("_", "-") for line in listed.splitlines()}
    assert names >= CORE and not OPTIONAL & names, sorted(names)


def test_the_core_install_runs_inspects_and_checks(core: Path, tmp_path: Path) -> None:
    r = hil(core, "run", "--duration", "1", "--log", "run.mcap", cwd=tmp_path)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "run.mcap" in r.stdout
    r = hil(core, "inspect", "run.mcap", "--json", cwd=tmp_path)
    assert r.returncode == 0 and '"cycles": 1000' in r.stdout, r.stderr
    r = hil(core, "doctor", cwd=tmp_path)   # this machine may fail a check (no CAN, no RT): exit 1
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr and "kernel" in r.stdout, r.stderr
    for args in (["replay", "run.mcap"], ["export", "run.mcap", "--format", "csv"], ["config"],
                 ["compare", "run.mcap", "run.mcap"], ["recover", "run.mcap", "--out", "r.mcap"]):
        r = hil(core, *args, cwd=tmp_path)
        assert r.returncode == 0, (args, r.stderr)


@pytest.mark.parametrize(("args", "command", "extra"), [
    (["plot", "run.mcap"], "plot", "plot"),
    (["compare", "run.mcap", "run.mcap", "--out", "cmp"], "compare --out", "plot"),
    (["sweep", "spec.yaml", "--out", "out"], "sweep", "study"),
    (["tune", str(ROOT / "studies" / "tune.yaml"), "--out", "out"], "tune", "study"),
    (["view", "run.mcap"], "view", "live"),
    (["run", "--live", "0", "--duration", "1"], "run --live", "live"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_a_command_without_its_extra_names_it_in_one_line(core: Path, tmp_path: Path, args: list[str],
                                                          command: str, extra: str) -> None:
    (tmp_path / "run.mcap").write_bytes(b"")   # never read: the extra is checked first
    (tmp_path / "spec.yaml").write_text("grid: {controller.kind: [pid]}\n")
    r = hil(core, *args, cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "", r.stdout
    line = one_line(r)
    assert line.startswith(f"hil {command}: needs the [{extra}] extra (")
    assert line.endswith(f"not installed): pip install 'sr800-hil[{extra}]'")
    assert not list(tmp_path.glob("out*")) and not (tmp_path / "cmp").exists()


def test_every_extra_the_cli_names_is_one_of_the_packages_extras() -> None:
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(EXTRAS) <= set(extras) and "all" in extras
    for name in EXTRAS:
        assert f"sr800-hil[{name}]" in readme_install(), name
    assert set(EXTRAS) <= set(extras["all"][0].split("[")[1].rstrip("]").split(","))


def readme_install() -> str:
    text = (ROOT / "README.md").read_text()
    return text[text.index("## Install"):].split("\n## ", 1)[0]
