"""hil/sweep/spec.py and hil/tune/spec.py: sweep and tune specs are outside input: a FIFO, a
device, a huge file, an alias bomb, a study of 10⁹ points are each refused with one line and
exit 2, in bounded time and memory (the point count is computed from the axes' lengths before
anything is built), and no error line is built from a whole value."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from configs.build import SHORT_CHARS, short
from configs.files import MAX_BYTES
from hil.sweep.spec import MAX_LINE, MAX_POINTS, SpecError, expand
from hil.tune.spec import parse

ROOT = Path(__file__).resolve().parent.parent
KEYS = [f"plant.scale.{k}" for k in ("inertia", "viscous", "coulomb")] + [
    "plant.payload_kg", "plant.substeps", "controller.kind", "trajectory.kind", "trajectory.period_s",
    "faults.drop_rate"]
TUNE = {"trials": 3, "train": {"nominal": {}}, "heldout": {"eight": {"trajectory.kind": "eight"}},
        "controllers": {"pid": {"set": {"controller.kind": "pid"},
                                "space": {"controller.pid.bandwidth_hz": {"low": 3, "high": 30}}}}}


def study(command: str, spec: Path | str, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil.cli", command, str(spec), "--out", str(out), *extra],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)


def one_line(proc: subprocess.CompletedProcess[str], command: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"hil {command}: "), proc.stderr
    return proc.stderr


def alias_bomb(levels: int) -> str:
    """A list of grid values the last of which is 9**levels strings once expanded, in a few
    hundred bytes: each anchored list holds the previous one nine times."""
    names = "abcdefghij"[:levels]
    items = ["&a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    items += [f"&{n} [" + ", ".join([f"*{p}"] * 9) + "]" for p, n in zip(names, names[1:], strict=False)]
    return "[" + ", ".join(items) + "]"


@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_a_fifo_a_device_and_a_huge_file_are_refused_unread(command, tmp_path):
    fifo = tmp_path / "spec.fifo"
    os.mkfifo(fifo)   # nobody writes to it: a reader that opened it blocking would wait forever
    huge = tmp_path / "huge.yaml"
    huge.write_text("# " + "x" * MAX_BYTES + "\n")
    for path, says in ((fifo, "not a regular file"), ("/dev/zero", "not a regular file"),
                       (tmp_path, "not a regular file"), (huge, f"larger than {MAX_BYTES} bytes")):
        line = one_line(study(command, path, tmp_path / "out"), command)
        assert f"{path}: {says}" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_an_alias_bomb_is_refused_by_its_expanded_size(command, tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(f"grid:\n  plant.payload_kg: {alias_bomb(9)}\n")   # 9**9 = 387 million strings
    assert path.stat().st_size < 500
    line = one_line(study(command, path, tmp_path / "out"), command)
    assert "more than 100000 values once its aliases are expanded" in line


def test_a_large_value_in_an_error_line_is_cut_short(tmp_path):
    path = tmp_path / "big.yaml"
    # within the expanded-size bound (9**3 strings), and a 100 KB string: neither is a valid value
    path.write_text(f"grid:\n  plant.payload_kg: [{alias_bomb(3)}]\n  controller.kind: [{'p' * 100_000}]\n")
    line = one_line(study("sweep", path, tmp_path / "out"), "sweep")
    assert "point 0" in line and len(line) < 6 * SHORT_CHARS, line


@pytest.mark.parametrize(("spec", "key", "count"), [
    ({"grid": {k: list(range(10)) for k in KEYS}}, f"grid.{KEYS[0]}", 10**9),
    ({"seeds": 10**9}, "seeds", 10**9),
    ({"random": {"draws": 10**9, "keys": {"plant.payload_kg": {"uniform": [0, 1]}}}}, "random.draws", 10**9),
    ({"grid": {"plant.payload_kg": [1, 2]}, "seeds": 50_001}, "seeds", 100_002),
])
def test_a_study_of_too_many_points_is_one_line_naming_the_key(spec, key, count, tmp_path):
    path = tmp_path / "many.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    line = one_line(study("sweep", path, tmp_path / "out"), "sweep")
    assert line.startswith(f"hil sweep: spec: {key}: {count} points (") and f"the {MAX_POINTS}" in line


def test_a_tune_of_too_many_runs_is_one_line_naming_trials(tmp_path):
    path = tmp_path / "tune.yaml"
    path.write_text(yaml.safe_dump({**TUNE, "trials": 10**9}))
    line = one_line(study("tune", path, tmp_path / "o"), "tune")
    assert line.startswith("hil tune: spec: trials: 1000000002 runs (")
    path.write_text(yaml.safe_dump(TUNE))
    line = one_line(study("tune", path, tmp_path / "o", "--trials", str(MAX_POINTS)), "tune")
    assert f"hil tune: spec: --trials: {MAX_POINTS + 2} runs (" in line


@settings(max_examples=60)
@given(st.lists(st.integers(1, 4), max_size=3), st.integers(1, 10**12) | st.integers(1, 3),
       st.integers(1, 10**12) | st.integers(1, 3))
def test_the_point_count_is_checked_before_anything_is_built(axes, draws, seeds):
    spec = {"grid": {KEYS[i]: [1.0 + j / 10 for j in range(n)] for i, n in enumerate(axes)},
            "random": {"draws": draws, "keys": {"plant.payload_kg": {"uniform": [0.5, 2]}}}, "seeds": seeds}
    total = draws * seeds
    for n in axes:
        total *= n
    try:
        points = expand(spec)
    except SpecError as err:
        assert total > MAX_POINTS and f": {total} points (" in str(err) and "\n" not in str(err)
        return
    assert len(points) == total <= MAX_POINTS


outside = st.recursive(
    st.none() | st.booleans() | st.integers(-10**1000, 10**1000) | st.floats() | st.text(max_size=10_000)
    | st.binary(max_size=100),
    lambda inner: st.lists(inner, max_size=20) | st.dictionaries(st.text(max_size=200), inner, max_size=20),
    max_leaves=60)


@settings(max_examples=300)
@given(outside)
def test_short_is_short_whatever_the_value(value):
    assert len(short(value)) <= SHORT_CHARS


names = st.text(max_size=5) | st.text(max_size=3000) | st.sampled_from(["plant.payload_kg", "bus.x",
                                                                         "faults.seed"])
keyed = st.dictionaries(names, st.integers(0, 3) | st.text(max_size=3000), max_size=2)


@settings(max_examples=200)
@given(st.dictionaries(names, keyed, max_size=2),
       st.dictionaries(names, st.lists(st.integers(0, 3) | names, min_size=1, max_size=2), max_size=2))
def test_any_names_in_a_spec_give_points_or_one_short_line(scenarios, grid):
    """Names and keys come from the spec: an error line stays one line of bounded length."""
    tune = {"trials": 1, "train": scenarios, "heldout": {"h": {}},
            "controllers": {name: {"space": keys} for name, keys in scenarios.items()}}
    for check, spec in ((expand, {"scenarios": scenarios, "grid": grid}), (parse, tune)):
        try:
            check(spec)
        except SpecError as err:
            assert "\n" not in str(err) and len(str(err)) <= MAX_LINE + 5
