"""hil.sweep.spec: a spec's points (order, labels, --set strings), draws, and bad specs as
one line (exit 2). No runs here."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from configs import yaml12
from hil.sweep.spec import SpecError, expand, set_text


def test_points_are_the_product_with_seeds_fastest():
    points = expand({"base": {"loop.duration_s": 12},
                     "grid": {"controller.kind": ["pid", "dtsmnac"], "plant.payload_kg": [1, 3]},
                     "seeds": [1, 2]})
    assert len(points) == 8 and [p.index for p in points] == list(range(8))
    assert points[0].labels == {"controller.kind": "pid", "plant.payload_kg": 1, "seed": 1}
    assert points[0].sets == ("loop.duration_s=12", "controller.kind=pid", "plant.payload_kg=1",
                              "faults.seed=1")
    assert points[1].labels["seed"] == 2 and points[2].labels["plant.payload_kg"] == 3
    assert points[7].labels == {"controller.kind": "dtsmnac", "plant.payload_kg": 3, "seed": 2}
    assert len({p.id for p in points}) == 8
    assert [p.id for p in points] == [p.id for p in expand({"base": {"loop.duration_s": 12},
                                       "grid": {"controller.kind": ["pid", "dtsmnac"],
                                                "plant.payload_kg": [1, 3]}, "seeds": [1, 2]})]


def test_scenarios_draws_and_a_seed_count():
    spec = {"scenarios": {"nominal": {}, "heavy": {"plant.payload_kg": 3.0, "plant.scale.viscous": 1.3}},
            "random": {"draws": 5, "seed": 7, "keys": {"plant.scale.coulomb": {"uniform": [1.0, 1.5]},
                                                       "controller.kind": {"choice": ["pid", "dtsmnac"]},
                                                       "plant.substeps": {"integers": [5, 10]},
                                                       "plant.scale.inertia": {"loguniform": [0.5, 2.0]}}},
            "seeds": 3}
    points = expand(spec)
    assert len(points) == 2 * 5 * 3
    heavy = [p for p in points if p.labels["scenario"] == "heavy"]
    assert "plant.payload_kg=3.0" in heavy[0].sets and "plant.payload_kg" not in heavy[0].labels
    assert [p.labels["seed"] for p in points[:3]] == [1, 2, 3]
    draws = [p.labels for p in points if p.labels["seed"] == 1 and p.labels["scenario"] == "nominal"]
    assert [d["draw"] for d in draws] == list(range(5))
    assert all(1.0 <= d["plant.scale.coulomb"] <= 1.5 and 0.5 <= d["plant.scale.inertia"] <= 2.0
               and d["controller.kind"] in ("pid", "dtsmnac") and 5 <= d["plant.substeps"] <= 10
               and isinstance(d["plant.substeps"], int) for d in draws)
    assert [p.sets for p in expand(spec)] == [p.sets for p in points]  # same draws every time
    other = expand({**spec, "random": {**spec["random"], "seed": 8}})
    coulomb = [p.labels["plant.scale.coulomb"] for p in points]
    assert [p.labels["plant.scale.coulomb"] for p in other] != coulomb


@pytest.mark.parametrize("spec, says", [
    ([1, 2], "top level must be a mapping"),
    ({"grdi": {}}, "unknown key 'grdi'"),
    ({"grid": {"controller.kind": []}}, "grid.controller.kind: expected a non-empty list"),
    ({"grid": {"controller.kind": "pid"}}, "expected a non-empty list"),
    ({"grid": {"plant.payload_kgg": [1]}}, "unknown key"),
    ({"grid": {"plant.payload_kg": [-1]}}, "plant.payload_kg"),
    ({"grid": {"controller.kind": ["pid", "lqr"]}}, "point 1 (controller.kind=lqr)"),
    ({"base": {"faults.seed": 3}}, "faults.seed is set by `seeds`"),
    ({"grid": {"bus.interface": ["socketcan"]}}, "cannot be swept"),
    ({"base": {"log.path": "x.mcap"}}, "cannot be swept"),
    ({"seeds": [1, 1]}, "listed twice"),
    ({"seeds": 0}, "seeds"),
    ({"seeds": [1.5]}, "seeds"),
    ({"random": {"draws": 0, "keys": {"plant.payload_kg": {"uniform": [0, 1]}}}}, "random.draws"),
    ({"random": {"draws": 2, "keys": {"plant.payload_kg": {"gauss": [0, 1]}}}}, "expected one of"),
    ({"random": {"draws": 2, "keys": {"plant.payload_kg": {"uniform": [2, 1]}}}}, "low <= high"),
    ({"random": {"draws": 2, "keys": {"plant.payload_kg": {"loguniform": [0, 1]}}}}, "0 < low"),
    ({"random": {"draws": 2, "keys": {"plant.payload_kg": {"uniform": [0, ".inf"]}}}}, "finite number"),
    ({"random": {"draws": 2}}, "at least one key"),
    ({"grid": {"plant.payload_kg": [1]},
      "random": {"draws": 2, "keys": {"plant.payload_kg": {"uniform": [0, 1]}}}},
     "swept twice"),
    ({"scenarios": {"a": {"plant.payload_kg": 2}}, "grid": {"plant.payload_kg": [1]}}, "swept twice"),
    ({"scenarios": []}, "scenarios"),
])
def test_a_bad_spec_is_one_line_naming_the_problem(spec, says):
    with pytest.raises(SpecError) as err:
        expand(spec)
    assert says in str(err.value) and "\n" not in str(err.value)


values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=False)
    | st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=12),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text("abcxyz", min_size=1, max_size=4),
                                                                inner, max_size=3),
    max_leaves=6)


@settings(max_examples=300)
@given(values)
def test_a_value_reads_back_through_set_as_itself(value):
    key, _, text = set_text("a.b", value).partition("=")
    assert key == "a.b" and yaml12.load(text) == value


specs = st.dictionaries(
    st.sampled_from(["base", "grid", "seeds", "random", "scenarios", "other"]),
    st.none() | st.integers(-2, 3) | st.text(max_size=3)
    | st.lists(st.integers(0, 3) | st.sampled_from(["pid", 1.5]), max_size=3)
    | st.dictionaries(st.sampled_from(["plant.payload_kg", "controller.kind", "draws", "keys", "x", ""]),
                      st.none() | st.integers(-1, 3)
                      | st.lists(st.integers(-1, 3) | st.just("pid"), max_size=2)
                      | st.dictionaries(st.sampled_from(["uniform", "choice", "plant.payload_kg"]),
                                        st.lists(st.integers(-1, 3), max_size=3), max_size=2),
                      max_size=3),
    max_size=4)


@settings(max_examples=300)
@given(specs)
def test_any_spec_gives_points_or_one_spec_error(spec):
    try:
        points = expand(spec)
    except SpecError as err:
        assert "\n" not in str(err)
        return
    assert points and all(isinstance(s, str) and "=" in s for p in points for s in p.sets)


def test_the_cli_says_what_is_wrong_with_a_spec_file_and_exits_2(tmp_path):
    cases = {"missing.yaml": None, "bad.yaml": "grid: [", "typo.yaml": "grid: {plant.payload_kgg: [1]}\n",
             "binary.yaml": b"\xff\xfe\x00"}
    for name, text in cases.items():
        path = tmp_path / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        elif text is not None:
            path.write_text(text)
        r = subprocess.run([sys.executable, "-m", "hil.cli", "sweep", str(path),
                            "--out", str(tmp_path / "o")],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (name, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
        assert not (tmp_path / "o").exists()


def test_set_text_keeps_floats_exact():
    for v in (0.1, 1 / 3, 1e-5, 5e-324, 1e300, -0.0, math.inf):
        assert yaml12.load(set_text("k", v).split("=", 1)[1]) == v
