"""`hil export`: CSV columns named with units and 1-based joints, each value the record's;
candump lines on the run's own interface, read back frame for frame by python-can, with
monotonic or (by flag) epoch times."""

from __future__ import annotations

import csv
import subprocess
import sys

import can
import numpy as np
import pytest
from synthetic_logs import records, write_log

from configs import CONTROLLERS, to_dict
from configs import load as load_config
from controller.base import N_INTERNALS
from drivers.frames import FLAG_ERROR_FRAME, FLAG_EXTENDED_ID, FLAG_REMOTE_FRAME
from hil.log import channels as ch
from hil.log.channels import FRAME_DTYPE, METADATA_NAME
from hil.log.mcapio import LogError, LogWriter, read_log
from hil.log.record import FIELDS
from hil.offline.export import INTERNALS_COLUMNS, RECORD_COLUMNS, candump_times, csv_columns, export_log

DTSMNAC_HEADER = (
    "t_s,q1_rad,q2_rad,q_ref1_rad,q_ref2_rad,e1_rad,e2_rad,s1_rad,s2_rad,tau_ctrl1_Nm,tau_ctrl2_Nm,"
    "tau_cmd1_Nm,tau_cmd2_Nm,tau_act1_Nm,tau_act2_Nm,x_m,y_m,x_ref_m,y_ref_m,"
    "F_hat1_rad,F_hat2_rad,G_hat11_urad_per_Nm,G_hat12_urad_per_Nm,G_hat21_urad_per_Nm,G_hat22_urad_per_Nm,"
    "delta_hat1_urad,delta_hat2_urad,k,mono_ns,wake_jitter_us,compute_us,latency_us,cycle_us,bus_load_share,"
    "missed1_cycles,missed2_cycles,statusword1,statusword2,overruns_periods,flags,samples")


def test_every_field_and_every_controller_kind_has_named_columns():
    for name, _typ, n in FIELDS:
        assert name == "internals" or len(RECORD_COLUMNS[name]) == n
    assert set(RECORD_COLUMNS) == {name for name, *_ in FIELDS} - {"internals"}
    assert set(INTERNALS_COLUMNS) == set(CONTROLLERS)
    assert all(len(cols) == N_INTERNALS for cols in INTERNALS_COLUMNS.values())
    for kind in [*CONTROLLERS, None]:
        cols = csv_columns(kind)
        assert len(cols) == len(set(cols)) == sum(n for *_, n in FIELDS)
        assert not any(c == "pad" or c.endswith("_0") for c in cols)


def test_csv_header_is_exact_and_values_are_the_records(tmp_path):
    r = records(50)
    r["q"] = np.stack([np.linspace(0.1, 0.2, 50), np.linspace(1.0, 1.5, 50)], axis=1)
    r["internals"] = np.arange(50 * 8).reshape(50, 8) * 0.25
    r["statusword"] = (0x27, 0x637)
    r["missed"][9] = (0, 3)
    p = write_log(tmp_path / "a.mcap", r, summary={})
    out = tmp_path / "a.csv"
    assert export_log(p, "csv", out) == 50
    lines = out.read_text().splitlines()
    assert lines[0] == DTSMNAC_HEADER and len(lines) == 51
    rows = list(csv.DictReader(out.open()))
    assert float(rows[7]["t_s"]) == r["t"][7] and float(rows[7]["y_m"]) == r["xy"][7, 1]
    assert float(rows[7]["q2_rad"]) == r["q"][7, 1] and float(rows[7]["q1_rad"]) == r["q"][7, 0]
    assert float(rows[5]["G_hat21_urad_per_Nm"]) == r["internals"][5, 4] == 11.0
    assert float(rows[5]["delta_hat2_urad"]) == r["internals"][5, 7]
    assert int(rows[3]["statusword2"]) == 0x637 and int(rows[49]["k"]) == 49
    assert int(rows[9]["missed2_cycles"]) == 3 and int(rows[9]["missed1_cycles"]) == 0


def test_csv_internals_follow_the_logged_controller(tmp_path):
    pid = load_config(sets=["controller.kind=pid"])
    p = write_log(tmp_path / "p.mcap", records(5), summary={}, config=pid)
    out = tmp_path / "p.csv"
    export_log(p, "csv", out)
    header = out.read_text().splitlines()[0].split(",")
    assert header[19:27] == ["P1_Nm", "P2_Nm", "I1_Nm", "I2_Nm", "D1_Nm", "D2_Nm", "pid_e1_rad", "pid_e2_rad"]
    assert csv_columns("pid_ff")[25:27] == ["tau_ff1_Nm", "tau_ff2_Nm"]
    assert csv_columns("computed_torque")[25:27] == ["v1_rad_s2", "v2_rad_s2"]
    assert csv_columns("no-such-kind")[19:27] == [f"internals{i}" for i in range(1, 9)]


def frames() -> np.ndarray:
    """One frame of each kind: 11-bit, received, 29-bit by flag and by id, remote, error."""
    f = np.zeros(6, FRAME_DTYPE)
    f["t_ns"] = [1_000_000_000, 1_000_250_000, 1_000_500_999, 1_001_000_000, 1_002_000_000, 1_003_000_000]
    f["can_id"] = [0x080, 0x181, 0x201, 0x1ABCDEF0, 0x602, 0x080]
    f["dlc"] = [1, 8, 4, 2, 0, 8]
    f["direction"] = [1, 0, 1, 1, 1, 0]
    f["flags"] = [0, 0, FLAG_EXTENDED_ID, 0, FLAG_REMOTE_FRAME, FLAG_ERROR_FRAME]
    f["data"][0, :1] = [7]
    f["data"][1] = [1, 2, 3, 4, 5, 6, 7, 8]
    f["data"][2, :4] = [0x0F, 0, 0x10, 0]
    f["data"][3, :2] = [0xAA, 0x55]
    return f


def _log(path, channel: object = "vcan0", clock=None, pacing="realtime", recs=None, fr=None):
    cfg = to_dict(load_config())
    cfg["bus"]["channel"] = channel
    cfg["loop"]["pacing"] = pacing
    meta = {"config": cfg} | ({"clock": clock} if clock is not None else {})
    out = LogWriter(path, "zstd", 65536)
    out.add_standard_channels(ch.LogShape(0, True))
    out.metadata(METADATA_NAME, meta)
    out.write(ch.CYCLE, records(10) if recs is None else recs)
    out.write(ch.FRAMES, frames() if fr is None else fr, 0)
    out.finish({})
    return path


EXPECTED = [
    "(1.000000) vcan0 080#07 T",
    "(1.000250) vcan0 181#0102030405060708 R",
    "(1.000500) vcan0 00000201#0F001000 T",
    "(1.001000) vcan0 1ABCDEF0#AA55 T",
    "(1.002000) vcan0 602#R0 T",
    "(1.003000) vcan0 20000080#0000000000000000",
]


def test_candump_names_the_runs_interface_and_reads_back_frame_for_frame(tmp_path):
    f = frames()
    p = _log(tmp_path / "a.mcap")
    out = tmp_path / "a.log"
    assert export_log(p, "candump", out) == 6
    assert out.read_text().splitlines() == EXPECTED
    back = list(can.LogReader(out))
    assert len(back) == len(f)
    for m, row in zip(back, f, strict=True):
        assert round(m.timestamp * 1e6) == row["t_ns"] // 1000
        if row["flags"] & FLAG_ERROR_FRAME:
            assert m.is_error_frame
            continue
        assert m.channel == "vcan0" and not m.is_error_frame
        assert m.arbitration_id == row["can_id"]
        assert m.is_rx == (row["direction"] == 0)
        assert m.is_remote_frame == bool(row["flags"] & FLAG_REMOTE_FRAME)
        assert m.is_extended_id == (row["can_id"] > 0x7FF or bool(row["flags"] & FLAG_EXTENDED_ID))
        assert m.dlc == row["dlc"]
        if not m.is_remote_frame:
            assert bytes(m.data) == bytes(row["data"][: row["dlc"]])


def test_candump_absolute_times_come_from_the_stored_clock_pair(tmp_path):
    epoch, mono = 1_760_000_000_123_456_789, 500_000_000
    p = _log(tmp_path / "a.mcap", clock={"epoch_ns": epoch, "monotonic_ns": mono})
    out = tmp_path / "a.log"
    export_log(p, "candump", out, absolute_time=True)
    lines = out.read_text().splitlines()
    # frame 0 at 1.000000000 s monotonic: epoch + (1 s − 0.5 s)
    assert lines[0] == "(1760000000.623456) vcan0 080#07 T"
    assert lines[1] == "(1760000000.623706) vcan0 181#0102030405060708 R"
    back = list(can.LogReader(out))
    expected_us = [(int(t) + epoch - mono) // 1000 for t in frames()["t_ns"]]
    assert [round(m.timestamp * 1e6) for m in back] == expected_us


def test_candump_without_a_clock_pair_refuses_absolute_times_in_one_line(tmp_path):
    p = _log(tmp_path / "a.mcap")
    with pytest.raises(LogError, match="no wall-clock reference") as err:
        export_log(p, "candump", tmp_path / "a.log", absolute_time=True)
    assert "\n" not in str(err.value)
    with pytest.raises(LogError, match="only for --format candump"):
        export_log(p, "csv", tmp_path / "a.csv", absolute_time=True)
    argv = ["export", str(p), "--format", "candump", "--absolute-time", "--out", str(tmp_path / "b.log")]
    run = subprocess.run([sys.executable, "-m", "hil.cli", *argv], capture_output=True, text=True)
    assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1
    assert "no wall-clock reference" in run.stderr and not (tmp_path / "b.log").exists()


@pytest.mark.parametrize(("channel", "written"), [
    ("sr800", "sr800"), (0, "0"), ("two words", "can0"), ("a#b", "can0"), ("", "can0"), (None, "can0"),
    (True, "can0")])
def test_the_channel_is_the_runs_or_can0_where_a_line_cannot_carry_it(tmp_path, channel, written):
    p = _log(tmp_path / "a.mcap", channel=channel)
    export_log(p, "candump", tmp_path / "a.log")
    assert (tmp_path / "a.log").read_text().splitlines()[0] == f"(1.000000) {written} 080#07 T"


def _lockstep_run(tmp_path, clock=None):
    """5 cycles of 1 ms robot time that took 0.2 ms each on the host (a fast lockstep machine),
    two boot frames 1.5 s before the loop, two frames per cycle and one after the loop."""
    r = records(5)
    r["mono_ns"] = 7_000_000_000 + np.arange(5) * 200_000
    f = np.zeros(2 + 2 * 5 + 1, FRAME_DTYPE)
    boot = [5_500_000_000, 5_500_300_000]
    cycles = [m + d for m in r["mono_ns"].tolist() for d in (0, 50_000)]
    f["t_ns"] = boot + cycles + [r["mono_ns"][-1] + 400_000]
    f["can_id"], f["dlc"], f["direction"] = 0x080, 0, 1
    return _log(tmp_path / "ls.mcap", pacing="lockstep", recs=r, fr=f, clock=clock)


def test_candump_of_a_lockstep_log_is_on_robot_time(tmp_path):
    p = _lockstep_run(tmp_path)
    log = read_log(p)
    assert candump_times(log, False)[1] == (
        "lockstep run: robot time, cycle k's frames at 2.000000 + k × 0.001 s "
        "(frames before and after the loop keep their host spacing)")
    out = tmp_path / "ls.log"
    assert export_log(p, "candump", out) == 13
    lines = out.read_text().splitlines()
    stamps = [line.split()[0] for line in lines]
    # boot: 1.5 s and 1.4997 s before cycle 0 (host spacing); lead 2 s puts the first at 0.5 s
    assert stamps[:2] == ["(0.500000)", "(0.500300)"]
    # each cycle at 2 s + k ms; its second frame, 50 µs of a 200 µs host cycle later: +250 µs
    assert stamps[2:10] == [f"(2.{k:03d}{d})" for k in range(4) for d in ("000", "250")]
    # after the last cycle's SYNC there is no next one: host spacing (50 µs, 400 µs)
    assert stamps[10:] == ["(2.004000)", "(2.004050)", "(2.004400)"]
    back = list(can.LogReader(out))
    assert len(back) == 13
    assert round((back[10].timestamp - back[2].timestamp) * 1e6) == 4000


def test_candump_of_a_lockstep_log_with_absolute_time_puts_cycle_0_at_its_epoch(tmp_path):
    epoch, mono = 1_760_000_000_000_000_000, 6_000_000_000
    p = _lockstep_run(tmp_path, clock={"epoch_ns": epoch, "monotonic_ns": mono})
    out = tmp_path / "ls.log"
    export_log(p, "candump", out, absolute_time=True)
    lines = out.read_text().splitlines()
    # cycle 0's SYNC at host 7 s = 1 s after the clock pair; cycle 4 4 ms of robot time later
    assert lines[2].split()[0] == "(1760000001.000000)"
    assert lines[10].split()[0] == "(1760000001.004000)"
    assert lines[0].split()[0] == "(1759999999.500000)"
