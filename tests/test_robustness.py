"""bench/robustness.py: the README's result blocks are the rendering of bench/robustness.json,
which `hil sweep` and `hil tune` made from the specs in studies/; the block writer, the cells,
the headline, the acceptance checks, and one real end-to-end run on tiny specs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from bench import robustness as rb
from hil.sweep.spec import load_spec
from hil.tune.spec import load_tune_spec

ROOT = Path(__file__).resolve().parent.parent
OLD_ROWS = ["default", "noise-0.5", "noise-1", "noise-2", "drop-0.1", "drop-1", "drop-2", "glitch-0.1",
            "glitch-0.5", "coulomb-2.5", "sine-0.137", "step-j2", "payload-5", "period-2.5", "heavy", "eight",
            "sine-0.1"]


def test_the_readme_blocks_are_the_rendering_of_the_json():
    text = (ROOT / "README.md").read_text()
    data = json.loads((ROOT / "bench" / "robustness.json").read_text())
    assert rb.render(text, data) == text
    assert data["tune"] is not None and data["tune"]["spec"] == rb.TUNE


def test_the_specs_hold_every_row_of_the_table_and_every_controller():
    rows = {}
    for spec, column in rb.SWEEPS:
        for point in load_spec(ROOT / spec):
            rows.setdefault(point.labels["scenario"], set()).add(column or point.labels["controller.kind"])
    assert sorted(rows) == sorted(OLD_ROWS) == sorted(rb.LABELS)
    assert all(columns == set(rb.COLUMNS) for columns in rows.values())
    load_tune_spec(ROOT / rb.TUNE)


def test_the_block_writer_replaces_only_what_is_between_the_markers():
    begin, end = rb.BLOCKS["robustness"]
    text = f"# T\n\nabove\n{begin}\nold table\n| x |\n{end}\nbelow\n"
    once = rb.replace_block(text, "robustness", "new\n| y |\n")
    assert once == f"# T\n\nabove\n{begin}\nnew\n| y |\n{end}\nbelow\n"
    assert rb.replace_block(once, "robustness", "new\n| y |\n") == once
    for bad in ("no markers", f"{end}\n{begin}", f"{begin}\n{end}\n{begin}\n{end}"):
        with pytest.raises(ValueError, match="robustness:begin"):
            rb.replace_block(bad, "robustness", "x")


def run(column, scenario, seed, last, mx=1e-4, code=0, reason="done", clamp=(0.0, 0.0)):
    return {"column": column, "scenario": scenario, "seed": seed, "exit_code": code, "exit_reason": reason,
            rb.LAST_LAP: last, rb.MAX_ERR: mx, rb.CLAMP: list(clamp)}


def test_a_cell_is_the_worst_over_seeds_with_clamp_and_trips():
    runs = [run("pid", "noise-1", 1, 20e-6, 150e-6),
            run("pid", "noise-1", 2, 25e-6, 140e-6, clamp=(0.0, 0.02)),
            run("pid", "noise-1", 3, None, None, 1, "tracking_error")]
    assert rb._cell(runs[:2]) == "25.00 / 150.0, 2.00 % at clamp"
    assert rb._cell(runs) == "n/a / n/a, 2.00 % at clamp, tracking_error (seed 3)"
    data = {"header": "H", "runs": runs, "sets": {"noise-1": "`plant.encoder_noise_counts=1`"}}
    block = rb.robustness_block(data)
    assert "| encoder noise 1 count: `plant.encoder_noise_counts=1` † | n/a / n/a" in block
    assert block.startswith("H\n\n| scenario (`--set`) | PID |")


def heldout(study, scenario, last, gains="tuned", code=0):
    return {"study": study, "gains": gains, "scenario": scenario, "exit_code": code, rb.LAST_LAP: last}


def test_the_headline_compares_dtsmnac_with_the_best_tuned_baseline_whatever_it_shows():
    best = {"pid": {"set": {"controller.kind": "pid"}}, "pid_ff": {"set": {"controller.kind": "pid_ff"}},
            "dtsmnac": {"set": {"controller.kind": "dtsmnac"}}}
    tune = {"spec": rb.TUNE, "trials": 40, "train": ["a", "b"], "penalty_m": 1e-3, "best": best,
            "summary": "S\n", "heldout": [heldout("pid", "x", 20e-6), heldout("pid", "y", 20e-6),
                                           heldout("pid_ff", "x", 4e-6), heldout("pid_ff", "y", 6e-6),
                                           heldout("dtsmnac", "x", 3e-6), heldout("dtsmnac", "y", 7e-6),
                                           heldout("dtsmnac", "x", 1.0, gains="default")]}
    text = rb.headline_block({"tune": tune})
    assert "baseline's (pid_ff) / 1.00 (5.00 against 5.00 µm)" in text
    assert "DTSMNAC is better on 1 of the 2 scenarios" in text
    tune["heldout"][-2] = heldout("dtsmnac", "y", None, code=1)  # a trip scores the penalty
    text = rb.headline_block({"tune": tune})
    assert ("the best tuned baseline (pid_ff) beats tuned DTSMNAC: its mean last-lap error is "
            "DTSMNAC's / 100") in text
    assert text.endswith("\nS")


def test_the_checks_pair_controllers_of_the_same_row_and_seed():
    runs = [run("pid", "default", None, 21e-6), run("dtsmnac", "default", None, 3.9e-6),
            run("frozen", "default", 1, 4.1e-6), run("frozen", "default", 2, 4.1e-6),
            run("pid", "noise-2", 1, 38e-6), run("dtsmnac", "noise-2", 1, 120e-6),
            run("frozen", "noise-2", 1, 25e-6)]
    verdicts = {name: (status, failed) for name, status, failed in rb.check(runs)}
    statuses = [verdicts[name][0] for name, _ in rb.CRITERIA]
    assert statuses == ["PASS", "FAIL", "FAIL", "PASS", "FAIL"]
    assert verdicts[rb.CRITERIA[1][0]][1] == ["noise-2 seed 1: dtsmnac 120.00 µm, pid 38.00 µm"]
    assert verdicts[rb.CRITERIA[4][0]][1] == ["noise-2 seed 1: dtsmnac 120.00 µm, frozen 25.00 µm"]


def test_end_to_end_on_tiny_specs(tmp_path, monkeypatch):
    def write(name, doc):
        (tmp_path / name).write_text(yaml.safe_dump(doc, sort_keys=False))
        return str(tmp_path / name)

    base = {"loop.duration_s": 2.5}
    kinds = {"controller.kind": ["pid", "dtsmnac"]}
    frozen = {**base, "controller.kind": "dtsmnac", "controller.dtsmnac.adapt": False}
    sweeps = ((write("r.yaml", {"base": base, "scenarios": {"default": {}}, "grid": kinds}), None),
              (write("s.yaml", {"base": base, "scenarios": {"drop-1": {"faults.drop_rate": 0.01}},
                                "grid": kinds, "seeds": [1]}), None),
              (write("f.yaml", {"base": frozen,
                                "scenarios": {"default": {}, "drop-1": {"faults.drop_rate": 0.01}},
                                "seeds": [1]}), "frozen"))
    space = {"low": 3, "high": 30, "log": True}
    tune = write("t.yaml", {"base": base, "trials": 1, "batch": 1, "train": {"nominal": {}},
                            "heldout": {"eight": {"trajectory.kind": "eight"}}, "controllers": {
                                "pid": {"set": {"controller.kind": "pid"},
                                        "space": {"controller.pid.bandwidth_hz": space}},
                                "dtsmnac": {"set": {"controller.kind": "dtsmnac"},
                                            "space": {"controller.dtsmnac.observer_hz": space}}}})
    pick = write("p.yaml", {"base": base, "scenarios": {
        "pick-5kg-1.50s-clean": {"plant.payload_change": [{"at_s": 1.5, "payload_kg": 5}]}},
        "grid": {**kinds, "trajectory.kind": ["ellipse"]}})
    monkeypatch.setattr(rb, "SWEEPS", sweeps)
    monkeypatch.setattr(rb, "TUNE", tune)
    monkeypatch.setattr(rb, "PICK_SWEEPS", (pick,))
    monkeypatch.setattr(rb, "TUNED", "pid")   # the tiny tune's baseline stands in for computed torque
    readme = tmp_path / "README.md"
    markers = [m for pair in rb.BLOCKS.values() for m in pair]
    readme.write_text("top\n" + "\n".join(markers) + "\nbottom\n")
    out, data = tmp_path / "studies", tmp_path / "r.json"
    args = ["--out", str(out), "--readme", str(readme), "--json", str(data), "--workers", "2"]
    assert rb.main(args) == 0
    text = readme.read_text()
    saved = json.loads(data.read_text())
    assert len(saved["runs"]) == 6 and {r["column"] for r in saved["runs"]} == {"pid", "dtsmnac", "frozen"}
    assert "| 1 % frames dropped: `faults.drop_rate=0.01` † |" in text
    assert "**Headline.** On 1 held-out scenarios" in text
    # the pick-and-place block: the two kinds at their defaults and the tuned baseline, and its verdicts
    assert {r["column"] for r in saved["pick_runs"]} == {"pid", "dtsmnac", "tuned"}
    assert "| pick-5kg-1.50s-clean | ellipse |" in text and "computed torque, tuned |" in text
    assert "- PASS: every DTSMNAC run exits done" in text
    assert text.startswith("top\n") and text.endswith("bottom\n")
    assert rb.render(text, saved) == text
    readme.write_text("top\n" + "\n".join(markers) + "\nbottom\n")
    assert rb.main([*args, "--render"]) == 0 and readme.read_text() == text  # from the JSON alone
