"""hil/runtime/run.py (assemble, run): one place assembles a run (hil.runtime.run.assemble): the
bus and the logger are closed on every way out, and `run(config)` is the Python API of `hil
run`."""

from __future__ import annotations

import os
from pathlib import Path

import can
import pytest
from log_writers import log_writers

from configs import ConfigError
from configs import load as load_config
from hil.log.mcapio import read_log
from hil.runtime.run import assemble, run


def test_a_logger_that_cannot_start_still_shuts_the_bus(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    config = load_config(None, [f"log.path={blocker / 'x.mcap'}"])   # a directory that cannot exist
    bus = can.Bus(interface="virtual", channel="assembly-1")
    with pytest.raises(OSError), assemble(config, bus=bus):
        pass
    assert bus._is_shutdown


def test_an_error_inside_the_run_closes_the_log_and_the_bus(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    config = load_config(None, [f"log.path={path}"])
    with pytest.raises(RuntimeError), assemble(config) as assembly:
        assembly.summary["note"] = "before the error"
        raise RuntimeError("a bug in the caller")
    assert assembly.bus._is_shutdown
    log = read_log(path)
    assert log.complete and log.summary["note"] == "before the error"


def test_run_is_the_python_api_of_hil_run(tmp_path: Path) -> None:
    path = tmp_path / "api.mcap"
    summary = run(load_config(None, ["loop.duration_s=2.5", f"log.path={path}", "loop.progress=false"]))
    assert (summary["exit_code"], summary["exit_reason"], summary["log"]) == (0, "done", str(path))
    assert summary["cycles"] == 2500
    assert read_log(path).summary["cycles"] == 2500


def test_a_bus_that_fails_to_open_leaves_no_new_log_and_an_old_one_as_it_was(tmp_path: Path) -> None:
    """The writer starts on a thread while the bus opens (only for a new file): a bus that
    then fails takes the new file away; an existing file is never opened before the bus is."""
    from drivers.bus import BusOpenError

    new = tmp_path / "new.mcap"
    bad_bus = load_config(None, ["bus.interface=nosuch", f"log.path={new}"])
    with pytest.raises(BusOpenError), assemble(bad_bus):
        pass
    assert not new.exists()
    old = tmp_path / "old.mcap"
    old.write_bytes(b"a log from before")
    bad_bus = load_config(None, ["bus.interface=nosuch", f"log.path={old}", "log.overwrite=true"])
    with pytest.raises(BusOpenError), assemble(bad_bus):
        pass
    assert old.read_bytes() == b"a log from before"
    assert log_writers(os.getpid()) == []  # the writer booted first is gone with the run that did not start


def test_a_reference_outside_the_workspace_leaves_no_writer_behind(tmp_path: Path) -> None:
    """The writer boots before the controller and the reference are built; a reference the
    arm cannot reach ends it again, and no file is made."""
    path = tmp_path / "never.mcap"
    config = load_config(None, [f"log.path={path}", "trajectory.amplitude_m=[0.6, 0.6]"])
    with pytest.raises(ConfigError, match="outside the workspace"), assemble(config):
        pass
    assert log_writers(os.getpid()) == [] and not path.exists()


def test_a_stop_ramp_that_outlasts_the_u2_counters_saturates_them(tmp_path: Path) -> None:
    """A long stop ramp on a dead bus counts missed frames past the record's u2 field (65 535
    cycles): the record holds the field's maximum, and the ramp ends as a ramp, not a crash."""
    path = tmp_path / "dead.mcap"
    config = load_config(None, [f"log.path={path}", "loop.progress=false"])
    bus = can.Bus(interface="virtual", channel="assembly-dead")   # nobody answers
    with assemble(config, bus=bus) as assembly:
        assembly.hardware.state.missed[:] = (65_534, 7)
        assert assembly.loop.ramp_to_zero(3) is None
    missed = read_log(path).records["missed"]
    assert missed.tolist() == [[65_535, 8], [65_535, 9], [65_535, 10], [65_535, 11]]


def test_an_emcy_the_drives_sent_before_the_start_up_is_logged_and_does_not_trip(tmp_path: Path) -> None:
    """Two runs in a row against one emulator (`hil emulate`): after the first, the drives
    miss its heartbeat and send EMCY 0x8130 while the second has its bus open but has not yet
    reset them. That EMCY is history (the reset and the enable sequence's fault reset come
    after it): the second run logs it as `emcy_before_enable` and runs to its end."""
    import time

    from virtual_drives import emulated_drives

    from drivers import protocol
    from hil.runtime.run import _Signals, execute

    sets = ["bus.interface=virtual", "bus.channel=t_stale_emcy", "protocol.consumer_heartbeat_ms=3000",
            "loop.recv_timeout_s=0.5",
            "loop.duration_s=2.5", "loop.progress=false"]
    with emulated_drives("t_stale_emcy", sets):
        first = run(load_config(None, [*sets, f"log.path={tmp_path / 'first.mcap'}"]))
        assert first["exit_reason"] == "done"
        second = load_config(None, [*sets, f"log.path={tmp_path / 'second.mcap'}"])
        monitor = can.Bus(interface="virtual", channel="t_stale_emcy")
        with assemble(second, bus=can.Bus(interface="virtual", channel="t_stale_emcy")) as assembly:
            deadline = time.monotonic() + 20.0
            while (m := monitor.recv(1.0)) is None or m.arbitration_id != 0x81:
                assert time.monotonic() < deadline, "the drives sent no EMCY"
            assert protocol.decode_emcy(bytes(m.data))[0] == protocol.EMCY_HEARTBEAT
            summary = execute(assembly, _Signals())
        monitor.shutdown()
    assert (summary["exit_reason"], summary["cycles"]) == ("done", 2500)
    events = read_log(tmp_path / "second.mcap").events
    assert [e["kind"] for e in events][:4] == ["drives_operational", "emcy_before_enable",
                                                "emcy_before_enable", "drives_enabled"]
    assert [e["detail"][:19] for e in events[1:3]] == ["node 1: EMCY 0x8130", "node 2: EMCY 0x8130"]


def test_the_writer_booted_early_is_the_one_the_run_takes_and_never_outlives_it(tmp_path: Path) -> None:
    """hil/entry.py boots a writer before the CLI loads (hil.log.boot): the run's logger uses
    that very process; a run that logs inline ends it; one nobody takes ends at exit."""
    from hil.log import boot

    boot.boot_early()
    [early] = log_writers(os.getpid())
    quiet = ["loop.duration_s=0.01", "loop.progress=false"]
    config = load_config(None, [f"log.path={tmp_path / 'a.mcap'}", *quiet])
    with assemble(config) as taken:
        assert taken.logger.writer_pid == early and log_writers(os.getpid()) == [early]
    assert log_writers(os.getpid()) == []
    boot.boot_early()
    inline = load_config(None, [f"log.path={tmp_path / 'b.mcap'}", "log.writer=inline", *quiet])
    with assemble(inline):
        assert log_writers(os.getpid()) == []
    boot.boot_early()
    boot._cancel_early()   # what the exit handler does with a writer no run took
    assert log_writers(os.getpid()) == [] and boot.take_early() is None
