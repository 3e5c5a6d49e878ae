"""`hil run`: one run from config to closed log, with the safe stop on every way out.

The order is fixed: real-time setup, bus, logger, drive bring-up, control loop, then —
whatever ended the loop (duration, trip, signal, bug) — torque ramped to zero, drives
disabled, NMT pre-operational, log closed. Exit codes follow docs/design.md §8.
"""

from __future__ import annotations

import datetime as dt
import platform
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from controller.factory import make_controller
from controller.trajectory import JointReference
from drivers.bus import open_bus
from drivers.canopen_master import DriveLink
from drivers.canopen_startup import StartupError, configure_drives, enable_drives, shut_down, start_operation
from drivers.sr800sim import SR800SimBus
from hil.config import ConfigError
from hil.runtime.loop import ControlLoop, LoopStats
from hil.runtime.pacing import make_pacer
from hil.runtime.safety import TRIP_ENCODER_TIMEOUT, Trip

EXIT_OK, EXIT_STOPPED, EXIT_BAD_INPUT = 0, 1, 2
TRIP_STARTUP = "startup_failed"
TRIP_INTERNAL = "internal_error"
POSE_AGREEMENT_FRAMES = 3  # consecutive consistent encoder frames before the pose is believed
REPO = Path(__file__).resolve().parent.parent


def log_path(config: dict) -> Path:
    if config["log"]["path"]:
        return Path(config["log"]["path"])
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(config["log"]["dir"]) / f"{stamp}-{config['controller']['kind']}.mcap"


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def run_metadata(config: dict, rt_report: dict | None, argv: list[str]) -> dict:
    import mcap

    return {
        "config": config,
        "argv": argv,
        "git_commit": git_commit(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "started_utc": dt.datetime.now(dt.timezone.utc).isoformat(),
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "python-can": can.__version__,
            "mcap": getattr(mcap, "__version__", "unknown"),
        },
        "realtime": rt_report,
    }


class _Signals:
    """SIGINT/SIGTERM become a flag the loop checks once per cycle: the stop stays orderly."""

    def __init__(self, bridge_holder: list) -> None:
        self.received: int | None = None
        self.holder = bridge_holder
        self.previous = {}
        if threading.current_thread() is not threading.main_thread():
            return  # handlers belong to the main thread (a Dask worker runs tasks in others)
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum, _frame) -> None:
        self.received = signum
        for bridge in self.holder:
            bridge.stop_signal = signum

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


@dataclass
class Assembly:
    """The parts of one run, built and wired; `summary` is what the log closes with."""

    config: dict
    bus: can.BusABC
    logger: Any
    link: DriveLink
    loop: ControlLoop
    log: Path | None
    summary: dict = field(default_factory=dict)


@contextmanager
def assemble(config: dict, *, metadata: dict | None = None, config_text: str = "",
             torque_off: bool = False, bus: can.BusABC | None = None,
             logger: Any = None) -> Iterator[Assembly]:
    """Build a run: controller, reference, bus, logger, CANopen master, control loop. The
    logger (with `summary`) and the bus are closed on every way out, an exception included.

    `hil run`, the benchmarks and the tests build their runs here, so they run one thing.
    `bus` and `logger` may be given (a wrapped bus, the benchmarks' null logger)."""
    from hil.log.logger import CycleLogger

    try:
        controller = make_controller(config)
        reference = JointReference(config)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    bus = bus if bus is not None else open_bus(config, role="master")
    try:
        path = None
        if logger is None:
            path = log_path(config)
            path.parent.mkdir(parents=True, exist_ok=True)
            weights = controller.weights()
            # Lockstep has no deadline to keep: a full ring waits for the writer instead of dropping.
            logger = CycleLogger.start(path, config, metadata or {}, config_text,
                                       n_weights=0 if weights is None else int(weights.size),
                                       blocking=config["loop"]["pacing"] == "lockstep")
        assembly = None
        try:
            link = DriveLink(bus, config, on_frame=logger.frame if config["log"]["raw_frames"] else None)
            loop = ControlLoop(config, link, controller, reference, make_pacer(config), logger,
                               torque_off=torque_off, progress=bool(config["loop"]["progress"]),
                               emulated_clock=isinstance(bus, SR800SimBus))
            link.clock = loop.robot_time
            assembly = Assembly(config, bus, logger, link, loop, path)
            yield assembly
        finally:
            logger.close(assembly.summary if assembly is not None else {})
    finally:
        bus.shutdown()


def execute(run: Assembly) -> dict:
    """Bring the drives up, control, then — whatever ended the loop (duration, trip, signal,
    bug) — ramp the torque to zero, disable the drives and go pre-operational. Returns the
    summary the log closes with (also left in run.summary)."""
    config, link, loop, logger = run.config, run.link, run.loop, run.logger
    signals = _Signals([loop])
    stats = loop.stats
    started = time.perf_counter()
    try:
        stats = bring_up_and_run(config, link, loop, logger, loop.torque_off)
    except Exception as err:  # a bug must still end in a safe stop with the log closed
        stats.trip = Trip(TRIP_INTERNAL, f"{type(err).__name__}: {err}")
    wall = time.perf_counter() - started
    if stats.signal is None and signals.received is not None:
        stats.signal = signals.received
    t_end = loop.next_k * loop.period
    if stats.trip is not None:
        logger.event(t_end, stats.trip.kind, stats.trip.detail)
        logger.event(t_end, "safe_stop", f"after cycle {stats.cycles}: torque to zero, drives disabled")
    elif stats.signal is not None:
        logger.event(t_end, "signal", f"{signal.Signals(stats.signal).name}: orderly stop")
    try:
        loop.ramp_to_zero(int(config["loop"]["stop_ramp_cycles"]))
        shut_down(link, loop.idle_cycle, loop.holding)
    except Exception as err:  # the bus itself may be gone; the log still closes
        logger.event(t_end, "shutdown_error", f"{type(err).__name__}: {err}")
    finally:
        signals.restore()
    run.summary.update({
        "cycles": stats.cycles,
        "exit_code": _exit_code(stats),
        "exit_reason": _reason(stats),
        "overruns": stats.overruns,
        "missed_frames": stats.missed_frames,
        "glitches": stats.glitches,
        "dropped_records": logger.dropped_records,
        "dropped_frames": logger.dropped_frames,
        "frames_ignored": link.counters.as_dict(),
        "wall_s": wall,
    })
    return run.summary


def run(config: dict, config_text: str = "", argv: Sequence[str] = (), torque_off: bool = False) -> dict:
    """The Python API of `hil run`: one whole run as configured (hil.config.load_config),
    real-time setup included. Returns its summary: `exit_code` (the process's), `exit_reason`,
    counters, and `log`, the path of the closed log (None if it refused to start)."""
    rt_report = None
    if config["loop"]["pacing"] == "realtime":
        from hil.runtime.rtsetup import apply_realtime

        report = apply_realtime(config["realtime"])
        for line in report.format_lines():
            print(line, file=sys.stderr)
        if config["realtime"]["require"] and not report.all_ok:
            print("hil run: --require-rt: real-time setup incomplete, refusing to start", file=sys.stderr)
            return {"exit_code": EXIT_BAD_INPUT, "exit_reason": "--require-rt: real-time setup incomplete",
                    "log": None}
        rt_report = report.as_dict()
    with assemble(config, metadata=run_metadata(config, rt_report, list(argv)), config_text=config_text,
                  torque_off=torque_off) as assembly:
        summary = execute(assembly)
    summary["log"] = str(assembly.log)
    return summary


def bring_up_and_run(config: dict, link: DriveLink, bridge: ControlLoop, logger,
                     torque_off: bool) -> LoopStats:
    """NMT start, SDO configuration, the CiA 402 enable sequence, a settled start pose inside
    the limits, then the control loop; a failure is a trip (the caller's safe stop follows)."""
    period = float(config["loop"]["period_s"])
    timeout = float(config["loop"]["startup_timeout_s"])
    max_cycles = max(10, round(timeout / period))
    try:
        for note in configure_drives(link, config, timeout):
            logger.event(0.0, "config_mismatch", note)
        start_operation(link, bridge.idle_cycle, max_cycles)
        logger.event(0.0, "drives_operational", "NMT operational, heartbeats seen")
        enable_drives(link, bridge.idle_cycle, max_cycles, operation=not torque_off)
        logger.event(0.0, "drives_enabled", "switched on (torque off)" if torque_off else "operation enabled")
    except StartupError as err:
        bridge.stats.trip = Trip(TRIP_STARTUP, str(err))
        return bridge.stats
    if bridge.stop_signal is not None:
        bridge.stats.signal = bridge.stop_signal
        return bridge.stats
    pose = bridge.settle_pose(bridge.holding, POSE_AGREEMENT_FRAMES, max_cycles)
    if pose is None:
        bridge.stats.trip = Trip(TRIP_ENCODER_TIMEOUT, "no consistent encoder reading before control")
        return bridge.stats
    trip = bridge.safety.pose_in_limits(pose)
    if trip is not None:
        bridge.stats.trip = trip
        return bridge.stats
    bridge.pose = pose
    bridge.pacer.start()
    return bridge.run()


def _exit_code(stats: LoopStats) -> int:
    if stats.trip is not None:
        return EXIT_STOPPED
    if stats.signal is not None:
        return 128 + int(stats.signal)
    return EXIT_OK


def _reason(stats: LoopStats) -> str:
    if stats.trip is not None:
        return f"{stats.trip.kind}: {stats.trip.detail}"
    if stats.signal is not None:
        return f"signal {signal.Signals(stats.signal).name}"
    return "done"
