"""The control cycle (docs/design.md §6), always in this order:

SYNC → encoder frames (bounded wait) → decode → safety → controller → clamp/slew →
torque frames → one fixed-size record to the logger.

Everything the cycle touches is built before the first SYNC: frames, arrays, the record
buffer and its packer. A trip or a signal ends control; the caller then runs the safe stop.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from controller.base import FRESH, LATE, MISSING, REJECTED, Controller, Samples
from controller.kinematics import forward
from controller.trajectory import JointReference
from drivers import protocol as p
from drivers.canopen_master import DriveLink
from drivers.protocol import JointScaling
from hil.log.record import (
    CYCLE_DTYPE,
    EVENT_CONTROL_START,
    FLAG_APPROACH,
    FLAG_STOPPING,
    FLAG_TORQUE_OFF,
    RECORD_SIZE,
    RECORD_STRUCT,
    control_start_detail,
)
from hil.runtime.encoder_gate import EncoderGate
from hil.runtime.pacing import LockstepPacer, RealtimePacer
from hil.runtime.safety import (
    TRIP_BUS_OFF,
    TRIP_DRIVE_DISABLED,
    TRIP_DRIVE_FAULT,
    TRIP_EMCY,
    SafetyMonitor,
    TorqueShaper,
    Trip,
)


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
    """One run's control loop over a DriveLink; owns no I/O resources itself."""

    def __init__(
        self,
        config: dict,
        link: DriveLink,
        controller: Controller,
        reference: JointReference,
        pacer: LockstepPacer | RealtimePacer,
        logger,
        torque_off: bool = False,
        progress: bool = False,
        emulated_clock: bool = False,
    ) -> None:
        self.config = config
        self.link = link
        self.controller = controller
        self.reference = reference
        self.pacer = pacer
        self.logger = logger
        self.torque_off = torque_off
        # The controlword of every torque frame while in control: torque-off never enables.
        self.holding = p.CW_SWITCH_ON if torque_off else p.CW_ENABLE_OPERATION
        self.progress = progress
        loop = config["loop"]
        self.period = float(loop["period_s"])
        self.cycles_wanted = round(float(loop["duration_s"]) / self.period)
        self.recv_timeout = float(loop["recv_timeout_s"])
        self.lockstep = loop["pacing"] == "lockstep"
        # On an emulated plant time is the SYNC count (one period per SYNC, whatever the wall
        # clock did); on the robot it is the wall clock.
        self.sync_clock = self.lockstep or emulated_clock
        self.heartbeat_every = max(1, round(config["protocol"]["master_heartbeat_ms"] * 1e-3 / self.period))
        self.weights_every = max(1, int(config["log"]["weights_every"]))
        self.bitrate = float(config["bus"]["bitrate"])
        self.l1 = float(config["robot"]["l1_m"])
        self.l2 = float(config["robot"]["l2_m"])
        self.scaling = [JointScaling.from_config(j) for j in config["joints"]]
        self.safety = SafetyMonitor(config)
        gate_counts = float(config["safety"]["encoder_gate_counts"])
        self.gate = EncoderGate(
            self.period, config["safety"]["max_accel_rad_s2"],
            [j["speed_limit_rad_s"] for j in config["joints"]],
            [gate_counts * sc.rad_per_count for sc in self.scaling])
        self.samples = Samples()
        limits = config["safety"]
        self.shaper = TorqueShaper(limits["torque_limit_nm"], limits["torque_slew_nm_per_cycle"])
        self.stats = LoopStats()
        self.stop_signal: int | None = None
        self.pose = (0.0, 0.0)  # the settled start pose (settle_pose)
        # preallocated state of the cycle
        self.q = np.zeros(2)
        self.q_ref = np.zeros(2)
        self.q_ref_next = np.zeros(2)
        self.xy_ref = np.zeros(2)
        self.tau_sent = np.zeros(2)
        self.dq = [0.0, 0.0]
        self.missed = [0, 0]
        self.since = [0, 0]         # periods since the last accepted encoder frame
        self.sw = [0, 0]            # last accepted statusword per drive
        self.torque_act = [0, 0]    # last accepted torque actual, drive units
        self.rec_buf = bytearray(RECORD_SIZE)
        self.rec = np.frombuffer(self.rec_buf, dtype=CYCLE_DTYPE).reshape(())
        self.pack_into = RECORD_STRUCT.pack_into
        self.inv_period = 1.0 / self.period
        self.load_per_bit = 1.0 / (self.bitrate * self.period)
        self.prev_t0 = 0
        self.next_k = 0  # cycle index of the first stop-ramp record

    # --- time bases ----------------------------------------------------------------------

    def robot_time(self) -> float:
        """The plant's clock, on which heartbeat ages are measured (see sync_clock)."""
        if self.sync_clock:
            return self.link.syncs_sent * self.period
        return time.monotonic()

    # --- cycles without control (start-up, shut-down) --------------------------------------

    def idle_cycle(self, controlword: int) -> None:
        """One SYNC with zero torque and `controlword`: drives the CiA 402 state machine."""
        if not self.lockstep:
            self.pacer.wait()
            self.pacer.finish()
        link = self.link
        link.send_sync()
        if link.syncs_sent % self.heartbeat_every == 0:
            link.send_heartbeat()
        link.collect(self.recv_timeout)
        link.send_torques(controlword, 0, 0)

    def settle_pose(self, controlword: int, agree: int, max_cycles: int) -> tuple[float, float] | None:
        """The start pose, believed only after `agree` consecutive consistent encoder frames
        per joint (a glitch must not become the controller's initial state); None if the
        encoders never agree within max_cycles."""
        streak = [0, 0]
        last = [math.nan, math.nan]
        for _ in range(max_cycles):
            self.idle_cycle(controlword)
            for j, d in enumerate(self.link.drives):
                qn = self.scaling[j].counts_to_rad(d.position)
                ok = d.fresh and self.safety.frame_ok(d.statusword, qn, last[j], 1)
                streak[j] = streak[j] + 1 if ok else 0
                last[j] = qn if d.fresh else math.nan
            if min(streak) >= agree:
                return last[0], last[1]
        return None

    # --- the control loop ----------------------------------------------------------------

    def run(self) -> LoopStats:
        """Control cycles until the duration is done, a trip, or a signal.

        Every cycle is logged, the one that trips too (flagged as stopping, with the torque
        that was in force), so the log shows what the safety checks saw."""
        safety = self.safety
        shaper = self.shaper
        controller = self.controller
        reference = self.reference
        pacer = self.pacer
        logger = self.logger
        stats = self.stats
        q, q_ref, q_ref_next = self.q, self.q_ref, self.q_ref_next
        xy_ref, tau_sent = self.xy_ref, self.tau_sent
        dq, missed = self.dq, self.missed
        samples = self.samples
        period = self.period
        torque_off = self.torque_off
        want_state = p.SW_SWITCHED_ON if torque_off else p.SW_OPERATION_ENABLED
        flag_base = FLAG_TORQUE_OFF if torque_off else 0
        heartbeat_every = self.heartbeat_every
        weights_every = self.weights_every
        has_weights = controller.weights() is not None
        perf_ns = time.perf_counter_ns
        sense, actuate, record = self._sense, self._actuate, self._record
        q[0], q[1] = self.pose
        samples.set_fresh()
        controller.reset(q)
        safety.reset_control()
        reference.start(q)
        logger.event(0.0, EVENT_CONTROL_START, control_start_detail(q))
        consecutive_overruns = 0
        sync_clock = self.sync_clock
        gap = 1
        progress_every = max(1, self.cycles_wanted // 50) if self.progress else 0
        trip: Trip | None = None
        k = 0
        for k in range(self.cycles_wanted):
            if self.stop_signal is not None:
                stats.signal = self.stop_signal
                break
            jitter_ns, t_mono, t0, t_rx = sense(k % heartbeat_every == 0, gap)
            t = k * period
            trip = (
                safety.check_joint(0, q[0], dq[0], missed[0])
                or safety.check_joint(1, q[1], dq[1], missed[1])
                or self._check_drives(want_state)
            )
            if trip is None:
                approaching = reference.fill(k, q_ref, q_ref_next, xy_ref)
                tau = controller.step(q, q_ref, q_ref_next, tau_sent, samples)
                tau0 = float(tau[0])
                tau1 = float(tau[1])
                trip = safety.check_torque(tau0, tau1)
                if trip is None and not torque_off:
                    trip = safety.check_control(q[0] - q_ref[0], q[1] - q_ref[1], tau0, tau1,
                                                tau_sent[0], tau_sent[1])
            if trip is not None:  # this cycle sends nothing new: the safe stop takes over
                record(t, k, t_mono, 0, t_rx, perf_ns(), t0, 0.0, 0.0, 0, FLAG_STOPPING | flag_base)
                self.next_k = k + 1
                break
            if torque_off:
                out0 = out1 = 0.0
            else:
                out0 = shaper.shape(tau0, tau_sent[0], 0)
                out1 = shaper.shape(tau1, tau_sent[1], 1)
            t_tx = actuate(out0, out1)
            overrun = pacer.finish()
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
                    self.next_k = k
                    break
            else:
                consecutive_overruns = 0
            if progress_every and k % progress_every == 0:
                _progress(k, self.cycles_wanted)
        else:
            k = self.cycles_wanted
        if trip is None:
            self.next_k = k
        stats.cycles = k
        stats.trip = trip
        if progress_every:
            sys.stderr.write("\r" + " " * 60 + "\r")
        return stats

    def _sense(self, heartbeat: bool, gap: int) -> tuple[int, int, int, int]:
        """The first half of every cycle (control or stop ramp): wait for it, SYNC (and the
        master's heartbeat), the encoder frames (bounded wait), decoded. Returns the wake-up
        jitter and the clock stamps (monotonic at SYNC, perf at SYNC and after receiving)."""
        jitter_ns = self.pacer.wait()
        t_mono = time.monotonic_ns()
        t0 = time.perf_counter_ns()
        link = self.link
        link.send_sync()
        if heartbeat:
            link.send_heartbeat()
        link.collect(self.recv_timeout)
        t_rx = time.perf_counter_ns()
        self._decode(gap)
        return jitter_ns, t_mono, t0, t_rx

    def _actuate(self, out0: float, out1: float) -> int:
        """The second half: the torques (N·m) as whole drive units, remembered as sent, out in
        the torque frames with the holding controlword. Returns the perf stamp after sending."""
        sc0, sc1 = self.scaling
        u0 = sc0.nm_to_units(out0)
        u1 = sc1.nm_to_units(out1)
        self.tau_sent[0] = sc0.units_to_nm(u0)
        self.tau_sent[1] = sc1.units_to_nm(u1)
        self.link.send_torques(self.holding, u0, u1)
        return time.perf_counter_ns()

    def _decode(self, gap: int) -> None:
        """Accept each fresh encoder frame with a CiA 402 state that passes the glitch gate; for the
        rest, tell the controller why and for how long its joint has had no sample.

        `gap` is the number of periods since the previous cycle (more than one after an
        overrun on the wall clock); speeds divide by the time since the last accepted frame,
        so neither a lost frame nor a skipped period inflates them."""
        stats, safety, gate, q, dq = self.stats, self.safety, self.gate, self.q, self.dq
        missed, since = self.missed, self.since
        kind, age = self.samples.kind, self.samples.age
        for j, d in enumerate(self.link.drives):
            periods = since[j] + gap
            if d.fresh:
                qn = self.scaling[j].counts_to_rad(d.position)
                if safety.state_known(d.statusword) and gate.plausible(j, qn, q[j], dq[j], periods):
                    dq[j] = (qn - q[j]) * self.inv_period / periods
                    q[j] = qn
                    self.sw[j] = d.statusword
                    self.torque_act[j] = d.torque
                    missed[j] = 0
                    since[j] = 0
                    kind[j] = FRESH
                    age[j] = 0
                    continue
                d.fresh = False  # garbage or a glitch: the whole frame is ignored, like a lost one
                stats.glitches += 1
                kind[j] = REJECTED
            else:
                stats.missed_frames += 1
                kind[j] = LATE if d.late else MISSING
            missed[j] += 1
            since[j] = periods
            age[j] = periods

    def _record(self, t: float, k: int, t_mono: int, jitter_ns: int, t_rx: int, t_tx: int, t0: int,
                tau0: float, tau1: float, overrun: int, flags: int) -> None:
        """Pack this cycle into the preallocated record and hand it to the logger."""
        q0, q1 = self.q.tolist()  # one conversion each: cheaper than indexing numpy per element
        r0, r1 = self.q_ref.tolist()
        c0, c1 = self.tau_sent.tolist()
        x_ref, y_ref = self.xy_ref.tolist()
        s0, s1 = self.controller.s.tolist()
        kind0, kind1 = self.samples.kind.tolist()
        sw, missed = self.sw, self.missed
        sc0, sc1 = self.scaling
        x, y = forward(q0, q1, self.l1, self.l2)
        sync_to_sync_ns = t0 - self.prev_t0 if self.prev_t0 else 0
        self.prev_t0 = t0
        self.pack_into(
            self.rec_buf, 0,
            t, q0, q1, r0, r1, q0 - r0, q1 - r1, s0, s1, tau0, tau1, c0, c1,
            sc0.units_to_nm(self.torque_act[0]), sc1.units_to_nm(self.torque_act[1]),
            x, y, x_ref, y_ref, *self.controller.internals.tolist(),
            k, t_mono,
            jitter_ns * 1e-3, (t_tx - t_rx) * 1e-3, (t_tx - t0) * 1e-3, sync_to_sync_ns * 1e-3,
            self.link.cycle_bits * self.load_per_bit,
            missed[0], missed[1], sw[0], sw[1], overrun, flags, kind0 | (kind1 << 2),
        )
        if not self.logger.record(self.rec):
            self.stats.dropped_records += 1

    def _check_drives(self, want_state: tuple[int, int]) -> Trip | None:
        link = self.link
        if link.bus_off:
            return Trip(TRIP_BUS_OFF, "CAN controller reported bus-off")
        if link.new_emcy:
            node, code, register = link.new_emcy[0]
            if code != p.EMCY_NO_ERROR:
                return Trip(TRIP_EMCY, f"node {node}: EMCY 0x{code:04X}, error register 0x{register:02X}")
            link.new_emcy.clear()
        now = self.robot_time()
        for d, statusword in zip(link.drives, self.sw, strict=True):
            if d.fresh and not p.sw_is(statusword, want_state):
                kind = TRIP_DRIVE_FAULT if p.sw_is(statusword, p.SW_FAULT) else TRIP_DRIVE_DISABLED
                return Trip(kind, f"node {d.node}: drive in '{p.state_name(statusword)}'")
            trip = self.safety.check_heartbeat(d.node, now - d.heartbeat_t)
            if trip is not None:
                return trip
        return None

    # --- safe stop -----------------------------------------------------------------------

    def ramp_to_zero(self, cycles: int) -> None:
        """Torque ramps linearly to zero over `cycles` SYNCs, then zero is applied; each of
        these cycles is logged, flagged as stopping."""
        start0, start1 = float(self.tau_sent[0]), float(self.tau_sent[1])
        flags = FLAG_STOPPING | (FLAG_TORQUE_OFF if self.torque_off else 0)
        k = self.next_k
        for i in range(cycles, -1, -1):
            jitter_ns, t_mono, t0, t_rx = self._sense(False, 1)
            frac = i / cycles if cycles else 0.0
            t_tx = self._actuate(start0 * frac, start1 * frac)
            overrun = self.pacer.finish()
            self._record(k * self.period, k, t_mono, jitter_ns, t_rx, t_tx, t0,
                         0.0, 0.0, overrun, flags)
            k += 1
        self.tau_sent[:] = 0.0


def _progress(k: int, total: int) -> None:
    done = (k + 1) / total
    bar = "#" * int(done * 30)
    sys.stderr.write(f"\r[{bar:<30}] {done * 100:5.1f} %  cycle {k + 1}/{total}")
    sys.stderr.flush()

