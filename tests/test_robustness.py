"""bench/robustness.py: rows → `hil run` flags, the README block writer, n/a for unknown numbers,
the acceptance checks on synthetic results, and one real end-to-end run of the command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bench import robustness as rb
from configs import load as load_config

ROOT = Path(__file__).resolve().parent.parent

EXPECTED_SETS = {
    "default": [],
    "noise-0.5": ["plant.encoder_noise_counts=0.5"],
    "noise-1": ["plant.encoder_noise_counts=1"],
    "noise-2": ["plant.encoder_noise_counts=2"],
    "drop-0.1": ["faults.drop_rate=0.001"],
    "drop-1": ["faults.drop_rate=0.01"],
    "drop-2": ["faults.drop_rate=0.02"],
    "glitch-0.1": ["faults.encoder_glitch_rate=0.001"],
    "glitch-0.5": ["faults.encoder_glitch_rate=0.005"],
    "coulomb-2.5": ["plant.scale.coulomb=2.5"],
    "sine-0.137": ["plant.disturbance=[{joint: 1, kind: sine, start_s: 0, duration_s: 1000, amplitude_nm: 8, "
                   "freq_hz: 0.137}]"],
    "step-j2": ["plant.disturbance=[{joint: 2, kind: pulse, start_s: 15, duration_s: 1000, "
                "amplitude_nm: 5}]"],
    "payload-5": ["plant.payload_change=[{at_s: 12, payload_kg: 5}]"],
    "period-2.5": ["trajectory.period_s=2.5"],
    "heavy": ["plant.payload_kg=3", "plant.scale.viscous=1.3"],
    "eight": ["trajectory.kind=eight"],
    "sine-0.1": ["plant.disturbance=[{joint: 1, kind: sine, start_s: 0, duration_s: 1000, amplitude_nm: 8, "
                 "freq_hz: 0.1}]"],
}
SEEDED = {"noise-0.5", "noise-1", "noise-2", "drop-0.1", "drop-1", "drop-2", "glitch-0.1", "glitch-0.5"}


def sets_of(args: list[str]) -> list[str]:
    return [args[i + 1] for i, a in enumerate(args) if a == "--set"]


def test_each_row_runs_exactly_its_sets_with_each_controller_and_seed():
    assert [r.name for r in rb.ROWS] == list(EXPECTED_SETS)
    assert {r.name for r in rb.ROWS if r.seeded} == SEEDED
    runs = rb.plan(rb.ROWS, [1, 2, 3])
    assert len(runs) == 3 * (len(rb.ROWS) + 2 * len(SEEDED))
    for run in runs:
        args = rb.hil_args(run, Path("/x/y.mcap"), None)
        assert args[:7] == [sys.executable, "-m", "hil.cli", "run", "--no-progress", "--log", "/x/y.mcap"]
        assert args[args.index("--controller") + 1] == ("pid" if run.controller.key == "pid" else "dtsmnac")
        frozen = ["controller.dtsmnac={adapt: false}"] if run.controller.key == "frozen" else []
        seed = [f"faults.seed={run.seed}"] if run.row.name in SEEDED else []
        assert sets_of(args) == frozen + EXPECTED_SETS[run.row.name] + seed
        assert "--duration" not in args  # the default 30 s
        load_config(None, sets_of(args))  # every row is a valid config
    assert {run.seed for run in rb.plan(rb.ROWS, [1]) if run.row.seeded} == {1}
    assert rb.hil_args(runs[0], Path("a.mcap"), 3.0)[-2:] == ["--duration", "3.0"]


def test_exit_is_done_or_the_trip_the_safe_stop_names():
    events = [{"kind": "control_start"}, {"kind": "heartbeat_lost"}, {"kind": "safe_stop"}]
    assert rb.exit_of(0, events) == "done"
    assert rb.exit_of(1, events) == "heartbeat_lost"
    assert rb.exit_of(130, [{"kind": "signal"}]) == "exit 130"
    assert rb.exit_of(2, []) == "exit 2"


def test_the_block_writer_replaces_only_what_is_between_the_markers():
    text = f"# T\n\nabove\n{rb.BEGIN}\nold table\n| x |\n{rb.END}\nbelow\n"
    once = rb.replace_block(text, "new\n| y |\n")
    assert once == f"# T\n\nabove\n{rb.BEGIN}\nnew\n| y |\n{rb.END}\nbelow\n"
    assert rb.replace_block(once, "new\n| y |\n") == once
    for bad in ("no markers", f"{rb.END}\n{rb.BEGIN}", f"{rb.BEGIN}\n{rb.END}\n{rb.BEGIN}\n{rb.END}"):
        with pytest.raises(ValueError, match="robustness:begin"):
            rb.replace_block(bad, "x")


def result(row: str, controller: str, seed: int | None = None, rms: float | None = 3e-6, mx: float = 9e-6,
           share: tuple[float, float] | None = (0.0, 0.0)) -> dict:
    """One run's result as `execute` returns it, with only what the table and the checks read."""
    inspect = {"rms_cartesian_error_last_lap_m": rms, "max_cartesian_error_m": mx,
               "torque_at_clamp_share": None if share is None else list(share), "events": []}
    return {"row": row, "controller": controller, "seed": seed, "exit": "done", "inspect": inspect}


def passing() -> list[dict]:
    """A table every criterion accepts: PID 20 µm, DTSMNAC 3 µm, frozen weights 3 µm."""
    out = []
    for row in rb.ROWS:
        for seed in ([1, 2] if row.seeded else [None]):
            out += [result(row.name, "pid", seed, 20e-6), result(row.name, "dtsmnac", seed),
                    result(row.name, "frozen", seed)]
    return out


def test_unknown_numbers_print_as_n_a_never_0():
    rs = [result("default", "pid", rms=None, share=None), result("default", "dtsmnac"),
          {"row": "default", "controller": "frozen", "seed": None, "exit": "exit 2", "inspect": None}]
    text = rb.markdown(rs, "header line", "r.json")
    row = next(line for line in text.splitlines() if line.startswith("| default |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells == ["default", "n/a / 9.0", "done", "n/a", "3.00 / 9.0", "done", "0.00 %", "n/a / n/a",
                     "exit 2", "n/a"]
    assert text.splitlines()[0] == "header line" and "`r.json`" in text


def test_the_table_shows_the_worst_over_seeds_and_says_so():
    rs = [r for r in passing() if r["row"] in ("default", "drop-1")]
    bad = next(r for r in rs if r["row"] == "drop-1" and r["controller"] == "dtsmnac" and r["seed"] == 2)
    bad["inspect"]["rms_cartesian_error_last_lap_m"], bad["exit"] = 70e-6, "encoder_timeout"
    text = rb.markdown(rs, "h", "r.json")
    row = next(line for line in text.splitlines() if line.startswith("| 1 % frames dropped"))
    assert "†" in row and "| 70.00 / 9.0 | encoder_timeout (seed 2) |" in row
    assert "worst over the seeds" in text and "`faults.seed` = 1, 2" in text


def test_check_passes_a_good_table_and_fails_each_criterion_on_its_own_case():
    assert [status for _, status, _ in rb.check(passing())] == ["PASS"] * len(rb.CRITERIA)

    def fails(edit) -> list[int]:
        rs = passing()
        edit(rs)
        return [i for i, (_, status, _) in enumerate(rb.check(rs)) if status == "FAIL"]

    def one(rs, row, controller, seed=None):
        return next(r for r in rs if (r["row"], r["controller"], r["seed"]) == (row, controller, seed))

    def tripped(rs):
        one(rs, "coulomb-2.5", "pid")["exit"] = "position_limit"

    def clamped(rs):
        one(rs, "default", "pid")["inspect"]["torque_at_clamp_share"] = [0.0, 0.01]

    def worse_than_pid(rs):
        one(rs, "period-2.5", "dtsmnac")["inspect"]["rms_cartesian_error_last_lap_m"] = 21e-6
        one(rs, "period-2.5", "frozen")["inspect"]["rms_cartesian_error_last_lap_m"] = 21e-6

    def noisy(rs):
        one(rs, "noise-1", "dtsmnac", 2)["inspect"]["rms_cartesian_error_last_lap_m"] = 51e-6
        one(rs, "noise-1", "frozen", 2)["inspect"]["rms_cartesian_error_last_lap_m"] = 51e-6
        one(rs, "noise-1", "pid", 2)["inspect"]["rms_cartesian_error_last_lap_m"] = 90e-6

    def default_above_4um(rs):
        one(rs, "default", "dtsmnac")["inspect"]["rms_cartesian_error_last_lap_m"] = 4.1e-6
        one(rs, "default", "frozen")["inspect"]["rms_cartesian_error_last_lap_m"] = 4.1e-6

    def adaptation_hurts(rs):
        one(rs, "sine-0.137", "dtsmnac")["inspect"]["rms_cartesian_error_last_lap_m"] = 3.2e-6

    def unknown(rs):
        one(rs, "step-j2", "pid")["inspect"]["torque_at_clamp_share"] = None

    assert fails(tripped) == [0] and fails(clamped) == [0] and fails(unknown) == [0]
    assert fails(worse_than_pid) == [1]
    assert fails(noisy) == [2]
    assert fails(default_above_4um) == [3]
    assert fails(adaptation_hurts) == [4]
    noise_2 = passing()
    one(noise_2, "noise-2", "dtsmnac", 1)["inspect"]["rms_cartesian_error_last_lap_m"] = 99e-6
    one(noise_2, "noise-2", "frozen", 1)["inspect"]["rms_cartesian_error_last_lap_m"] = 99e-6
    one(noise_2, "noise-2", "pid", 1)["inspect"]["rms_cartesian_error_last_lap_m"] = 150e-6
    assert "FAIL" not in [status for _, status, _ in rb.check(noise_2)]  # 2 counts: up to 100 µm


def test_check_skips_criteria_no_run_applies_to():
    rs = [r for r in passing() if r["row"] == "coulomb-2.5"]
    assert [status for _, status, _ in rb.check(rs)] == ["PASS", "PASS", "SKIP", "SKIP", "PASS"]


def test_the_command_runs_real_hil_runs_and_writes_the_readme_block_and_json(tmp_path):
    readme, raw = tmp_path / "README.md", tmp_path / "robustness.json"
    original = (ROOT / "README.md").read_text()
    readme.write_text(original)
    out = subprocess.run(
        [sys.executable, "-m", "bench.robustness", "--rows", "default", "--duration", "3", "--workers", "1",
         "--readme", str(readme), "--json", str(raw)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "wall time" in out.stdout
    text = readme.read_text()
    a, b = text.index(rb.BEGIN) + len(rb.BEGIN), text.index(rb.END)
    assert text[:a] == original[:original.index(rb.BEGIN) + len(rb.BEGIN)]
    assert text[b:] == original[original.index(rb.END):]
    block = text[a:b]
    assert "`.venv/bin/python -m bench.robustness --rows default --duration 3`" in block
    row = next(line for line in block.splitlines() if line.startswith("| default |"))
    assert row.count("| done |") == 3 and "n/a" not in row
    data = json.loads(raw.read_text())
    assert [(r["row"], r["controller"], r["exit"]) for r in data["runs"]] == [
        ("default", "pid", "done"), ("default", "dtsmnac", "done"), ("default", "frozen", "done")]
    for r in data["runs"]:
        assert r["exit_code"] == 0 and r["inspect"]["cycles"] == 3000
        assert r["inspect"]["torque_at_clamp_share"] == [0.0, 0.0]
    assert "hil-robustness-" not in raw.read_text()  # the logs' temporary directory is not kept
    assert data["runs"][0]["args"][:5] == ["hil", "run", "--no-progress", "--log", "default-pid.mcap"]
