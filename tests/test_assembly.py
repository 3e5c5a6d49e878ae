"""One place assembles a run (hil.runtime.run.assemble): the bus and the logger are closed on
every way out, and `run(config)` is the Python API of `hil run`."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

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
