"""`hil sweep` end to end, real processes: the table a sweep writes, each point equal to
`hil run` + `hil inspect --json` with the same settings, failed runs as rows, a rerun that
runs nothing, resuming after a real SIGKILL, and a Dask cluster on 127.0.0.1 giving the
same table as the local cores."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import yaml

from bench.bench_sweep import BIN, dask_cluster, same_tables
from hil.sweep.engine import JOURNAL
from hil.sweep.point import flatten
from hil.sweep.spec import load_spec
from hil.sweep.table import outcome_columns

ROOT = Path(__file__).resolve().parent.parent


def hil(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def write_spec(path: Path, spec: dict) -> Path:
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def rows_of(out: Path) -> list[dict]:
    return pq.read_table(out / "results.parquet").to_pylist()


def test_a_sweep_writes_one_row_per_point_and_each_is_hil_run_exactly(tmp_path):
    spec = write_spec(tmp_path / "s.yaml", {
        "base": {"loop.duration_s": 3.0, "faults.drop_rate": 0.01, "plant.encoder_noise_counts": 1},
        "scenarios": {"nominal": {}, "drive_fault": {"faults.drive_fault_at_s": 2.5}},
        "grid": {"controller.kind": ["pid", "dtsmnac"]}, "seeds": [3]})
    out = tmp_path / "out"
    r = hil("sweep", str(spec), "--out", str(out), "--workers", "2", "--keep-logs")
    assert r.returncode == 0, r.stderr
    assert "4 points: 0 done before, 4 run now" in r.stderr and "| nominal | pid | 1 | 0 |" in r.stdout
    rows = rows_of(out)
    assert [(x["scenario"], x["controller.kind"], x["seed"]) for x in rows] == [
        ("nominal", "pid", 3), ("nominal", "dtsmnac", 3),
        ("drive_fault", "pid", 3), ("drive_fault", "dtsmnac", 3)]
    with (out / "results.csv").open() as f:
        assert [x["point"] for x in csv.DictReader(f)] == [x["point"] for x in rows]
    for x in rows[:2]:
        assert x["exit_code"] == 0 and x["exit_reason"] == "done"
        assert x["rms_cartesian_error_last_lap_m"] > 0 and x["iae_cartesian_error_m_s"] > 0
        assert x["torque_total_variation_nm_per_s[1]"] > 0 and x["control_energy_nm2_s[0]"] > 0
    for x in rows[2:]:  # failed runs are rows, with what their logs hold
        assert x["exit_code"] == 1 and x["exit_reason"].startswith("emcy: ") and x["cycles"] < 3000

    points = load_spec(spec)
    for point, row in zip(points[:3], rows, strict=False):  # the same settings through `hil run`
        log = tmp_path / f"run-{point.index}.mcap"
        sets = [a for s in point.sets for a in ("--set", s)]
        ran = hil("run", "--no-progress", *sets, "--log", str(log))
        assert ran.returncode == row["exit_code"], ran.stderr
        inspected = hil("inspect", str(log), "--json")
        obj = json.loads(inspected.stdout)
        want = {"exit_reason": obj["exit_reason"], **flatten(obj)}
        got = {k: v for k, v in row.items() if v is not None}
        for key in outcome_columns(list(want)):
            assert got[key] == want[key], key
        assert (out / "logs" / f"{point.id}.mcap").exists()

    again = hil("sweep", str(spec), "--out", str(out), "--workers", "2")
    assert again.returncode == 0 and "4 points: 4 done before, 0 run now" in again.stderr
    assert rows_of(out) == rows


def start_until_points_are_done(cmd: list[str], out: Path,
                                points: int = 1) -> tuple[subprocess.Popen[str], Path]:
    """Start the sweep `cmd` writing to `out`; return it and its journal once `points` are in it."""
    sweep = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    journal = out / JOURNAL
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and (not journal.exists() or journal.read_text().count("\n") < points):
        time.sleep(0.05)
    return sweep, journal


def test_killing_a_sweep_and_running_it_again_finishes_only_the_missing_points(tmp_path):
    spec = write_spec(tmp_path / "s.yaml", {"base": {"loop.duration_s": 2.5},
                                            "grid": {"plant.payload_kg": [0.5, 1.5, 2.5]}, "seeds": [1, 2]})
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hil.cli", "sweep", str(spec), "--out", str(out), "--workers", "1",
           "--no-progress"]
    sweep, journal = start_until_points_are_done(cmd, out, 2)
    workers = psutil.Process(sweep.pid).children()
    os.kill(sweep.pid, signal.SIGKILL)
    sweep.communicate()
    done = journal.read_text().count("\n")
    assert 2 <= done < 6
    psutil.wait_procs(workers, timeout=60)  # an orphaned worker ends its point, writes nothing, exits
    assert journal.read_text().count("\n") == done

    r = hil("sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert f"6 points: {done} done before, {6 - done} run now" in r.stderr
    ids = [json.loads(line)["point"] for line in journal.read_text().splitlines()]
    assert len(ids) == 6 and sorted(ids) == sorted(p.id for p in load_spec(spec))
    assert [x["index"] for x in rows_of(out)] == list(range(6))


def test_interrupting_a_sweep_stops_it_and_keeps_what_is_done(tmp_path):
    spec = write_spec(tmp_path / "s.yaml", {"base": {"loop.duration_s": 2.5}, "seeds": 4})
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hil.cli", "sweep", str(spec), "--out", str(out), "--workers", "1",
           "--no-progress"]
    sweep, journal = start_until_points_are_done(cmd, out)
    sweep.send_signal(signal.SIGINT)
    _, err = sweep.communicate(timeout=120)
    assert sweep.returncode == 130 and err.strip().splitlines()[-1].startswith("hil sweep: interrupted"), err
    done = journal.read_text().count("\n")
    assert len(rows_of(out)) == done < 4  # the tables hold what was done


def test_a_dask_cluster_on_localhost_gives_the_same_table_as_the_local_cores(tmp_path):
    spec = write_spec(tmp_path / "s.yaml", {"base": {"loop.duration_s": 2.5, "faults.drop_rate": 0.02},
                                            "grid": {"controller.kind": ["pid", "dtsmnac"]}, "seeds": [1, 2]})
    local = hil("sweep", str(spec), "--out", str(tmp_path / "local"), "--workers", "2")
    assert local.returncode == 0, local.stderr
    with dask_cluster(tmp_path) as address:
        on_dask = hil("sweep", str(spec), "--out", str(tmp_path / "dask"), "--scheduler", address)
    assert on_dask.returncode == 0, on_dask.stderr
    identical, rows = same_tables(tmp_path / "local", tmp_path / "dask")
    assert identical and rows == 4


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path):
    spec = write_spec(tmp_path / "s.yaml", {"base": {"loop.duration_s": 2.5}})
    r = hil("sweep", str(spec), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "cannot reach the Dask scheduler" in r.stderr and "Traceback" not in r.stderr


def test_a_scheduler_killed_mid_sweep_is_one_line_and_exit_1(tmp_path):
    """distributed's tracebacks of the lost connection go to DIR/workers.log; stderr has the
    sweep's one line, naming that file; the tables hold the points done."""
    spec = write_spec(tmp_path / "s.yaml", {"base": {"loop.duration_s": 2.5}, "seeds": 6})
    out, file = tmp_path / "out", tmp_path / "scheduler.json"
    scheduler = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--no-dashboard", "--scheduler-file", str(file)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(file.read_text())["address"]
        worker = subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-dashboard"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        cmd = [sys.executable, "-m", "hil.cli", "sweep", str(spec), "--out", str(out), "--scheduler", address,
               "--no-progress"]
        sweep, journal = start_until_points_are_done(cmd, out)
        scheduler.kill()
        _, err = sweep.communicate(timeout=180)
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                proc.kill()
                proc.wait(timeout=60)
    assert sweep.returncode == 1, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("hil sweep: Dask task failed: ") and "scheduler-connection-lost" in err
    assert err.rstrip().endswith(f"(the client's log: {out / 'workers.log'}); run it again to finish the "
                                 "missing points")
    assert "Traceback" in (out / "workers.log").read_text()
    done = journal.read_text().count("\n")
    assert 1 <= done < 6 and len(rows_of(out)) == done
