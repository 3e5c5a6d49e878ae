"""`hil doctor --eds FILE`: the shipped EDS passes; one without 0x6071 or 0x1A00 fails, naming
every missing object with a fix line, exit 1; a file that is no EDS is bad input, exit 2, and
so is one past the bounds (a FIFO, a device, too large, too many objects or sub-indices),
in bounded time and memory."""

from __future__ import annotations

import configparser
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import configs
from configs import ConfigError
from drivers.dcffile import MAX_BYTES, MAX_SECTIONS, MAX_SUBS, Eds
from drivers.sr800sim.eds import SHIPPED
from hil.runtime.edscheck import check_eds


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


def test_a_fifo_a_device_or_a_huge_file_is_refused_unread(tmp_path: Path) -> None:
    fifo = tmp_path / "drive.eds"
    os.mkfifo(fifo)   # nobody writes to it: a blocking open would wait forever
    huge = tmp_path / "huge.eds"
    huge.write_bytes(SHIPPED.read_bytes() + b";" * MAX_BYTES)
    for path, says in ((fifo, "not a regular file"), (Path("/dev/zero"), "not a regular file"),
                       (huge, f"larger than {MAX_BYTES} bytes")):
        r = doctor(path)
        assert (r.returncode, r.stdout) == (2, ""), r.stderr
        assert r.stderr == f"hil doctor: --eds {path}: {says}\n"


def test_a_compact_sub_object_count_past_cia_306_is_one_line(tmp_path: Path) -> None:
    text = SHIPPED.read_text().replace("[1A00]\n", "[1A00]\nCompactSubObj=1000000000\n", 1)
    path = tmp_path / "bomb.dcf"
    path.write_text(text)
    assert path.stat().st_size < 9000   # the shipped EDS and one line
    r = doctor(path)
    assert (r.returncode, r.stdout) == (2, ""), r.stderr
    assert r.stderr == (f"hil doctor: --eds {path}: [1A00] CompactSubObj=1000000000: expected 0..{MAX_SUBS} "
                        "sub-indices (CiA 306)\n")


def test_too_many_sections_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "many.eds"
    path.write_text(SHIPPED.read_text() + "".join(f"[x{i}]\n" for i in range(MAX_SECTIONS)))
    r = doctor(path)
    assert r.returncode == 2
    assert r.stderr == f"hil doctor: --eds {path}: more than {MAX_SECTIONS} sections (objects)\n"


def test_compact_sub_objects_stand_for_their_subs_without_being_spelled_out() -> None:
    text = SHIPPED.read_text().replace("[1A00]\n", f"[1A00]\nCompactSubObj={MAX_SUBS}\n", 1)
    eds = Eds(text, "x.dcf")
    assert eds.variable(0x1A00, MAX_SUBS) is eds.compact[0x1A00][1]
    assert eds.variable(0x1A00, MAX_SUBS + 1) is None
    assert eds.variable(0x1A00, 1)["parametername"] != eds.variable(0x1A00, MAX_SUBS)["parametername"]
    assert len(eds.objects) < 100


sections = st.sampled_from(["DeviceInfo", "1A00", "1A00sub1", "6071", "zz", "1600sub", "FFFFFFFFF"])
names = st.sampled_from(["CompactSubObj", "ObjectType", "DataType", "AccessType", "PDOMapping", "", "x"])
lines = names.flatmap(lambda k: st.builds(lambda v: f"{k}={v}",
                                          st.text(max_size=12) | st.integers(-2, 10**12).map(str)))


@settings(max_examples=300)
@given(st.lists(st.tuples(sections, st.lists(lines, max_size=4)), max_size=8) | st.text(max_size=300).map(
    lambda t: [(t, [])]))
def test_any_text_is_checked_or_one_config_error(doc: list[tuple[str, list[str]]]) -> None:
    text = "".join(f"[{name}]\n" + "".join(f"{ln}\n" for ln in body) for name, body in doc)
    try:
        results = check_eds(text, "x.eds", configs.load())
    except ConfigError as err:
        assert "\n" not in str(err) and str(err).startswith("--eds x.eds: ")
        return
    assert results and all(status in ("ok", "fail") for _, status, _, _ in results)
