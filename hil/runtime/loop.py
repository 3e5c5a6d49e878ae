"""The control cycle (docs/design.md §6), always in this order:

SYNC → encoder frames (bounded wait) → decode → safety → controller → clamp/slew →
torque frames → one fixed-size record to the logger.

The wire is the hardware interface's (drivers.hardware.JointHardware): the loop reads rad,
N·m and facts about the drives and writes N·m; it never sees counts, controlwords or
statuswords. Everything the cycle touches is built before the first SYNC: frames, arrays,
the record buffer and its packer. A trip or a signal ends control; the caller then runs the
safe stop.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from math import cos, sin

import numpy as np

from configs import Config
from controller.base import Controller, Samples
from controller.trajectory import JointReference
from drivers.hardware import JointHardware
from hil.log.interface import Logger, LogLost
from hil.log.record import (
    CYCLE_DTYPE,
    EVENT_CONTROL_START,
    FLAG_APPROACH,
    FLAG_STOPPING,
    FLAG_TORQUE_OFF,
    RECORD_SIZE,
    RECORD_STRUCT,
    U16_MAX,
    control_start_detail,
)
from hil.runtime.pacing import LockstepPacer, RealtimePacer
from hil.runtime.safety import SafetyLimits, SafetyMonitor, TorqueShaper, Trip

TRIP_LOG_LOST = "log_lost"  # the log writer died, failed or stalled: a run without its log stops


@dataclass(frozen=True)
class LoopSettings:
    """What the loop is told, gathered once where the run is assembled (`of`): its period and
    length in cycles, how often the NN weights are logged, the arm's link lengths (the
    record's Cartesian position), the progress bar, and the safety limits."""

    period_s: float
    cycles: int         # loop.duration_s in periods, the approach included
    weights_every: int  # log.weights_every: cycles between two weights records
    l1_m: float
    l2_m: float
    progress: bool      # the bar on stderr: loop.progress, and only where stderr is a terminal
    limits: SafetyLimits

    @classmethod
    def of(cls, config: Config) -> LoopSettings:
        loop = config.loop
        return cls(loop.period_s, round(loop.duration_s / loop.period_s), config.log.weights_every,
                   config.robot.l1_m, config.robot.l2_m, loop.progress and _stderr_is_a_terminal(),
                   SafetyLimits.of(config))


def _stderr_is_a_terminal() -> bool:
    """As the CLI checks: a bar redrawn into a pipe or a file (a script's, a notebook's, a
    service's log) is only noise."""
    try:
        return sys.stderr is not None and sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced by an object without isatty, or closed
        return False


@dataclass
class LoopStats:
    """What the run did, for the summary and the log's closing record."""

    cycles: int = 0
    overruns: int = 0
    missed_frames: int = 0
    glitches: int = 0
    dropped_records: int = 0
    trip: Trip | None = None
    signal: int | None = None


class ControlLoop:
    """One run's control loop over the joints' hardware interface; owns no I/O resources."""

    def __init__(
        self,
        settings: LoopSettings,
        hardware: JointHardware,
        controller: Controller,
        reference: JointReference,
        pacer: LockstepPacer | RealtimePacer,
        logger: Logger,
        torque_off: bool = False,
    ) -> None:
        self.hardware = hardware
        self.controller = controller
        self.reference = reference
        self.pacer = pacer
        self.logger = logger
        self.torque_off = torque_off
        self.progress = settings.progress
        self.period = settings.period_s
        self.cycles_wanted = settings.cycles
        self.weights_every = settings.weights_every
        self.l1, self.l2 = settings.l1_m, settings.l2_m
        limits = settings.limits
        self.safety = SafetyMonitor(limits)
        state = hardware.state
        # The controller reads the hardware's own arrays, loaned as they are (nothing is copied).
        self.samples = Samples()
        self.samples.kind, self.samples.age = state.kind, state.age
        self.shaper = TorqueShaper(limits.safety.torque_limit_nm, limits.safety.torque_slew_nm_per_cycle)
        self.stats = LoopStats()
        self.stop_signal: int | None = None
        # preallocated state of the cycle (q and the torque in force are the hardware's)
        self.q = state.q
        self.tau_sent = state.tau_sent
        # q_ref(k), q_ref(k+1), the Cartesian reference: rows of the one array the reference fills
        self.refs = np.zeros((3, 2))
        self.q_ref, self.q_ref_next, self.xy_ref = self.refs
        self.rec_buf = bytearray(RECORD_SIZE)
        self.rec = np.frombuffer(self.rec_buf, dtype=CYCLE_DTYPE).reshape(())
        self.next_k = 0  # the k after the last record written: the stop ramp's first
        self._record = self._recorder()

    # --- the control loop ----------------------------------------------------------------

    def run(self) -> LoopStats:
        """Control cycles until the duration is done, a trip, or a signal.

        Every cycle is logged, the one that trips too (flagged as stopping, with the torque
        that was in force), so the log shows what the safety checks saw. A lost log is a
        trip: the cycle whose record found the writer gone had sent its torques."""
        try:
            return self._control()
        except LogLost as err:
            self.stats.trip = Trip(TRIP_LOG_LOST, str(err))
            self.stats.cycles = self.next_k = err.k + 1
            self._count_samples()
            if self.progress:
                sys.stderr.write("\r" + " " * 80 + "\r")
            return self.stats
        except Exception:
            # A bug: the caller's safe stop follows. The cycles counted and the ramp's first k
            # are the control records written (the interrupted cycle wrote none).
            self.stats.cycles = self.next_k
            self._count_samples()
            raise

    def _control(self) -> LoopStats:
        safety = self.safety
        shaper = self.shaper
        controller = self.controller
        reference = self.reference
        pacer = self.pacer
        logger = self.logger
        stats = self.stats
        hardware = self.hardware
        state = hardware.state
        q, q_ref, q_ref_next = self.q, self.q_ref, self.q_ref_next
        refs, tau_sent = self.refs, self.tau_sent
        q_floats, sent_floats = state.q_floats, state.sent_floats
        check_sensed, check_output = safety.check_sensed, safety.check_output
        check_torque = safety.check_torque
        samples = self.samples
        period = self.period
        torque_off = self.torque_off
        want_state = hardware.holding_state
        flag_base = FLAG_TORQUE_OFF if torque_off else 0
        heartbeat_every = hardware.heartbeat_every
        weights_every = self.weights_every
        has_weights = controller.weights() is not None
        perf_ns = time.perf_counter_ns
        record, shape = self._record, shaper.shape
        # _sense and _actuate, inline: their collaborators bound once for the whole run
        wait, finish, read, write = pacer.wait, pacer.finish, hardware.read, hardware.write
        monotonic_ns = time.monotonic_ns
        controller.reset(q)  # q is the settled start pose (JointHardware.settle_pose)
        safety.reset_control()
        reference.start(q)
        logger.event(0.0, EVENT_CONTROL_START, control_start_detail(q))
        consecutive_overruns = 0
        sync_clock = hardware.sync_clock
        gap = 1
        progress_every = max(1, self.cycles_wanted // 50) if self.progress else 0
        started = time.monotonic()
        trip: Trip | None = None
        k = 0
        for k in range(self.cycles_wanted):
            if self.stop_signal is not None:
                stats.signal = self.stop_signal
                break
            jitter_ns = wait()
            t_mono = monotonic_ns()
            t0 = perf_ns()
            read(gap, k % heartbeat_every == 0)
            t_rx = state.received_ns
            t = k * period
            # The checks take plain floats: the hardware keeps q and the torque in force as such too
            q0, q1 = q_floats
            sent0, sent1 = sent_floats
            trip = check_sensed(q0, q1, state, want_state)
            if trip is None:
                approaching = reference.fill(k, refs)
                tau0, tau1 = controller.step(q, q_ref, q_ref_next, tau_sent, samples).tolist()
                if torque_off:
                    trip = check_torque(tau0, tau1)
                else:
                    r0, r1 = q_ref.tolist()
                    trip = check_output(tau0, tau1, q0 - r0, q1 - r1, sent0, sent1)
            if trip is not None:  # this cycle sends nothing new: the safe stop takes over
                record(t, k, t_mono, 0, t_rx, perf_ns(), t0, 0.0, 0.0, 0, FLAG_STOPPING | flag_base)
                break
            if torque_off:
                out0 = out1 = 0.0
            else:
                out0 = shape(tau0, sent0, 0)
                out1 = shape(tau1, sent1, 1)
            write(out0, out1)
            t_tx = perf_ns()
            overrun = finish()
            gap = 1 if sync_clock else 1 + overrun
            record(t, k, t_mono, jitter_ns, t_rx, t_tx, t0, tau0, tau1, overrun,
                   flag_base | (FLAG_APPROACH if approaching else 0))
            if has_weights and k % weights_every == 0:
                logger.weights(k, t, controller.weights())  # refills the controller's own buffer
            if overrun:
                stats.overruns += overrun
                consecutive_overruns += 1
                trip = safety.check_overruns(consecutive_overruns)
                if trip is not None:
                    k += 1
                    break
            else:
                consecutive_overruns = 0
            if progress_every and k % progress_every == 0:
                _progress(k, self.cycles_wanted, started)
        else:
            k = self.cycles_wanted
        stats.cycles = k
        stats.trip = trip
        self._count_samples()
        if progress_every:
            sys.stderr.write("\r" + " " * 80 + "\r")
        return stats

    def _sense(self, heartbeat: bool, gap: int) -> tuple[int, int, int, int]:
        """The first half of every cycle (control or stop ramp): wait for it, then the
        hardware's read (SYNC, the master's heartbeat if due, the encoder frames, the state).
        Returns the wake-up jitter and the clock stamps (monotonic at SYNC, perf at SYNC and
        after receiving)."""
        jitter_ns = self.pacer.wait()
        t_mono = time.monotonic_ns()
        t0 = time.perf_counter_ns()
        self.hardware.read(gap, heartbeat)
        return jitter_ns, t_mono, t0, self.hardware.state.received_ns

    def _actuate(self, out0: float, out1: float) -> int:
        """The second half: the torques (N·m) to the hardware, which leaves what it sent in
        tau_sent. Returns the perf stamp after sending."""
        self.hardware.write(out0, out1)
        return time.perf_counter_ns()

    def _count_samples(self) -> None:
        state = self.hardware.state
        self.stats.glitches = state.glitches
        self.stats.missed_frames = state.missed_frames

    def _recorder(self) -> Callable[..., None]:
        """record(t, k, t_mono, jitter_ns, t_rx, t_tx, t0, tau0, tau1, overrun, flags): pack
        this cycle into the preallocated record and hand it to the logger. Made once with
        everything it reads bound (the hardware's arrays and plain floats, the controller,
        the struct): it runs every cycle, and each attribute looked up costs the cycle."""
        state = self.hardware.state
        q_floats, sent_floats, refs = state.q_floats, state.sent_floats, self.refs
        sw, missed, torque, kinds = state.statusword, state.missed, state.torque, state.kind_codes
        controller, logger, stats = self.controller, self.logger, self.stats
        load_per_bit = self.hardware.load_per_bit
        pack_into, buf, rec = RECORD_STRUCT.pack_into, self.rec_buf, self.rec
        l1, l2 = self.l1, self.l2
        prev_t0 = 0

        def record(t: float, k: int, t_mono: int, jitter_ns: int, t_rx: int, t_tx: int, t0: int,
                   tau0: float, tau1: float, overrun: int, flags: int) -> None:
            nonlocal prev_t0
            q0, q1 = q_floats
            (r0, r1), _, (x_ref, y_ref) = refs.tolist()  # one conversion: cheaper than indexing numpy
            s0, s1 = controller.s.tolist()
            kind0, kind1 = kinds
            a = q0 + q1  # controller.kinematics.forward, inline (the same expressions: the same floats)
            x, y = l1 * cos(q0) + l2 * cos(a), l1 * sin(q0) + l2 * sin(a)
            sync_to_sync_ns = t0 - prev_t0 if prev_t0 else 0
            prev_t0 = t0
            pack_into(
                buf, 0,
                t, q0, q1, r0, r1, q0 - r0, q1 - r1, s0, s1, tau0, tau1, sent_floats[0], sent_floats[1],
                torque[0], torque[1],
                x, y, x_ref, y_ref, *controller.internals.tolist(),
                k, t_mono,
                jitter_ns * 1e-3, (t_tx - t_rx) * 1e-3, (t_tx - t0) * 1e-3, sync_to_sync_ns * 1e-3,
                state.bus_bits * load_per_bit,
                missed[0], missed[1], sw[0], sw[1], overrun if overrun < U16_MAX else U16_MAX, flags,
                kind0 | (kind1 << 2),
            )
            self.next_k = k + 1
            if not logger.record(rec):
                stats.dropped_records += 1

        return record

    # --- safe stop -----------------------------------------------------------------------

    def ramp_to_zero(self, cycles: int) -> int | None:
        """Torque ramps linearly to zero over `cycles` SYNCs, then zero is applied; each of
        these cycles is logged, flagged as stopping. A signal during the ramp cuts it short:
        zero at once (returns that signal, else None). A log lost here is already said by
        the logger (its `lost`); the ramp goes on."""
        start0, start1 = self.hardware.state.sent_floats
        flags = FLAG_STOPPING | (FLAG_TORQUE_OFF if self.torque_off else 0)
        k = self.next_k
        self.stop_signal = None  # the signal that ended control (if any) is in stats.signal
        cut = None
        i = cycles
        while i >= 0:
            if i and self.stop_signal is not None:
                cut, i = self.stop_signal, 0
            jitter_ns, t_mono, t0, t_rx = self._sense(False, 1)
            frac = i / cycles if cycles else 0.0
            t_tx = self._actuate(start0 * frac, start1 * frac)
            overrun = self.pacer.finish()
            with contextlib.suppress(LogLost):
                self._record(k * self.period, k, t_mono, jitter_ns, t_rx, t_tx, t0,
                             0.0, 0.0, overrun, flags)
            k += 1
            i -= 1
        self._count_samples()
        return cut


def _progress(k: int, total: int, started: float) -> None:
    """The bar on stderr, with the wall time left at the pace so far (ETA)."""
    done = (k + 1) / total
    bar = "#" * int(done * 30)
    left = (time.monotonic() - started) * (total - k - 1) / (k + 1)
    sys.stderr.write(f"\r[{bar:<30}] {done * 100:5.1f} %  cycle {k + 1}/{total}  ETA {left:4.0f} s ")
    sys.stderr.flush()

