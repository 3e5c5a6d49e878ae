"""The two CiA 402 joint drives as a hardware interface in SI units (cf. ros2_control's
SystemInterface): the loop reads radians and N·m and writes N·m; counts, controlwords and
statuswords stay in here.

Life cycle: `configure` (NMT reset, boot-up, SDO parameters and the PDO mapping, NMT start,
operational heartbeats), `activate` (the CiA 402 enable sequence), `settle_pose` (the start pose the
control begins from), then per control cycle `read` and `write`, and `deactivate` (zero
torque, drives disabled, NMT pre-operational). The cycles without control that start-up and
shut-down need are run here, paced by the caller's `pace` in real time.

`read` fills one preallocated `JointState` in place: per joint the last accepted position
(rad), its speed, the torque actual (N·m) and what became of this cycle's sample (fresh,
missing, late or rejected, with its age); per drive its CiA 402 state and heartbeat age; the
bus-off flag and an EMCY reporting an error. The safety monitor turns those facts into trips.
Nothing is allocated per cycle: plain floats and ints, and the few numpy arrays the
controller reads, rewritten in place.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import can
import numpy as np

from drivers import protocol
from drivers.canopen_master import Counters, DriveLink
from drivers.canopen_startup import (
    DriveParameters,
    configure_drives,
    enable_drives,
    shut_down,
    start_operation,
    until,
)
from drivers.cia402 import (
    CW_ENABLE_OPERATION,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    STATE_BITS,
    STATE_OF_BITS,
    Cia402State,
    state_of,
)
from drivers.encoder_gate import EncoderGate
from drivers.frames import FrameHook
from numeric.samples import FRESH, LATE, MISSING, REJECTED

MISSED_MAX = 0xFFFF  # the consecutive-miss count saturates here (the log's u2 field); trips come far before


class JointState:
    """What `read` knows after this cycle; preallocated, rewritten in place each cycle.

    q, kind, age and tau_sent are numpy arrays because the controller reads them as such
    (the loop hands them over as they are); the rest are plain numbers and lists."""

    def __init__(self, nodes: tuple[int, int]) -> None:
        self.nodes = nodes
        self.q = np.zeros(2)                    # rad: the last accepted sample per joint
        self.q_floats = [0.0, 0.0]              # q as plain floats: the checks and the record read these
        self.dq = [0.0, 0.0]                    # rad/s between the last two accepted samples
        self.torque = [0.0, 0.0]                # N·m: torque actual of the last accepted frame
        self.kind = np.zeros(2, dtype=np.int64)  # FRESH .. REJECTED, this cycle
        self.kind_codes = [FRESH, FRESH]         # kind as plain ints: the record reads these
        self.age = np.zeros(2, dtype=np.int64)   # periods since q[j] was measured: 0 when fresh
        self.fresh = [False, False]             # kind == FRESH, as plain bools
        self.missed = [0, 0]                    # consecutive cycles without an accepted sample
        self.drive_state = [Cia402State.UNKNOWN, Cia402State.UNKNOWN]  # of the last accepted frame
        self.statusword = [0, 0]                # of the last frame accepted in control: the log's
        self.heartbeat_age = [0.0, 0.0]         # s since each drive's last heartbeat
        self.bus_off = False                    # the CAN controller reported bus-off
        self.bus_down: str | None = None        # why the bus cannot be used any more (gone, closed)
        self.emcy: tuple[int, int, int] | None = None  # (node, code, register) of an error EMCY
        self.tau_sent = np.zeros(2)             # N·m: the torque last written, as quantised
        self.sent_floats = [0.0, 0.0]           # tau_sent as plain floats
        self.bus_bits = 0                       # bits on the wire since this cycle's SYNC
        self.received_ns = 0                    # perf_counter_ns once the cycle's frames were in
        self.glitches = 0                       # rejected samples since the start pose
        self.missed_frames = 0                  # missing and late samples since the start pose


class JointHardware:
    """The CANopen master of the two joint drives, in SI units; owns the DriveLink."""

    def __init__(
        self,
        bus: can.BusABC,
        ids: protocol.ProtocolIds,
        joints: Sequence[protocol.JointScaling],
        gate: EncoderGate,
        drives: DriveParameters,
        *,
        sync_counter: bool,
        master_heartbeat_ms: float,
        recv_timeout_s: float,
        sync_clock: bool,
        simulated_bus: bool,
        bitrate_bps: float,
        pace: Callable[[], object] | None = None,
        on_frame: FrameHook | None = None,
    ) -> None:
        """`sync_clock`: time is the SYNC count (an emulated plant, or lockstep) rather than
        the monotonic clock; heartbeat ages are measured on it. `simulated_bus`: the drives
        live on the SYNC count (an emulator in this process), so the start-up's cyclic steps
        count their deadlines on it and a lockstep bring-up is reproducible; on any other bus
        those deadlines are monotonic seconds, however long a cycle waits. `pace` is called
        before each cycle without control (real time); None runs them back to back (lockstep).
        `bitrate_bps`: the bus's bit rate, for `bus_load`."""
        self.period = drives.period_s
        self.parameters = drives
        self.scaling = tuple(joints)
        self.gate = gate
        self.recv_timeout = recv_timeout_s
        self.sync_clock = sync_clock
        self.pace = pace
        self.heartbeat_every = max(1, round(master_heartbeat_ms * 1e-3 / self.period))
        self.link = DriveLink(bus, ids, sync_counter=sync_counter, on_frame=on_frame,
                              clock=self.robot_time, send_grace_s=self.period)
        self.startup_clock: Callable[[], float] = self._sync_time if simulated_bus else time.monotonic
        # Lockstep on a real bus: a drive with a clock of its own (any but the emulator, whose
        # clock is the SYNC) sends its heartbeat on wall time, which a lockstep run faster than
        # real time outpaces; a heartbeat is lost only once it is overdue on both clocks.
        self._wall_heartbeats = sync_clock and not simulated_bus
        self.codec = protocol.PdoCodec.of(drives.tpdo1_map, drives.rpdo1_map)
        self.ids = ids
        self.state = JointState(ids.nodes)
        self._holding = CW_SHUTDOWN  # the controlword of every torque frame; set by activate
        self.holding_state = Cia402State.OPERATION_ENABLED  # what an active drive reports
        self.inv_period = 1.0 / self.period
        self.load_per_bit = 1.0 / (bitrate_bps * self.period)  # one bit time's share of a period
        self._since = [0, 0]     # periods since the last accepted sample
        # Per joint, what read() and write() convert with: JointScaling's own methods, bound once.
        self._to_rad = tuple(sc.counts_to_rad for sc in self.scaling)
        self._to_nm = tuple(sc.units_to_nm for sc in self.scaling)
        self._to_units = tuple(sc.nm_to_units for sc in self.scaling)

    @property
    def counters(self) -> Counters:
        """Frames the master ignored, by reason (drivers.canopen_master.Counters)."""
        return self.link.counters

    @property
    def bus_load(self) -> float:
        """The share of this cycle's period the wire was busy so far (every frame since its
        SYNC, at its worst-case stuffed length: drivers.bustiming)."""
        return self.state.bus_bits * self.load_per_bit

    def robot_time(self) -> float:
        """The plant's clock: one period per SYNC on an emulated plant, else the wall clock."""
        if self.sync_clock:
            return self.link.syncs_sent * self.period
        return time.monotonic()

    def _sync_time(self) -> float:
        return self.link.syncs_sent * self.period

    # --- life cycle ------------------------------------------------------------------------

    def configure(self, timeout_s: float) -> list[tuple[str, str]]:
        """Communication up: NMT reset, boot-up, SDO parameters, NMT start, operational
        heartbeats, each step within `timeout_s`. Returns notes for the log as (event kind, text): a
        drive disagreeing with the config, one that sent no boot-up; StartupError if not."""
        notes = configure_drives(self.link, self.scaling, self.parameters, timeout_s)
        self.link.use_codec(self.codec)  # the drives now send and take the configured mapping
        start_operation(self.link, self._idle, timeout_s, self.startup_clock)
        return notes

    def forget_emcy(self) -> list[tuple[int, int, int]]:
        """The error EMCYs (node, code, register) heard so far, forgotten. Before the enable
        sequence they are history: sent before the NMT reset (a drive that lost the previous
        run's heartbeat), or reporting a fault that the enable sequence's fault reset clears,
        or fails on. Whether the bridge's socket was open when they were sent then changes
        nothing; an EMCY from the enable sequence on still stops the run."""
        heard = [e for e in self.link.new_emcy if e[1] != protocol.EMCY_NO_ERROR]
        self.link.new_emcy.clear()
        self.state.emcy = None
        return heard

    def activate(self, torque_off: bool, timeout_s: float) -> None:
        """The CiA 402 enable sequence: to operation enabled, or only switched on (torque off:
        the drives never apply torque), each state within `timeout_s`. Raises StartupError if
        the drives do not follow."""
        self._holding = CW_SWITCH_ON if torque_off else CW_ENABLE_OPERATION
        self.holding_state = Cia402State.SWITCHED_ON if torque_off else Cia402State.OPERATION_ENABLED
        enable_drives(self.link, self._idle, timeout_s, self.startup_clock, operation=not torque_off)

    def settle_pose(self, agree: int, timeout_s: float) -> tuple[float, float] | None:
        """The start pose, believed only after `agree` consecutive consistent encoder frames
        per joint, each within the noise margin of the one before (a glitch must not become the
        controller's initial state, nor a coasting arm its state at rest); None if they never
        agree within `timeout_s`. The state then starts from it: at rest, fresh."""
        streak = [0, 0]
        last = [float("nan"), float("nan")]
        gate = self.gate
        passed = until(self.startup_clock, timeout_s)
        while not passed():
            self._idle(self._holding)
            for j, d in enumerate(self.link.drives):
                qn = self.scaling[j].counts_to_rad(d.position)
                ok = (d.fresh and state_of(d.statusword) is not Cia402State.UNKNOWN
                      and gate.plausible_at_start(qn, last[j], 1) and gate.at_rest(j, qn, last[j]))
                streak[j] = streak[j] + 1 if ok else 0
                last[j] = qn if d.fresh else float("nan")
            if min(streak) >= agree:
                self._start_from(last[0], last[1])
                return last[0], last[1]
        return None

    def _start_from(self, q0: float, q1: float) -> None:
        st = self.state
        st.q[0], st.q[1] = q0, q1
        st.q_floats[:] = (q0, q1)
        st.dq[:] = (0.0, 0.0)
        self._since[:] = (0, 0)
        st.missed[:] = (0, 0)
        st.kind[:] = FRESH
        st.kind_codes[:] = (FRESH, FRESH)
        st.age[:] = 0
        st.fresh[:] = (True, True)
        for j, d in enumerate(self.link.drives):  # the settling frames' states (known ones)
            st.drive_state[j] = state_of(d.statusword)
        st.glitches = st.missed_frames = 0

    def deactivate(self) -> None:
        """Zero torque applied (one SYNC after it was sent, still in the holding state), drives
        disabled, NMT pre-operational."""
        self.state.tau_sent[:] = 0.0
        self.state.sent_floats[:] = (0.0, 0.0)
        shut_down(self.link, self._idle, self._holding)

    def _idle(self, controlword: int) -> None:
        """One SYNC with zero torque and `controlword`: drives the CiA 402 state machine.
        Each is a point where a requested stop ends a start-up step (DriveLink.check_stop)."""
        self.link.check_stop()
        if self.pace is not None:
            self.pace()
        link = self.link
        link.send_sync()
        if link.syncs_sent % self.heartbeat_every == 0:
            link.send_heartbeat()
        link.collect(self.recv_timeout)
        link.send_torques(controlword, 0, 0)

    # --- the control cycle -----------------------------------------------------------------

    def read(self, gap: int, heartbeat: bool) -> None:
        """SYNC (and the master's heartbeat), the cycle's encoder frames (bounded wait), then
        the state. A fresh frame with a CiA 402 state whose position passes the glitch gate is
        accepted; the rest are rejected (garbage or a glitch: ignored like a lost frame),
        missing or late, and the joint keeps its last accepted sample.

        `gap` is the number of periods since the previous cycle (more than one after an
        overrun on the wall clock); speeds divide by the time since the last accepted frame,
        so neither a lost frame nor a skipped period inflates them."""
        link = self.link
        link.send_sync()
        if heartbeat:
            link.send_heartbeat()
        link.collect(self.recv_timeout)
        st = self.state
        st.received_ns = time.perf_counter_ns()
        plausible, inv_period = self.gate.plausible, self.inv_period
        q, q_float, dq, torque = st.q, st.q_floats, st.dq, st.torque
        missed, since, fresh = st.missed, self._since, st.fresh
        kind, age, drive_state, statusword = st.kind, st.age, st.drive_state, st.statusword
        codes = st.kind_codes
        j = 0
        for d in link.drives:
            periods = since[j] + gap
            if d.fresh:
                qn = self._to_rad[j](d.position)
                sw = d.statusword
                state = STATE_OF_BITS[sw & STATE_BITS]  # UNKNOWN (0) is garbage
                if state and plausible(j, qn, q_float[j], dq[j], periods):
                    dq[j] = (qn - q_float[j]) * inv_period / periods
                    q_float[j] = qn
                    q[j] = qn
                    drive_state[j] = state
                    statusword[j] = sw
                    torque[j] = self._to_nm[j](d.torque)
                    missed[j] = 0
                    since[j] = 0
                    if not fresh[j]:  # kind and age are FRESH and 0 already after a fresh sample
                        fresh[j] = True
                        kind[j] = codes[j] = FRESH
                        age[j] = 0
                    j += 1
                    continue
                st.glitches += 1
                kind[j] = codes[j] = REJECTED
            else:
                st.missed_frames += 1
                kind[j] = codes[j] = LATE if d.late else MISSING
            fresh[j] = False
            if missed[j] < MISSED_MAX:
                missed[j] += 1
            since[j] = periods
            age[j] = periods
            j += 1
        st.bus_off = link.bus_off
        st.bus_down = link.bus_down
        if link.new_emcy:
            self._take_emcy()
        now = link.syncs_sent * self.period if self.sync_clock else time.monotonic()  # robot_time()
        d0, d1 = link.drives
        st.heartbeat_age[0] = now - d0.heartbeat_t
        st.heartbeat_age[1] = now - d1.heartbeat_t
        if self._wall_heartbeats:
            mono = time.monotonic()
            st.heartbeat_age[0] = min(st.heartbeat_age[0], mono - d0.heartbeat_mono)
            st.heartbeat_age[1] = min(st.heartbeat_age[1], mono - d1.heartbeat_mono)
        st.bus_bits = link.cycle_bits

    def _take_emcy(self) -> None:
        """The first EMCY since the last look that reports an error stays in state.emcy (the
        safety monitor trips on it); "no error" ones (an error reset) are only counted."""
        new_emcy = self.link.new_emcy
        for emcy in new_emcy:
            if emcy[1] != protocol.EMCY_NO_ERROR:
                self.state.emcy = emcy
                return
        new_emcy.clear()

    def write(self, tau0_nm: float, tau1_nm: float) -> None:
        """The torques (N·m) as whole drive units, out in the torque frames with the holding
        controlword; what was sent, back in N·m, is left in state.tau_sent."""
        to_units, to_nm = self._to_units, self._to_nm
        u0, u1 = to_units[0](tau0_nm), to_units[1](tau1_nm)
        st = self.state
        c0, c1 = to_nm[0](u0), to_nm[1](u1)
        st.sent_floats[0] = c0
        st.sent_floats[1] = c1
        sent = st.tau_sent
        sent[0] = c0
        sent[1] = c1
        link = self.link
        link.send_torques(self._holding, u0, u1)
        st.bus_bits = link.cycle_bits
