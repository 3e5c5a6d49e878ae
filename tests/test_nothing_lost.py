"""`hil run`: nothing lost at run time (issue 14), with real processes, signals, files and a real
tmpfs: a dead, failing or stalled log writer is a safe stop that says what the log keeps; fault
delays deliver frames later in robot time; signals end a run in every phase; no shared memory
outlives the run; the writer never runs code from the current directory."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import can
import hil_runs
import numpy as np
import pytest
from hil_runs import KEPT, finish, hil, inspect, last_line, start_run
from hypothesis import given, settings
from hypothesis import strategies as st
from log_writers import log_writers

import configs
from configs import load as load_config
from drivers import canopen_master, cia402, protocol
from drivers.canopen_master import DriveLink
from drivers.frames import DIR_TX
from drivers.sr800sim.bus import SR800SimBus
from drivers.sr800sim.emulator import Emulator
from drivers.sr800sim.serve import serve
from hil.log.interface import LogLost
from hil.log.logger import CHECK_EVERY, CycleLogger
from hil.log.mcapio import LogError, PartialLogWarning, read_log
from hil.log.record import FLAG_STOPPING, new_record

tiny_disk = hil_runs.tiny_disk  # the fixture: a 2 MB tmpfs

ROOT = Path(__file__).resolve().parent.parent


def wait_for_log(log: Path, size: int, proc: subprocess.Popen) -> None:
    """The trigger of these tests: the run has logged `size` bytes (so it is in control)."""
    deadline = time.monotonic() + 120
    while not (log.exists() and log.stat().st_size >= size):
        assert proc.poll() is None and time.monotonic() < deadline, "the run ended before the trigger"
        time.sleep(0.02)


def writer_of(proc: subprocess.Popen) -> int:
    """The pid of the run's log writer (its child running writer_main)."""
    writers = log_writers(proc.pid)
    assert len(writers) == 1, writers
    return writers[0]


# --- the writer dies, fails or stalls -----------------------------------------------------------

@pytest.mark.parametrize("pacing", ["lockstep", "realtime"])
def test_a_killed_writer_is_a_safe_stop_that_says_what_the_log_keeps(tmp_path, pacing):
    log = tmp_path / "k.mcap"
    proc = start_run(log, "--duration", "60", "--pacing", pacing)
    wait_for_log(log, 300_000, proc)
    os.kill(writer_of(proc), signal.SIGKILL)
    code, _, err = finish(proc)
    assert code == 1
    line = last_line(err)
    assert line.startswith("stopped: log_lost: log writer killed by SIGKILL; the log keeps at least")
    kept = int(KEPT.search(line).group(1))
    torn = inspect(log)  # (more if the writer died in a flush: one chunk more at most)
    assert torn["complete"] is False and torn["cycles"] >= kept > 0
    records = read_log(log, frames=False).records
    assert np.array_equal(records["k"], np.arange(len(records)))  # a clean prefix of the run


def test_a_writer_that_dies_is_noticed_within_check_every_records(tmp_path):
    log = CycleLogger.start(tmp_path / "x.mcap", load_config(), {}, "", 0)
    rec = new_record()
    os.kill(log.writer_pid, signal.SIGKILL)
    # Dead and waitable, not yet reaped. (Not "state Z in /proc": a killed process with threads
    # shows Z while its other threads still exit, and waitpid does not report it until they have.)
    os.waitid(os.P_PID, log.writer_pid, os.WEXITED | os.WNOWAIT)
    pushed = 0
    try:
        for k in range(10 * CHECK_EVERY):
            rec["k"] = k
            log.record(rec)
            pushed += 1
    except LogLost as lost:
        assert lost.k == pushed and str(lost).startswith("log writer killed by SIGKILL")
    assert pushed < CHECK_EVERY, (pushed, log._proc.returncode)
    assert log.record(rec) is False                      # once lost, nothing more is taken
    assert log.close({})["error"] == log.lost and log.lost.startswith("log writer killed by SIGKILL")


def test_a_stopped_writer_is_noticed_as_stalled(tmp_path, monkeypatch):
    monkeypatch.setattr("hil.log.logger.WRITER_STALL_S", 0.5)
    log = CycleLogger.start(tmp_path / "x.mcap", load_config(), {}, "", 0, blocking=True)
    os.kill(log.writer_pid, signal.SIGSTOP)
    rec = new_record()
    with pytest.raises(LogLost, match=r"log writer stalled \(took nothing for 0.5 s\), stopped with SIGKILL"):
        for k in range(1_000_000):  # the ring fills, then record() waits for room: boundedly
            rec["k"] = k
            log.record(rec)
    assert log.close({})["error"] == log.lost


def test_a_full_disk_is_a_safe_stop_that_says_what_the_log_keeps(tiny_disk):
    log = tiny_disk / "x.mcap"
    code, _, err = finish(start_run(log, "--duration", "30"))
    assert code == 1
    line = last_line(err)
    assert line.startswith("stopped: log_lost: log writer failed: OSError: [Errno 28] No space left on "
                           "device; the log keeps at least the first")
    assert "Traceback" not in err
    kept = int(KEPT.search(line).group(1))
    records = read_log(log, frames=False).records
    assert len(records) >= kept > 0 and np.array_equal(records["k"], np.arange(len(records)))


# --- signals in every phase ---------------------------------------------------------------------

def test_sigterm_while_the_writer_is_stopped_ends_the_run(tmp_path):
    log = tmp_path / "t.mcap"
    proc = start_run(log, "--duration", "120")
    wait_for_log(log, 300_000, proc)
    writer = writer_of(proc)
    os.kill(writer, signal.SIGSTOP)
    os.kill(proc.pid, signal.SIGTERM)
    code, _, err = finish(proc)
    assert code == 128 + signal.SIGTERM
    assert last_line(err).startswith("stopped: signal SIGTERM; log_lost: log writer ")
    assert not Path(f"/proc/{writer}").exists()  # killed and reaped, not left stopped


def test_sigint_during_start_up_exits_130_and_is_logged(tmp_path):
    """Ctrl-C (SIGINT to the whole process group) while the drives do not answer: the
    start-up step ends within its timeout, the run exits 130, the writer survives the
    signal and finishes the log with the event."""
    log = tmp_path / "s.mcap"
    proc = start_run(log, "--set", "faults.delay_us=1e7")   # no boot-up is ever heard
    wait_for_log(log, 1, proc)
    os.killpg(proc.pid, signal.SIGINT)
    code, _, err = finish(proc)
    assert code == 130 and last_line(err) == "stopped: signal SIGINT"
    d = read_log(log, frames=False)
    assert d.complete and d.summary["exit_code"] == 130
    assert [e["kind"] for e in d.events][-1] == "signal"


def wait_until_logged(log: Path, proc: subprocess.Popen, seen) -> None:
    """The trigger of the start-up tests: the unfinished log (small chunks) shows seen(LogData)."""
    deadline = time.monotonic() + 120
    while True:
        assert proc.poll() is None and time.monotonic() < deadline, "the run ended before the trigger"
        if log.exists():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", PartialLogWarning)
                try:
                    if seen(read_log(log)):
                        return
                except LogError:
                    pass  # not even the header written yet
        time.sleep(0.05)


def nmt_sent(d) -> bool:
    return bool(np.any((d.frames["can_id"] == 0x000) & (d.frames["direction"] == DIR_TX)))


STARTUP_TIMEOUT_S = 600.0


@pytest.mark.parametrize(("step", "sets", "seen", "sig"), [
    # nobody on the bus: NMT reset communication sent, the boot-up wait would last the timeout
    ("boot-up wait", ["bus.interface=virtual", "bus.channel=t_nobody"], nmt_sent, signal.SIGINT),
    # every reply late: configured, then the CiA 402 enable would cycle for the timeout
    ("CiA 402 enable", ["faults.delay_us=700"],
     lambda d: "drives_operational" in [e["kind"] for e in d.events], signal.SIGTERM),
])
def test_a_signal_during_a_slow_start_up_step_ends_it_at_once(tmp_path, step, sets, seen, sig):
    """A start-up step that would wait its whole timeout (600 s) notices the signal: the run
    ends long before (the bound is half the timeout), exits 128 + signal and logs it."""
    log = tmp_path / "s.mcap"
    args = [a for kv in [*sets, f"loop.startup_timeout_s={STARTUP_TIMEOUT_S}", "log.chunk_size=1024"]
            for a in ("--set", kv)]
    proc = start_run(log, *args)
    wait_until_logged(log, proc, seen)
    sent = time.monotonic()
    os.kill(proc.pid, sig)
    out, err = proc.communicate(timeout=STARTUP_TIMEOUT_S / 2)
    assert time.monotonic() - sent < STARTUP_TIMEOUT_S / 2
    assert proc.returncode == 128 + sig, err
    assert last_line(err) == f"stopped: signal {signal.Signals(sig).name}"
    d = read_log(log, frames=False)
    assert d.complete and d.summary["exit_code"] == 128 + sig, step
    assert np.all(d.records["flags"] & FLAG_STOPPING)  # no control cycle: only the safe stop's
    assert d.events[-1]["kind"] == "signal"
    assert d.events[-1]["detail"] == f"{signal.Signals(sig).name} before control: orderly stop"
    assert "startup_failed" not in [e["kind"] for e in d.events]


def test_a_signal_during_a_long_stop_ramp_cuts_it_to_zero(tmp_path):
    log = tmp_path / "r.mcap"
    proc = start_run(log, "--duration", "120", "--set", "loop.stop_ramp_cycles=100000")
    wait_for_log(log, 300_000, proc)
    os.kill(proc.pid, signal.SIGINT)           # ends control: the 100 000-cycle ramp begins
    time.sleep(1.0)                            # (a trigger: well inside the ramp)
    os.kill(proc.pid, signal.SIGINT)           # cuts it
    code, _, err = finish(proc)
    assert code == 130
    d = read_log(log, frames=False)
    assert [e["detail"] for e in d.events if e["kind"] == "signal"] == [
        "SIGINT: orderly stop", "SIGINT during the stop ramp: torque to zero at once"]
    ramp = d.records[(d.records["flags"] & FLAG_STOPPING) != 0]
    assert 0 < len(ramp) < 100_001
    assert np.all(ramp["tau_cmd"][-1] == 0.0) and np.any(ramp["tau_cmd"][-2] != 0.0)


def test_a_second_signal_cuts_the_ramp_that_follows_a_stop_in_the_start_up(tmp_path):
    """Ctrl-C while the start-up waits (nobody on the bus) ends the start-up; the 100 000-cycle
    ramp that follows runs on a dead bus (its missed-frame counts pass the u2 field: they
    saturate, never a crash) until a second Ctrl-C cuts it; the drives are still disabled."""
    log = tmp_path / "two.mcap"
    proc = start_run(log, "--set", "bus.interface=virtual", "--set", "bus.channel=t_two",
                     "--set", "loop.startup_timeout_s=600", "--set", "loop.stop_ramp_cycles=100000",
                     "--set", "log.chunk_size=1024")
    wait_until_logged(log, proc, nmt_sent)
    os.kill(proc.pid, signal.SIGINT)
    wait_until_logged(log, proc, lambda d: np.any(d.records["flags"] & FLAG_STOPPING))
    os.kill(proc.pid, signal.SIGINT)
    code, _, err = finish(proc)
    assert code == 130, err
    d = read_log(log, frames=False)
    assert [(e["kind"], e["detail"]) for e in d.events] == [
        ("signal", "SIGINT before control: orderly stop"),
        ("signal", "SIGINT during the stop ramp: torque to zero at once")]
    assert 0 < len(d.records) < 100_001 and d.records["tau_cmd"][-1].tolist() == [0.0, 0.0]


# --- shared memory and code from the current directory ------------------------------------------

def test_the_rings_are_anonymous_memory_nothing_in_dev_shm(tmp_path):
    log = tmp_path / "m.mcap"
    proc = start_run(log, "--duration", "60")
    wait_for_log(log, 100_000, proc)
    maps = {pid: Path(f"/proc/{pid}/maps").read_text() for pid in (proc.pid, writer_of(proc))}
    os.killpg(proc.pid, signal.SIGKILL)        # a power cut: nothing is left to clean up
    proc.wait()
    for text in maps.values():
        assert "/dev/shm/" not in text
        assert text.count("/memfd:hil-ring (deleted)") >= 4  # records, frames, events, weights


def test_the_writer_runs_this_trees_code_not_the_current_directorys(tmp_path):
    fake = tmp_path / "hil" / "log"
    fake.mkdir(parents=True)
    (tmp_path / "hil" / "__init__.py").write_text("")
    (fake / "__init__.py").write_text("")
    (fake / "writer.py").write_text("import pathlib\npathlib.Path('FAKE_WRITER_RAN').write_text('x')\n")
    entry = Path(sys.executable).parent / "hil"  # the installed command: its sys.path[0] is bin/
    out = subprocess.run([str(entry), "run", "--no-progress", "--duration", "0.2", "--log", "x.mcap"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert not (tmp_path / "FAKE_WRITER_RAN").exists()
    assert read_log(tmp_path / "x.mcap", frames=False).complete


@pytest.mark.parametrize("path", ["/proc/x.mcap", "/dev/full", "{tmp}", "{tmp}/a-file/x.mcap"])
def test_a_log_that_cannot_be_written_is_one_line_and_exit_2(tmp_path, path):
    (tmp_path / "a-file").write_text("")
    out = hil("run", "--no-progress", "--duration", "0.1", "--log", path.format(tmp=tmp_path))
    assert out.returncode == 2
    assert len(out.stderr.splitlines()) == 1 and out.stderr.startswith("hil run: log "), out.stderr


@pytest.mark.parametrize(("make", "what"), [(os.mkfifo, "a FIFO"), (os.mkdir, "a directory"),
                                            (lambda p: os.symlink("/dev/null", p), "a device")])
def test_a_log_path_that_is_no_regular_file_is_refused_before_the_bus(tmp_path, make, what):
    """A FIFO as --log would hold the writer's open forever: refused by name, no bus opened
    (a bus that would hang if it were: nobody on it, a 600 s start-up)."""
    log = tmp_path / "x.mcap"
    make(log)
    out = hil("run", "--no-progress", "--duration", "0.1", "--log", str(log),
              "--set", "bus.interface=virtual", "--set", "loop.startup_timeout_s=600")
    assert out.returncode == 2
    assert out.stderr == f"hil run: log {log}: is {what}, not a regular file\n"


# --- fault delays deliver later in robot time ---------------------------------------------------

def cycles_through_the_master(delay_us: float, node: int | None, n: int) -> tuple[DriveLink, list]:
    """The real master (DriveLink) on the real sr800sim bus: n SYNC cycles after start-up,
    each the bitmask of encoder frames received in its window and which drives were late."""
    cfg = configs.from_mapping({"faults": {"delay_us": delay_us, "node": node}})
    bus = SR800SimBus(config=cfg)
    link = DriveLink(bus, protocol.ProtocolIds.from_config(cfg.protocol))
    link.send_nmt(protocol.NMT_START)
    seen = []
    for _ in range(n):
        link.send_sync()
        got = link.collect(cfg.loop.recv_timeout_s)
        seen.append((got, [d.late for d in link.drives]))
        link.send_torques(cia402.CW_SHUTDOWN, 0, 0)
    bus.shutdown()
    return link, seen


def test_a_delay_within_the_window_is_on_time_past_it_late_past_the_period_a_cycle_old():
    """Node 1 delayed (cycles after the NMT start's heartbeats have settled): its frame is in
    the window, late (found at the next SYNC), or in the next cycle's window (fresh to the
    master, which cannot tell: a period old)."""
    _, on_time = cycles_through_the_master(500.0, 1, 50)      # node 1's frame at +700 µs of 800
    assert all(s == (3, [False, False]) for s in on_time[5:])
    _, late = cycles_through_the_master(700.0, 1, 50)         # at +900 µs: after the window
    assert all(s == (2, [True, False]) for s in late[5:])
    _, next_cycle = cycles_through_the_master(1000.0, 1, 50)  # at +1.2 ms: in the next window
    assert all(s == (3, [False, False]) for s in next_cycle[5:])


def test_a_slow_host_hears_the_same_frames_in_robot_time(monkeypatch):
    """The receive window on the emulated bus is robot time: a host whose clock jumps a whole
    window between two frames (a preempted process) hears in each cycle what a fast one hears,
    so a delayed run is the same on any machine. (The master used to pass its wall-clock time
    left to the emulator, which took it for robot time: node 1's frame, delayed into the
    window's end, was missed whenever the host was slow there.)"""
    _, fast = cycles_through_the_master(500.0, 1, 50)
    clock = iter(range(10**9))
    monkeypatch.setattr(canopen_master.time, "perf_counter", lambda: next(clock) * 1e-3)  # 1 ms a read
    _, slow = cycles_through_the_master(500.0, 1, 50)
    assert slow == fast and all(s == (3, [False, False]) for s in slow[5:])


@pytest.mark.parametrize(("delay", "code", "reason"), [
    # every state it reads is late; which step it stops at depends on how long the start-up's SDO
    # exchanges (the identity reads and the PDO mapping included) keep the emulated wire busy
    # before the first SYNC
    ("700", 1, "encoder_timeout: no consistent encoder reading of an arm at rest before control"),
    ("1e7", 1, "startup_failed: no boot-up frame from node(s) [1, 2] after NMT reset communication"),
    ("1e9", 2, "hil run: config key 'faults.delay_us': must be in [0, 1e+07], got 1000000000.0"),
])
def test_a_delay_past_the_window_or_the_timeouts_is_not_a_done_run(tmp_path, delay, code, reason):
    out = hil("run", "--no-progress", "--duration", "1", "--log", str(tmp_path / "d.mcap"),
              "--set", f"faults.delay_us={delay}")
    assert out.returncode == code
    assert last_line(out.stderr).removeprefix("stopped: ").startswith(reason)


# --- frames the emulator cannot carry -----------------------------------------------------------

def test_a_classic_frame_longer_than_8_bytes_is_counted_malformed():
    emu = Emulator(configs.load())
    emu.receive(can.Message(arbitration_id=0x201, data=bytes(12), is_extended_id=False, check=False))
    assert emu.stats["rx"] == 1 and emu.stats["rx_malformed"] == 1


@settings(max_examples=300)
@given(cob=st.integers(0, 0x7FF), data=st.binary(max_size=64), fd=st.booleans(), remote=st.booleans(),
       extended=st.booleans())
def test_the_emulator_takes_any_frame_without_raising(cob, data, fd, remote, extended):
    emu = Emulator(configs.load())
    emu.receive(can.Message(arbitration_id=cob, data=data, is_fd=fd, is_remote_frame=remote,
                            is_extended_id=extended, check=False))
    assert emu.stats["rx"] == 1


def test_hil_emulate_sends_delayed_frames_when_the_wall_clock_reaches_them():
    """serve (hil emulate) on a real python-can bus: with a delay every frame still goes out,
    the drives' replies in the order the wire gives them."""
    cfg = configs.from_mapping({"faults": {"delay_us": 2000.0}})
    drives = can.Bus(interface="virtual", channel="t_serve_delay")
    master = can.Bus(interface="virtual", channel="t_serve_delay")
    stop = threading.Event()
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(serve(drives, Emulator(cfg), stop)))
    thread.start()
    try:
        assert [master.recv(5.0).arbitration_id for _ in range(2)] == [0x701, 0x702]  # boot-up
        master.send(can.Message(arbitration_id=0x601, data=protocol.encode_sdo_upload(0x1000, 0),
                                is_extended_id=False))
        assert master.recv(5.0).arbitration_id == 0x581
        master.send(can.Message(arbitration_id=0x000, data=protocol.encode_nmt(protocol.NMT_START),
                                is_extended_id=False))
        master.send(can.Message(arbitration_id=0x080, data=b"\x01", is_extended_id=False))
        assert sorted(master.recv(5.0).arbitration_id for _ in range(4)) == [0x181, 0x182, 0x701, 0x702]
    finally:
        stop.set()
        thread.join(5.0)
        drives.shutdown()
        master.shutdown()
    assert result["delayed"] == 7 and result["sent"] == 7 and result["send_errors"] == 0
