"""`hil run`: one run from config to closed log, with the safe stop on every way out.

The order is fixed: real-time setup, the log file claimed (`hil.log.logfile`: one run per
file), controller, bus, a listen for another master (none may be on the bus:
`ensure_bus_free`, before anything is sent or logged; a refused run removes the file it
claimed), logger (the writer process, booted early, writes the claimed file), drive bring-up,
control loop, then — whatever ended the loop (duration, trip, signal, bug) — torque ramped to zero, drives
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

from configs import Config, ConfigError, to_dict
from controller.factory import make_controller
from controller.trajectory import JointReference
from drivers.bus import open_bus
from drivers.busowner import BusOwned, listen, listen_window_s, tally, verdict
from drivers.canopen_master import BusDown, WaitInterrupted
from drivers.canopen_startup import DriveParameters, StartupError
from drivers.dcf import Commissioning, commissioning
from drivers.encoder_gate import EncoderGate
from drivers.frames import FrameHook
from drivers.hardware import JointHardware
from drivers.protocol import JointScaling, ProtocolIds
from hil.log import logfile
from hil.log.boot import WriterBoot, take_early
from hil.log.interface import Logger
from hil.log.logfile import LogFile, special_file
from hil.log.logger import CycleLogger
from hil.runtime.loop import TRIP_LOG_LOST, ControlLoop, LoopSettings, LoopStats
from hil.runtime.pacing import LockstepPacer, RealtimePacer, make_pacer
from hil.runtime.safety import TRIP_BUS_DOWN, TRIP_ENCODER_TIMEOUT, Trip

EXIT_OK, EXIT_STOPPED, EXIT_BAD_INPUT = 0, 1, 2
TRIP_STARTUP = "startup_failed"
TRIP_INTERNAL = "internal_error"
TRIP_BUS_OWNED = "bus_owned"  # another master was heard before anything was sent: refused
POSE_AGREEMENT_FRAMES = 3  # consecutive consistent encoder frames before the pose is believed
REPO = Path(__file__).resolve().parent.parent


def log_path(config: Config) -> Path:
    if config.log.path:
        return Path(config.log.path)
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(config.log.dir) / f"{stamp}-{config.controller.kind}.mcap"


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def run_metadata(config: Config, rt_report: dict | None, argv: list[str]) -> dict:
    import mcap

    return {
        "config": to_dict(config),
        "argv": argv,
        "git_commit": git_commit(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "started_utc": dt.datetime.now(dt.timezone.utc).isoformat(),
        "clock": {"epoch_ns": time.time_ns(), "monotonic_ns": time.monotonic_ns()},  # frames' t_ns -> epoch
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "python-can": can.__version__,
            "mcap": getattr(mcap, "__version__", "unknown"),
        },
        "realtime": rt_report,
    }


class _Signals:
    """SIGINT/SIGTERM become a flag, from the first step of a run to its closed log: the loop
    checks it once per cycle, the start-up between its steps, the stop ramp once per cycle
    (a second signal cuts the ramp to zero at once): the stop stays orderly and bounded."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.count = 0  # signals so far: a second one cuts the stop ramp, even before it began
        self.loop: ControlLoop | None = None
        self.previous = {}
        if threading.current_thread() is not threading.main_thread():
            return  # handlers belong to the main thread (a Dask worker runs tasks in others)
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum, _frame) -> None:
        self.received = signum
        self.count += 1
        if self.loop is not None:
            self.loop.stop_signal = signum

    def watch(self, loop: ControlLoop) -> None:
        """From now on a signal stops `loop` (at once if one came while it was built)."""
        self.loop = loop
        loop.stop_signal = self.received

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


@dataclass
class Assembly:
    """The parts of one run, built and wired; `summary` is what the log closes with."""

    config: Config
    bus: can.BusABC
    logger: Logger
    hardware: JointHardware
    loop: ControlLoop
    log: Path | None
    summary: dict = field(default_factory=dict)


def build_hardware(config: Config, bus: can.BusABC, pacer: LockstepPacer | RealtimePacer,
                   on_frame: FrameHook | None, commission: Commissioning | None = None) -> JointHardware:
    """The joints' hardware interface from the config: ids, scalings, the glitch gate's limits,
    what the start-up writes to the drives (their DCFs' objects: `commission`, read from
    protocol.dcf when not given), the master's timing."""
    if commission is None:
        commission = commissioning(config)
    loop, proto, safety = config.loop, config.protocol, config.safety
    period = loop.period_s
    joints = [JointScaling.from_config(j) for j in config.joints]
    gate = EncoderGate(period, safety.max_accel_rad_s2, [j.speed_limit_rad_s for j in config.joints],
                       [safety.encoder_gate_counts * sc.rad_per_count for sc in joints],
                       safety.absurd_speed_rad_s)
    drives = DriveParameters.from_config(config, commission)
    lockstep = loop.pacing == "lockstep"
    emulated = _embedded(bus)

    def pace() -> None:  # a period without control, in real time
        pacer.wait()
        pacer.finish()

    # On an emulated plant time is the SYNC count (one period per SYNC, whatever the wall
    # clock did); on the robot it is the wall clock.
    return JointHardware(bus, ProtocolIds.from_config(proto), joints, gate, drives,
                         sync_counter=proto.sync_counter,
                         master_heartbeat_ms=float(proto.master_heartbeat_ms),
                         recv_timeout_s=loop.recv_timeout_s,
                         sync_clock=lockstep or emulated, simulated_bus=emulated,
                         bitrate_bps=float(config.bus.bitrate),
                         pace=None if lockstep else pace, on_frame=on_frame)


def _embedded(bus: can.BusABC) -> bool:
    """Whether `bus` is the in-process emulator's. Only an emulator bus is an SR800SimBus, and
    one exists only once its module is loaded: a run on a real bus never loads the emulator
    (nor its compiled plant)."""
    sim = sys.modules.get("drivers.sr800sim.bus")
    return sim is not None and isinstance(bus, sim.SR800SimBus)


def ensure_bus_free(config: Config, bus: can.BusABC) -> None:
    """BusOwned if another master is on the bus (drivers/busowner.py); sends nothing. A real
    bus is listened to for the window in wall time. The embedded emulator's bus is this
    process's own, and its clock stands still until the first SYNC: what is on its wire now
    is all a listen could hear, so it is looked at, not waited for (no wall time, no frame
    taken: a lockstep run stays the same run)."""
    ids = ProtocolIds.from_config(config.protocol)
    if _embedded(bus):
        window, seen = 0.0, tally(bus.on_wire(), ids)
    else:
        window = listen_window_s(config.loop.period_s, config.protocol.producer_heartbeat_ms)
        seen = listen(bus, ids, window)
    line = verdict(seen, window)
    if line is not None:
        raise BusOwned(line)


def _claim_log(config: Config) -> LogFile:
    """The log's folder made and its file claimed for this run, before the bus is touched: a
    run refused for its log sends nothing (docs/logs.md, "One run, one file")."""
    path = log_path(config)
    what = special_file(path)
    if what is not None:  # a FIFO would hold the writer's open forever
        raise OSError(f"log {path}: is {what}, not a regular file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OSError(f"log {path}: cannot create its folder ({err.strerror})") from None
    return logfile.claim(path, config.log.overwrite, numbered=not config.log.path)


def _start_logger(config: Config, log: LogFile, controller: Any, metadata: dict | None,
                  config_text: str, boot: WriterBoot | None) -> CycleLogger:
    """The logger started on the claimed file `log`, on the writer `boot` booted earlier."""
    weights = controller.weights()
    # Lockstep has no deadline to keep: a full ring waits for the writer instead of dropping.
    return CycleLogger.start(log.path, config, metadata or {}, config_text,
                             n_weights=0 if weights is None else int(weights.size),
                             blocking=config.loop.pacing == "lockstep", boot=boot, log=log)


@contextmanager
def assemble(config: Config, *, metadata: dict | None = None, config_text: str = "",
             torque_off: bool = False, bus: can.BusABC | None = None,
             logger: Logger | None = None) -> Iterator[Assembly]:
    """Build a run: controller, reference, bus, logger, the joints' hardware, control loop. The
    logger (with `summary`) and the bus are closed on every way out, an exception included.

    `hil run`, the benchmarks and the tests build their runs here, so they run one thing.
    `bus` and `logger` may be given (a wrapped bus, the benchmarks' null logger). The log's
    writer process boots first (`hil run` boots it among its first instructions, before the
    CLI loads): its interpreter and imports overlap the bridge's. The log file is claimed
    before anything else (a run refused for its log touches no bus) and written from when the
    bus is open; a run that does not get that far removes a file it made and leaves one it
    was to replace as it was."""
    log = path = boot = None
    try:
        if logger is None:
            log = _claim_log(config)
            path = log.path
            boot = take_early()   # `hil run` booted one among its first instructions
            if config.log.writer == "process":
                boot = boot or WriterBoot()
            elif boot is not None:
                boot.cancel()
                boot = None
        try:
            controller = make_controller(config)
            reference = JointReference.of(config)
        except ValueError as err:
            raise ConfigError(str(err)) from None
        commission = commissioning(config)   # every DCF checked before the bus is opened
        bus = bus if bus is not None else open_bus(config, role="master")
        ensure_bus_free(config, bus)  # before anything is logged: a refused run leaves no log
    except BaseException:
        if boot is not None:
            boot.cancel()
        if log is not None:
            log.discard()
        if bus is not None:  # the caller's
            bus.shutdown()
        raise
    try:
        if log is not None:
            try:
                logger = _start_logger(config, log, controller, metadata, config_text, boot)
            except BaseException:
                if boot is not None:
                    boot.cancel()  # (a writer that refused the file has ended already)
                raise
        assembly = None
        try:
            pacer = make_pacer(config.loop)
            hardware = build_hardware(config, bus, pacer,
                                      logger.frame_sink if config.log.raw_frames else None, commission)
            loop = ControlLoop(LoopSettings.of(config), hardware, controller, reference, pacer,
                               logger, torque_off=torque_off)
            assembly = Assembly(config, bus, logger, hardware, loop, path)
            yield assembly
        finally:
            logger.close(assembly.summary if assembly is not None else {})
    finally:
        bus.shutdown()


def execute(run: Assembly, signals: _Signals) -> dict:
    """Bring the drives up, control, then — whatever ended the loop (duration, trip, signal,
    bug) — ramp the torque to zero, disable the drives and go pre-operational. Returns the
    summary the log closes with (also left in run.summary)."""
    config, hardware, loop, logger = run.config, run.hardware, run.loop, run.logger
    signals.watch(loop)
    stats = loop.stats
    started = time.perf_counter()
    try:
        stats = bring_up_and_run(config, loop, logger)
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
        phase = " before control" if stats.cycles == 0 else ""  # it came during the start-up
        logger.event(t_end, "signal", f"{signal.Signals(stats.signal).name}{phase}: orderly stop")
    try:
        ended_by_signal = stats.trip is None and stats.signal is not None
        if signals.count > ended_by_signal:  # another signal came before the ramp began: no ramp
            loop.ramp_to_zero(0)
            cut, when = signals.received, "before"
        else:
            cut, when = loop.ramp_to_zero(config.loop.stop_ramp_cycles), "during"
        if cut is not None:
            logger.event(loop.next_k * loop.period, "signal",
                         f"{signal.Signals(cut).name} {when} the stop ramp: torque to zero at once")
            if stats.trip is None and stats.signal is None:
                stats.signal = cut
    except Exception as err:  # a bug in the ramp: the drives are still disabled below
        logger.event(t_end, "shutdown_error", f"stop ramp: {type(err).__name__}: {err}")
    try:
        hardware.deactivate()
    except Exception as err:  # the bus itself may be gone; the log still closes
        logger.event(t_end, "shutdown_error", f"{type(err).__name__}: {err}")
    run.summary.update({
        "cycles": stats.cycles,
        "exit_code": _exit_code(stats),
        "exit_reason": _reason(stats),
        "overruns": stats.overruns,
        "missed_frames": stats.missed_frames,
        "glitches": stats.glitches,
        "dropped_records": logger.dropped_records,
        "dropped_frames": logger.dropped_frames,
        "frames_ignored": hardware.counters.as_dict(),
        "wall_s": wall,
        "drives": [d.identity for d in hardware.link.drives],  # read at bring-up; null: not read
    })
    return run.summary


def run(config: Config, config_text: str = "", argv: Sequence[str] = (), torque_off: bool = False) -> dict:
    """The Python API of `hil run`: one whole run as configured (configs.load),
    real-time setup included. Returns its summary: `exit_code` (the process's), `exit_reason`,
    counters, and `log`, the path of the closed log (None if it refused to start: another
    master on the bus is `bus_owned`, exit 1, with no log and no frame sent). A log lost
    during the run (LogLost, or a writer that could not finish it) makes a run that was
    otherwise done exit 1; `log_lost` then says why and how much the log keeps."""
    signals = _Signals()
    report = None
    try:
        rt_report = None
        if config.loop.pacing == "realtime":
            from hil.runtime.rtsetup import apply_realtime

            report = apply_realtime(config.realtime)
            for line in report.format_lines():
                print(line, file=sys.stderr)
            if config.realtime.require and not report.all_ok:
                print("hil run: --require-rt: real-time setup incomplete, refusing to start", file=sys.stderr)
                return {"exit_code": EXIT_BAD_INPUT, "log": None,
                        "exit_reason": "--require-rt: real-time setup incomplete"}
            rt_report = report.as_dict()
        metadata = run_metadata(config, rt_report, list(argv))
        try:
            with assemble(config, metadata=metadata, config_text=config_text,
                          torque_off=torque_off) as assembly:
                summary = execute(assembly, signals)
        except BusOwned as err:
            print(f"hil run: {err}", file=sys.stderr)
            return {"exit_code": EXIT_STOPPED, "log": None, "exit_reason": f"{TRIP_BUS_OWNED}: {err}"}
    finally:
        signals.restore()
        if report is not None:  # the caller's process goes on (the API, a sweep's worker, a test):
            from hil.runtime.rtsetup import restore_realtime  # its GC, affinity, locks as they were

            restore_realtime(report)
    summary["log"] = str(assembly.log)
    lost = summary["log_lost"] = assembly.logger.lost
    if lost is not None and not summary["exit_reason"].startswith(TRIP_LOG_LOST):
        summary["exit_code"] = summary["exit_code"] or EXIT_STOPPED
        summary["exit_reason"] = (f"{TRIP_LOG_LOST}: {lost}" if summary["exit_reason"] == "done"
                                  else f"{summary['exit_reason']}; {TRIP_LOG_LOST}: {lost}")
    return summary


def bring_up_and_run(config: Config, bridge: ControlLoop, logger: Logger) -> LoopStats:
    """Drives configured (NMT, SDO) and activated (the CiA 402 enable sequence), a settled start
    pose inside the limits, then the control loop; a failure is a trip (the caller's safe stop
    follows). A signal during the start-up ends its wait within STOP_CHECK_S, whatever the
    step's timeout: the run then stops as for a signal in the loop."""
    link = bridge.hardware.link
    link.stop_requested = lambda: bridge.stop_signal is not None
    try:
        link.check_stop()
        return _bring_up(config, bridge, logger)
    except WaitInterrupted:
        bridge.stats.signal = bridge.stop_signal
        return bridge.stats
    except BusDown as err:
        bridge.stats.trip = Trip(TRIP_BUS_DOWN, str(err))
        return bridge.stats
    finally:
        link.stop_requested = None  # the safe stop's cycles run to their end


def _bring_up(config: Config, bridge: ControlLoop, logger: Logger) -> LoopStats:
    timeout = config.loop.startup_timeout_s
    hardware, torque_off = bridge.hardware, bridge.torque_off
    try:
        for kind, note in hardware.configure(timeout):
            logger.event(0.0, kind, note)
        logger.event(0.0, "drives_operational", "NMT operational, heartbeats seen")
        for node, code, register in hardware.forget_emcy():
            logger.event(0.0, "emcy_before_enable",
                         f"node {node}: EMCY 0x{code:04X}, error register 0x{register:02X}, "
                         "before the enable sequence (its fault reset follows): not a trip")
        hardware.activate(torque_off, timeout)
        logger.event(0.0, "drives_enabled", "switched on (torque off)" if torque_off else "operation enabled")
    except StartupError as err:
        hardware.link.check_stop()  # a signal or a lost bus can make a step fail: that is the cause
        bridge.stats.trip = Trip(TRIP_STARTUP, str(err))
        return bridge.stats
    pose = hardware.settle_pose(POSE_AGREEMENT_FRAMES, timeout)
    if pose is None:
        margin = config.safety.encoder_gate_counts
        bridge.stats.trip = Trip(TRIP_ENCODER_TIMEOUT, "no consistent encoder reading of an arm at rest "
                                 f"before control (within {margin:g} counts a period)")
        return bridge.stats
    trip = bridge.safety.pose_in_limits(pose)
    if trip is not None:
        bridge.stats.trip = trip
        return bridge.stats
    hardware.link.check_stop()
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
