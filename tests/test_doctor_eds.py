"""`hil doctor --eds FILE`: the shipped EDS passes; one without 0x6071 or 0x1A00 fails, naming
every missing object with a fix line, exit 1; a file that is no EDS is bad input, exit 2."""

from __future__ import annotations

import configparser
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.sr800sim.eds import SHIPPED


def doctor(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hil.cli", "doctor", "--eds", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def without(tmp_path: Path, index: str) -> Path:
    eds = configparser.RawConfigParser(interpolation=None)
    eds.optionxform = str
    eds.read(SHIPPED)
    for name in list(eds.sections()):
        if name.upper() == index or name.upper().startswith(index + "SUB"):
            eds.remove_section(name)
    out = tmp_path / f"no-{index}.eds"
    with out.open("w") as f:
        eds.write(f)
    return out


def test_the_shipped_eds_passes_every_check() -> None:
    r = doctor(SHIPPED)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    assert lines[-1] == "all checks passed"
    assert all(line.startswith("OK ") for line in lines[:-1])
    named = {line.split()[1] for line in lines[:-1]}
    assert {"0x6040:0", "0x6041:0", "0x6064:0", "0x6071:0", "0x6077:0", "0x1A00:3", "0x1600:2"} <= named


@pytest.mark.parametrize(
    ("index", "missing"),
    [
        ("6071", ["0x6071:0"]),
        ("1A00", ["0x1A00:0", "0x1A00:1", "0x1A00:2", "0x1A00:3"]),
    ],
)
def test_an_eds_without_an_object_names_each_missing_one(
    tmp_path: Path, index: str, missing: list[str]
) -> None:
    r = doctor(without(tmp_path, index))
    assert r.returncode == 1, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    failed = [line.split()[1] for line in lines if line.startswith("FAIL")]
    assert failed == missing
    for name in missing:
        at = next(i for i, line in enumerate(lines) if line.startswith("FAIL") and line.split()[1] == name)
        assert "missing" in lines[at] and lines[at + 1].strip().startswith("fix: ")
    assert lines[-1] == "not ready: fix the FAIL lines"


def test_a_wrong_type_or_access_fails_too(tmp_path: Path) -> None:
    text = SHIPPED.read_text().replace(
        "[6071]\nParameterName=Target torque\nObjectType=0x7\nDataType=0x0003\nAccessType=rww",
        "[6071]\nParameterName=Target torque\nObjectType=0x7\nDataType=0x0004\nAccessType=ro",
    )
    path = tmp_path / "bad.eds"
    path.write_text(text)
    r = doctor(path)
    assert r.returncode == 1
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("FAIL")]
    assert "0x6071:0" in line and "INTEGER32, the bridge needs INTEGER16" in line and "access ro" in line


@pytest.mark.parametrize("content", [b"", b"\x00\xff garbage", b"[FileInfo]\nFileName=x\n"])
def test_a_file_that_is_no_eds_is_bad_input(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "x.eds"
    path.write_bytes(content)
    r = doctor(path)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith(f"hil doctor: --eds {path}: not an EDS/DCF") and r.stderr.count("\n") == 1
