"""The SR-800's two servo amplifiers and the arm they move, as a frames-in/frames-out core.

`Emulator(config)` holds two CiA 402 drives (drivers/sr800sim/drive.py), the true plant
(drivers/sr800sim/plant.py), the fault injector and a model of the wire. It does no I/O: frames
come in through `receive(msg)`, frames go out through the deque `outbox` in wire order.
bus.py wraps it as a python-can bus, serve.py runs it on a real one.

Time. Emulated time advances exactly one loop.period_s per SYNC, so a lockstep run is
bit-for-bit reproducible. On SYNC k (t_k = k T0): the plant integrates [t_{k-1}, t_k]
with the torque active since SYNC k-1, each drive applies the last RPDO1 received before
this SYNC (that torque acts during [t_k, t_{k+1}]), latches its encoder and sends TPDO1.
Frames between SYNCs happen at t_{k-1} plus the time the wire needs.

Wire. One cursor holds the time the bus becomes free. A frame starts when it is ready and
the bus is free; among frames ready at once the lowest id wins (arbitration). Each takes
`frame_bits(dlc)` bit times (worst-case stuffing) and is stamped with its END, the moment a
receiver has it. SYNC k starts at t_k (later if the previous cycle's frames still occupy
the bus); replies are ready when it ends, plus faults.delay_us / jitter_us. The master's
frames are assumed sent as soon as the bus is free. Drive processing time is not modelled.
A delayed reply that ends after the master's receive window is stamped as if it found the
bus free: it would compete with the master's torque frames, whose timing the model does
not know, so it neither waits for them nor delays them or the next SYNC.

Delivery. Without delay or jitter every frame goes to `outbox` at once (its stamp falls in
the master's receive window). With them, frames wait in `held` until robot time reaches
their stamp, and time passes as the master listens (`release`, called by bus.py when the
outbox is empty): after SYNC k the master hears up to t_k + loop.recv_timeout_s (its
receive window); once it has sent its torques (RPDO1) it hears everything before t_{k+1},
which it then finds as late; between SYNCs with none running yet (start-up's NMT and SDO)
each wait of the master lets that much robot time pass. So a delay past the window shows up
as late frames, one past the period as stale or missing ones and, past the timeouts, as a
trip; a delay past the start-up's timeouts fails the start-up.

Steady SYNCs. With both drives operation enabled and nothing due (no state change, fault,
SDO, NMT or plant event), a SYNC is one compiled call (steady.py): the same arithmetic in the
same order, so the same frames; everything else, and every run with a fault that draws at
random, is the code below. HIL_EMULATOR=python keeps every SYNC on it.

Standalone processes call `supervise_wallclock(now_s)`: while SYNCs keep coming nothing
changes; once the master has sent none for `free_run_after_s` of wall time, the drives'
clock follows the wall clock (ticks without SYNC), so heartbeat supervision and the RPDO
watchdog notice a dead master and take the torque off. It also moves held frames to the
outbox once the wall clock (counted from the last SYNC) reaches them.
"""

from __future__ import annotations

import heapq
import math
import random
from collections import deque
from functools import partial
from operator import itemgetter

import can

from configs.schema import Config
from drivers import protocol
from drivers.bustiming import ERROR_FRAME_BITS, BusLoad, frame_time_s
from drivers.sr800sim.drive import Drive, DriveSettings
from drivers.sr800sim.faults import FaultInjector
from drivers.sr800sim.plant import SR800Plant
from drivers.sr800sim.power import NAMES
from drivers.sr800sim.steady import SteadyCycle, enabled

# Error frame as SocketCAN reports one: protocol violation (0x08) | bus error (0x80), stuff error.
ERROR_FRAME_ID = 0x088
ERROR_FRAME_DATA = bytes((0, 0, 0x04, 0, 0, 0, 0, 0))

_by_id = itemgetter(1)
_Message = can.Message
_new_message = can.Message.__new__


def _frame(stamp: float, cob: int, data: bytes | bytearray) -> can.Message:
    """A received classic data frame with an 11-bit id, stamped `stamp`: every field set as
    `can.Message(timestamp=stamp, arbitration_id=cob, is_extended_id=False, data=data)` sets
    it, without its call (the emulator makes two to four of these a SYNC; the keyword call
    costs twice as much). tests/test_emulator.py holds it to that form, field by field."""
    msg = _new_message(_Message)
    msg.timestamp = stamp
    msg.arbitration_id = cob
    msg.is_extended_id = msg.is_remote_frame = msg.is_error_frame = msg.is_fd = False
    msg.bitrate_switch = msg.error_state_indicator = False
    msg.is_rx = True
    msg.channel = None
    msg.data = data if isinstance(data, bytearray) else bytearray(data)
    msg.dlc = len(data)
    return msg

STAT_KEYS = ("rx", "rx_ignored", "rx_malformed", "syncs", "free_run_ticks", "tx", "emcy")


class Emulator:
    """Two emulated SR-800 drives on one wire, with the arm's true dynamics behind them."""

    def __init__(self, config: Config, plant: SR800Plant | None = None) -> None:
        self.period_s = config.loop.period_s
        self._period_us = round(self.period_s * 1e6)
        bitrate = float(config.bus.bitrate)
        self.bitrate = bitrate
        self._frame_s = tuple(frame_time_s(n, bitrate) for n in range(9))
        self._error_s = ERROR_FRAME_BITS / bitrate
        proto = config.protocol
        self.ids = ids = protocol.ProtocolIds.from_config(proto)
        self._sync_id = ids.sync_id
        self.plant = plant if plant is not None else SR800Plant.of(config)
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        settings = config.faults
        self.faults = FaultInjector(settings, self.stats)
        self._tx: list[tuple[int, int, bytes]] = []
        self._drives = tuple(
            Drive(DriveSettings.commissioned(proto, config.joints[i], i, self.period_s, config.emulator),
                  self._tx)
            for i in range(2))
        self._velocity_factor = tuple(
            d.settings.scaling.direction / d.settings.scaling.rad_per_count for d in self._drives
        )
        self._rad_to_counts = tuple(d.settings.scaling.rad_to_counts for d in self._drives)
        self._noise = config.plant.encoder_noise_counts
        self._noise_rng = random.Random(f"{settings.seed}:encoder")
        self.outbox: deque[can.Message] = deque()
        # Delayed frames not yet heard: a heap of (stamp, sequence, frame); see "Delivery".
        self.held: list[tuple[float, int, can.Message]] = []
        self._timed = self.faults.timing_faults
        # No fault that acts per cycle (a drive fault, a cable pull, error frames): the
        # cycle skips asking the injector (three calls a SYNC) and draws nothing either way.
        self._cycle_faults = (settings.drive_fault_at_s is not None or settings.silence_at_s is not None
                              or settings.error_frame_rate > 0)
        self._held_seq = 0
        self._window_s = config.loop.recv_timeout_s
        self._heard_until = 0.0       # robot time up to which the master has listened
        self._hear_limit = math.inf   # how far it listens in this cycle (no limit before SYNCs)
        self._held_wall: tuple[int, float] | None = None  # (syncs, wall time) at the last SYNC
        self.k = 0
        self.bus_load = 0.0  # share of the last complete cycle the wire was busy
        self._load = BusLoad(self.period_s, bitrate)
        self._bus_t = 0.0
        self._tpdo_ids = frozenset(ids.tpdo1(n) for n in ids.nodes)
        self._emcy_ids = frozenset(ids.emcy(n) for n in ids.nodes)
        self._routes = {ids.nmt_id: self._on_nmt}
        for d in self._drives:
            self._routes[ids.rpdo1(d.node)] = partial(self._on_rpdo, d)
            self._routes[ids.sdo_request(d.node)] = partial(self._on_sdo, d)
        self.free_run_after_s = max(proto.rpdo_loss_syncs * self.period_s, proto.consumer_heartbeat_ms * 1e-3)
        self._wall_syncs = 0
        self._wall_ref = 0.0
        self._wall_k = 0
        q, dq = self.plant.q.tolist(), self.plant.dq.tolist()
        for i, d in enumerate(self._drives):
            d.position, d.velocity = self._encoder(i, q[i], dq[i])
            d.boot(0)
        self._emit(0.0)
        # The steady SYNC compiled (steady.py), unless a fault draws at random per cycle or
        # per frame (the Python path keeps their streams) or HIL_EMULATOR=python.
        random_faults = (self.faults.frame_faults or self._timed or self._noise > 0.0
                         or settings.error_frame_rate > 0)
        self._steady = None if random_faults or not enabled() else SteadyCycle(
            self._drives, self.plant, self.period_s, self._frame_s, bitrate, self._velocity_factor)
        self._steady_rx = {} if self._steady is None else self._steady.rx_at   # (empty while not active)

    @property
    def drives(self) -> tuple[Drive, ...]:
        """The two drives, their state up to date (handed back by the compiled cycle)."""
        self._hand_back()
        return self._drives

    def _hand_back(self) -> None:
        """Before the Python path reads or changes a drive: the compiled cycle's state to it."""
        if self._steady is not None and self._steady.active:
            self._steady.leave()

    @property
    def time_s(self) -> float:
        """Emulated robot time: k periods after power-on."""
        return self.k * self.period_s

    # --- frames in -----------------------------------------------------------------------

    def receive(self, msg: can.Message) -> None:
        """One frame the master (or anyone else) put on the bus."""
        stats = self.stats
        stats["rx"] += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
            stats["rx_ignored"] += 1
            return
        cob, data = msg.arbitration_id, msg.data
        rx = self._steady_rx.get(cob)   # while the compiled cycle runs, a mapped RPDO1 of its
        if rx is not None and rx[0] == len(data):   # size: its bytes to the cycle's arrays
            _, buffer, start, end, new, frame_s, bits = rx
            now = self.k * self.period_s      # the wire as below, with this size's figures
            self._bus_t = (self._bus_t if self._bus_t > now else now) + frame_s
            self._load.bits += bits
            buffer[start:end] = data
            buffer[new] = 1
            return
        if cob == self._sync_id:
            self._on_sync(data)
            return
        n = len(data)
        if n > 8:  # no classic frame carries more: nothing on the wire could be this
            stats["rx_malformed"] += 1
            return
        now = self.k * self.period_s
        self._bus_t = (self._bus_t if self._bus_t > now else now) + self._frame_s[n]
        self._load.add(n)
        handler = self._routes.get(cob)
        if handler is not None:
            handler(data)
            return
        node = cob - self.ids.heartbeat_base
        if 0 < node < 128 and node not in self.ids.nodes and len(data) == 1:
            now_us = self.k * self._period_us
            for d in self._drives:
                if not self.faults.silenced(d.node, now_us):
                    d.on_heartbeat(node, now_us)
            if self._steady is not None and self._steady.active:
                self._steady.heard_master()
            return
        stats["rx_ignored"] += 1

    def _on_sync(self, data: bytes) -> None:
        if protocol.decode_sync(data) is False:
            self.stats["rx_malformed"] += 1
            return
        steady = self._steady   # the SYNC as one compiled call if both drives are steady
        if steady is not None and (steady.active or steady.enter(self.faults.next_cycle_fault_us())):
            k = self.k + 1
            sent, bits, bus_t, bus_load, plant_t, stamps, ids, ends = steady.sync(
                k, len(data), self._bus_t, self.plant.t, self._load.bits)
            if sent >= 0:
                stats = self.stats
                stats["syncs"] += 1
                stats["tx"] += sent
                self.k, self._bus_t, self._load.bits, self.bus_load = k, bus_t, bits, bus_load
                self.plant.t = plant_t
                append, buffer, starts = self.outbox.append, steady.buffer, steady.starts
                for j in range(sent):
                    append(_frame(stamps[j], ids[j], buffer[starts[j]:ends[j]]))
                return
            steady.leave()   # not steady: this SYNC on the Python path
        self.stats["syncs"] += 1
        self.bus_load = self._load.end_cycle()
        self.k += 1
        t = self.k * self.period_s
        self._bus_t = (t if t > self._bus_t else self._bus_t) + self._frame_s[len(data)]
        self._load.add(len(data))
        if self._timed:  # the master listens from its SYNC for its receive window
            self._heard_until, self._hear_limit = t, t + self._window_s
        self._cycle(True)

    def _on_nmt(self, data: bytes) -> None:
        nmt = protocol.decode_nmt(data)
        if nmt is None:
            self.stats["rx_malformed"] += 1
            return
        self._hand_back()
        command, target = nmt
        now_us = self.k * self._period_us
        for d in self._drives:
            if target in (0, d.node) and self._hears(d, now_us):
                d.on_nmt(command, now_us)
        self._emit(self._bus_t)

    def _on_rpdo(self, drive: Drive, data: bytes) -> None:
        if self._timed and self.stats["syncs"]:  # the master's window is over: until the next
            before_sync = (self.k + 1) * self.period_s - 1e-9     # SYNC it hears what is late
            if self._heard_until < before_sync:
                self._heard_until = self._hear_limit = before_sync
        heard = not self._cycle_faults or self._hears(drive, self.k * self._period_us)  # (no cable pull)
        if heard and not drive.on_rpdo(data):
            self.stats["rx_malformed"] += 1

    def _on_sdo(self, drive: Drive, data: bytes) -> None:
        if not self._hears(drive, self.k * self._period_us):
            return
        self._hand_back()
        if not drive.on_sdo(data):
            self.stats["rx_malformed"] += 1
        self._emit(self._bus_t)

    def _hears(self, drive: Drive, now_us: int) -> bool:
        if self.faults.silenced(drive.node, now_us):
            self.stats["silenced_rx"] += 1
            return False
        return True

    # --- the drive cycle -----------------------------------------------------------------

    def _cycle(self, sync: bool) -> None:
        """Advance one period: plant, faults due, each drive's cycle, then its frames."""
        self._hand_back()
        now_us = self.k * self._period_us
        d0, d1 = self._drives
        plant = self.plant
        plant.step((d0.torque_nm, d1.torque_nm), self.period_s)
        q0, q1, dq0, dq1 = plant.x.tolist()
        heard0 = heard1 = sync
        faults = self.faults
        if self._cycle_faults:
            if faults.drive_fault_due(now_us):
                for d in self._drives:
                    if faults.hits(d.node):
                        self.stats["drive_faults"] += 1
                        d.inject_fault(protocol.EMCY_MOTOR)
            heard0 = sync and not faults.silenced(d0.node, now_us)
            heard1 = sync and not faults.silenced(d1.node, now_us)
        counts, velocity = self._encoder(0, q0, dq0)
        d0.on_sync(now_us, counts, velocity, heard0)
        counts, velocity = self._encoder(1, q1, dq1)
        d1.on_sync(now_us, counts, velocity, heard1)
        if self._cycle_faults and sync and faults.error_frame():
            self._bus_t += self._error_s
            self._load.add_bits(ERROR_FRAME_BITS)
            self.outbox.append(can.Message(timestamp=self._bus_t, arbitration_id=ERROR_FRAME_ID,
                                           data=ERROR_FRAME_DATA, is_error_frame=True,
                                           is_extended_id=False, check=False))
        self._emit(self._bus_t)

    def _encoder(self, i: int, q: float, dq: float) -> tuple[int, int]:
        """(position counts, velocity counts/s) the drive's encoder reads."""
        counts = self._rad_to_counts[i](q)
        if self._noise > 0.0:
            counts += round(self._noise_rng.gauss(0.0, self._noise))
        return counts, round(dq * self._velocity_factor[i])

    # --- frames out ----------------------------------------------------------------------

    def _emit(self, ready: float) -> None:
        """Put the drives' pending frames on the wire, through the faults, by arbitration."""
        tx = self._tx
        if not tx:
            return
        faults, stats = self.faults, self.stats
        now_us = self.k * self._period_us
        if not (faults.frame_faults or faults.timing_faults
                or (self._cycle_faults and faults.silence_due(now_us))):
            self._send_all(ready)  # the common case: all ready at once, lowest id first
            return
        items = []
        for node, cob, data in tx:
            if faults.silenced(node, now_us):
                stats["silenced_tx"] += 1
                continue
            if faults.frame_faults and cob in self._tpdo_ids:
                frame = faults.tpdo(node, cob, data)
                if frame is None:
                    continue
                cob, data = frame
            if cob in self._emcy_ids:
                stats["emcy"] += 1
            items.append((ready + faults.delay_s(node) if faults.timing_faults else ready, cob, data))
        tx.clear()
        if len(items) > 1:
            items.sort()
        frame_s, load, timed = self._frame_s, self._load, self._timed
        window_end = self._hear_limit
        bus_t = self._bus_t
        while items:
            free = bus_t if bus_t > items[0][0] else items[0][0]
            j = 0
            for idx in range(1, len(items)):
                if items[idx][0] > free:
                    break
                if items[idx][1] < items[j][1]:
                    j = idx
            ready_at, cob, data = items.pop(j)
            end = free + frame_s[len(data)]
            if timed and end > window_end:  # after the window: as if the bus were free (see Wire)
                end = ready_at + frame_s[len(data)]
            else:
                bus_t = end
            load.add(len(data))
            self._deliver(_frame(end, cob, data))
            stats["tx"] += 1
        self._bus_t = bus_t

    def _deliver(self, msg: can.Message) -> None:
        """To the outbox, or, with delay or jitter, held until the master can have heard it."""
        if not self._timed:
            self.outbox.append(msg)
            return
        self._held_seq += 1
        heapq.heappush(self.held, (msg.timestamp, self._held_seq, msg))

    def release(self, timeout_s: float | None) -> bool:
        """The master listens `timeout_s` more (None: until something comes): the next held
        frame it hears by then goes to the outbox (True); else that robot time passes (False).
        bus.py calls it when the outbox is empty; a no-op without delay or jitter."""
        held = self.held
        if not held:
            return False
        limit = self._hear_limit
        until = limit if timeout_s is None else min(self._heard_until + timeout_s, limit)
        stamp = held[0][0]
        if stamp <= until:
            self.outbox.append(heapq.heappop(held)[2])
            if stamp > self._heard_until:
                self._heard_until = stamp
            return True
        if until > self._heard_until:
            self._heard_until = until
        return False

    def _send_all(self, ready: float) -> None:
        tx = self._tx
        if len(tx) > 1:
            tx.sort(key=_by_id)
        frame_s, outbox, load, emcy_ids = self._frame_s, self.outbox, self._load, self._emcy_ids
        bus_t = self._bus_t if self._bus_t > ready else ready
        for _, cob, data in tx:
            n = len(data)
            bus_t += frame_s[n]
            load.add(n)
            outbox.append(_frame(bus_t, cob, data))
            if cob in emcy_ids:
                self.stats["emcy"] += 1
        self.stats["tx"] += len(tx)
        tx.clear()
        self._bus_t = bus_t

    # --- standalone supervision ----------------------------------------------------------

    def supervise_wallclock(self, now_s: float) -> None:
        """Let the drives' clock follow the wall clock once SYNCs have stopped (dead master).

        Starts with the first SYNC; call it often (every poll of the receive loop). Held
        frames go to the outbox once the wall clock since the last SYNC reaches them.
        """
        syncs = self.stats["syncs"]
        if self.held:
            self._release_by_wall(syncs, now_s)
        if syncs == 0:
            return
        if syncs != self._wall_syncs:
            self._wall_syncs, self._wall_ref, self._wall_k = syncs, now_s, self.k
            return
        elapsed = now_s - self._wall_ref
        if elapsed < self.free_run_after_s:
            return
        for _ in range(int(elapsed / self.period_s) - (self.k - self._wall_k)):
            self.k += 1
            self.stats["free_run_ticks"] += 1
            self._cycle(False)

    def _release_by_wall(self, syncs: int, now_s: float) -> None:
        """Standalone: robot time is the last SYNC's plus the wall time since it was seen."""
        if self._held_wall is None or self._held_wall[0] != syncs:
            self._held_wall = (syncs, now_s)
        now = self.k * self.period_s + (now_s - self._held_wall[1])
        held = self.held
        while held and held[0][0] <= now:
            self.outbox.append(heapq.heappop(held)[2])

    def report(self) -> dict:
        """Counters and each drive's final state, JSON-ready."""
        self._hand_back()
        return {
            **self.stats,
            "time_s": self.time_s,
            "drives": [
                {"node": d.node, "nmt": d.nmt.state, "state": NAMES[d.state],
                 "statusword": d.statusword, "position": d.position, "torque_actual": d.torque_actual,
                 "error_code": d.emcy.error_code}
                for d in self._drives
            ],
        }
