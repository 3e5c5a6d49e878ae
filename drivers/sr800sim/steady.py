"""The emulator's steady cycle compiled: one SYNC of two operation-enabled drives in one call.

In a lockstep run nearly every SYNC does the same thing: the plant's substeps, each drive
latching its encoder, applying the RPDO1 it got, packing TPDO1, now and then a heartbeat, and
the frames stamped on the wire model. Interpreted, that is most of the emulator's time; here
it is `_steady_sync`, one compiled call over preallocated arrays. Everything else stays where
it is readable (drive.py, emulator.py): bring-up, NMT, SDO, every fault, a controlword that
changes the state, a missed RPDO reaching the loss count, a lost master heartbeat, a payload
change or gripper event due. The kernel checks all of those first and, if any applies, changes
nothing and answers -1: the Python path then runs that cycle from the same state.

Who owns what. While the steady cycle runs (`active`), the drives' cyclic values (the ones in
`_DRIVE_STATE`, and the torque in N·m) live in the arrays and nowhere else: the drive is a
`HeldDrive` then (its class switched, so whoever holds it keeps the same object), whose
cyclic values read from the arrays when someone reads them and hand the drive back when
someone writes one. `leave()` writes them all back and makes it a `Drive` again before
anything of the Python path reads or changes a drive (NMT, SDO, its own cycle, `report()`,
`Emulator.drives`). RPDO1 reception is the arrays' too: the emulator copies a mapped RPDO1's
bytes into `buffer` where they arrive (`rx_at`: by COB-ID, where its bytes go) and the kernel
decodes them at the SYNC; one that came and was not yet applied when the cycle is handed
back goes to its drive as if it had just arrived (`Drive.on_rpdo`). Everything else stays
the Python objects' own (the plant's state and time are read per SYNC); heartbeat reception
is unchanged, and when the master's heartbeat was last heard is copied to the arrays on
entry and at each one heard (`heard_master`).

`HIL_EMULATOR=python` switches the compiled cycle off: the same run on the Python path alone,
frame for frame the same (tests/test_steady_cycle.py compares the two), the debugging tool
when a steady-state question needs print statements.
"""

from __future__ import annotations

import math
import os
import struct
from functools import partial

import numpy as np

from configs.pdo import split_entry
from drivers.bustiming import FRAME_BITS
from drivers.sr800sim.drive import Drive
from drivers.sr800sim.objects import TX_ATTRS
from drivers.sr800sim.plant import SR800Plant, _substeps
from drivers.sr800sim.power import (
    CW_HALT,
    MODE_CST,
    OPERATION_ENABLED,
    STATUSWORD,
    SW_FOLLOWING,
    SW_INTERNAL_LIMIT,
)
from numeric.jit import kernel

ENV = "HIL_EMULATOR"

# What a TPDO entry carries (its source code in the layout): TX_ATTRS' names.
_SOURCES = ("emcy.error_code", "statusword", "mode", "position", "velocity", "torque_actual")
_ERROR_CODE, _STATUS, _MODE, _POSITION, _VELOCITY, _TORQUE_ACTUAL = range(6)

# One buffer, the kernel's only array besides the plant's state (each array costs the call an
# unboxing): the int array, the float array, then the bytes, 8-byte aligned; the kernel views
# them in it. The int array: globals, one block per drive, then the kernel's scratch.
_PERIOD_US, _UNTIL_US, _SUBSTEPS, _DIST_ROWS, _BYTES_AT = range(5)
_FRAME_BITS = 5                       # FRAME_BITS[0..8]
_GLOBALS = _FRAME_BITS + 9
# per drive: the state it owns while active (written back by leave), then constants
_DRIVE_STATE = ("now_us", "position", "velocity", "target_torque", "torque_actual", "limit_active",
                "_missed_syncs", "_syncs_to_tpdo", "heartbeat._next_us")
(_NOW, _POS, _VEL, _TARGET, _TQ_ACT, _LIMIT, _MISSED, _TO_TPDO, _HB_NEXT,
 _CW, _MAX_TQ, _DMODE, _TPDO_TYPE, _LOSS, _PRODUCER_MS, _CONSUMER_MS, _TPDO_COB, _HB_COB, _NMT_STATE,
 _ERROR, _ZERO, _DIRECTION, _TPDO_N, _CW_AT, _TQ_AT, _MASTER) = range(26)
_LAYOUT = 26                          # 8 × (source, bytes)
_BLOCK = _LAYOUT + 16
_OUT = _GLOBALS + 2 * _BLOCK          # scratch: the frames' (id, length), 4 ×
_RPDO = _OUT + 8                      # (controlword, target torque) received, 2 × (-1: none)
_COUNTS = _RPDO + 4                   # the encoders' position and velocity, 2 ×
_SI_LEN = _COUNTS + 4
# The float array: globals, a copy of the plant's constants (its payload changes only on the
# Python path), per drive, then the plant's disturbance rows.
_PERIOD_S, _BITRATE, _EVENT_AT = range(3)
_STAMPS = 3                           # scratch: the frames' end stamps, 4 ×
_FRAME_S = 7                          # frame_time_s(0..8)
_PLANT_C = _FRAME_S + 9               # SR800Plant._c
_FGLOBALS = _PLANT_C + 12
_TORQUE_NM, _NM_PER_UNIT, _RAD_PER_COUNT, _VEL_FACTOR = range(4)
_FBLOCK = 4
_DIST = _FGLOBALS + 2 * _FBLOCK       # SR800Plant._dist, row after row
_NO_LIMIT = np.iinfo(np.int64).max
# The bytes: the data of <= 4 frames out a SYNC (two TPDO1, two heartbeats), 8 bytes each;
# then each drive's RPDO1 as received, 8 bytes each; then one byte a drive, set when an RPDO1
# came since the last SYNC.
_RX = 32
_RX_NEW = _RX + 16
_BYTES = _RX_NEW + 2
_U16, _I16 = struct.Struct("<H"), struct.Struct("<h")   # RPDO1's controlword, target torque


def enabled() -> bool:
    """Whether the compiled cycle may run (HIL_EMULATOR=python: never)."""
    return os.environ.get(ENV) != "python"


class SteadyCycle:
    """The arrays of the compiled cycle, the hand-over to and from the drives, and its call."""

    def __init__(self, drives: tuple[Drive, Drive], plant: SR800Plant, period_s: float,
                 frame_s: tuple[float, ...], bitrate: float, velocity_factor: tuple[float, float]) -> None:
        self.drives = drives
        self.plant = plant
        self.active = False
        sf_len = _DIST + plant._dist.size
        # a bytearray: its slices become the frames' data without another copy
        self.bytes_at = 8 * (_SI_LEN + sf_len)    # where the bytes start
        self.starts = tuple(self.bytes_at + 8 * j for j in range(4))   # the frames' data
        self.buffer = bytearray(self.bytes_at + _BYTES)
        self.whole = np.frombuffer(self.buffer, dtype=np.uint8)
        self.si = si = np.frombuffer(self.buffer, dtype=np.int64, count=_SI_LEN)
        self.sf = sf = np.frombuffer(self.buffer, dtype=np.float64, count=sf_len, offset=8 * _SI_LEN)
        # while active: RPDO1 COB-ID -> (its size, buffer, first byte, end, its flag, its frame
        # time and bits), for Emulator.receive
        self.rx_at: dict[int, tuple[int, bytearray, int, int, int, float, int]] = {}
        self.frame_s = frame_s
        si[_PERIOD_US], si[_BYTES_AT] = round(period_s * 1e6), self.bytes_at
        # sync(k, sync_len, bus_t, plant time, bus-load bits): SYNC k in the arrays (the
        # kernel bound to them, no Python call between): frames sent (-1 if this cycle is not
        # steady: then nothing has changed), the bus-load bits, the wire's cursor, the last
        # cycle's bus load, the plant's time, the frames' end stamps, ids and where their data
        # ends in `buffer` (it starts at `starts`)
        self.sync = partial(_steady_sync, self.whole, plant.x)
        si[_SUBSTEPS], si[_DIST_ROWS] = plant.substeps, plant._dist.shape[0]
        si[_FRAME_BITS:_FRAME_BITS + 9] = FRAME_BITS
        sf[_PERIOD_S], sf[_BITRATE] = period_s, bitrate
        sf[_FRAME_S:_FRAME_S + 9] = frame_s
        sf[_DIST:] = plant._dist.ravel()
        for i, d in enumerate(drives):
            sc = d.settings.scaling
            b, fb = _GLOBALS + i * _BLOCK, _FGLOBALS + i * _FBLOCK
            si[b + _ZERO], si[b + _DIRECTION] = sc.zero_offset_counts, sc.direction
            sf[fb + _NM_PER_UNIT] = d._nm_per_unit
            sf[fb + _RAD_PER_COUNT], sf[fb + _VEL_FACTOR] = sc.rad_per_count, velocity_factor[i]

    def enter(self, until_us: int | None) -> bool:
        """Take the drives' state into the arrays if both are steady; `until_us`: when the
        next per-cycle fault acts (None: never)."""
        if not all(_steady(d) for d in self.drives):
            return False
        si, sf = self.si, self.sf
        si[_UNTIL_US] = _NO_LIMIT if until_us is None else until_us
        sf[_EVENT_AT] = self.plant.next_event_s()
        sf[_PLANT_C:_PLANT_C + 12] = self.plant._c
        for i, d in enumerate(self.drives):
            b, fb = _GLOBALS + i * _BLOCK, _FGLOBALS + i * _FBLOCK
            hb = d.heartbeat
            si[b:b + len(_DRIVE_STATE)] = (d.now_us, d.position, d.velocity, d.target_torque, d.torque_actual,
                                           d.limit_active, d._missed_syncs, d._syncs_to_tpdo, hb._next_us)
            si[b + _CW:b + _ZERO] = (d.controlword, d.max_torque, d.mode, d.tpdo.type,
                                       d.settings.rpdo_loss_syncs, hb.producer_ms, hb.consumer & 0xFFFF,
                                       d._tpdo_id, hb.cob_id, d.nmt.state, d.emcy.error_code)
            layout = _tpdo_layout(d)
            si[b + _TPDO_N] = len(layout)
            si[b + _LAYOUT:b + _LAYOUT + 2 * len(layout)] = [v for entry in layout for v in entry]
            cw_at, tq_at = si[b + _CW_AT], si[b + _TQ_AT] = _rpdo_offsets(d)
            sf[fb + _TORQUE_NM] = d.torque_nm
            start, new = self.bytes_at + _RX + 8 * i, self.bytes_at + _RX_NEW + i
            size = d._rpdo_struct.size
            self.rx_at[d.rpdo.wired_id] = (size, self.buffer, start, start + size, new, self.frame_s[size],
                                           FRAME_BITS[size])
            if d._rpdo is not None:   # received on the Python path: where the kernel reads it
                _U16.pack_into(self.buffer, start + cw_at, d._rpdo[0])
                _I16.pack_into(self.buffer, start + tq_at, d._rpdo[1])
                self.buffer[new] = 1
                d._rpdo = None
            d._held_by, d.__class__ = (self, i), HeldDrive
        self.heard_master()
        self.active = True
        return True

    def heard_master(self) -> None:
        """When each drive last heard the master's heartbeat (-1: not yet), for the kernel."""
        for i, d in enumerate(self.drives):
            last = d.heartbeat._master_us
            self.si[_GLOBALS + i * _BLOCK + _MASTER] = -1 if last is None else last

    def leave(self) -> None:
        """Hand the drives' cyclic state back to the Python objects (and an RPDO1 received
        since the last SYNC to its drive)."""
        self.active = False
        self.rx_at.clear()
        buffer = self.buffer
        for i, d in enumerate(self.drives):
            b = _GLOBALS + i * _BLOCK
            d.__class__ = Drive
            del d._held_by
            (d.now_us, d.position, d.velocity, d.target_torque, d.torque_actual, limit, d._missed_syncs,
             d._syncs_to_tpdo, d.heartbeat._next_us) = self.si[b:b + len(_DRIVE_STATE)].tolist()
            d.limit_active = bool(limit)
            d.torque_nm = float(self.sf[_FGLOBALS + i * _FBLOCK + _TORQUE_NM])
            if buffer[self.bytes_at + _RX_NEW + i]:
                buffer[self.bytes_at + _RX_NEW + i] = 0
                start = self.bytes_at + _RX + 8 * i
                d.on_rpdo(bytes(buffer[start:start + d._rpdo_struct.size]))

    def value(self, i: int, name: str) -> int | float | bool:
        """Drive i's cyclic value `name` as the arrays hold it (HeldDrive reads it here)."""
        if name == "torque_nm":
            return float(self.sf[_FGLOBALS + i * _FBLOCK + _TORQUE_NM])
        held = int(self.si[_GLOBALS + i * _BLOCK + _DRIVE_STATE.index(name)])
        return bool(held) if name == "limit_active" else held

class _Held:
    """One cyclic value of a HeldDrive: read from the arrays; written: the drive is handed
    back first (then it is a plain attribute again)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, drive: HeldDrive | None, owner: type | None = None) -> object:
        if drive is None:
            return self
        steady, i = drive._held_by
        return steady.value(i, self.name)

    def __set__(self, drive: HeldDrive, value: object) -> None:
        drive._held_by[0].leave()
        setattr(drive, self.name, value)


class HeldDrive(Drive):
    """A drive whose cyclic values the compiled cycle holds (SteadyCycle.enter to leave)."""

    now_us = _Held()
    position = _Held()
    velocity = _Held()
    target_torque = _Held()
    torque_actual = _Held()
    limit_active = _Held()
    torque_nm = _Held()


def _steady(d: Drive) -> bool:
    """Operational, operation enabled, both PDOs mapped with controlword and target torque in
    RPDO1: the drive states the compiled cycle keeps (it hands any other back)."""
    return (d.nmt.operational and d.state == OPERATION_ENABLED and d._tpdo_pack is not None
            and d._rpdo_struct is not None and None not in d._rpdo_where)


def _tpdo_layout(d: Drive) -> list[tuple[int, int]]:
    """TPDO1's entries as (source, bytes). Every value fits its type in a steady cycle (the
    kernel checks the one that could not, the velocity), so packing needs no range."""
    indices = [split_entry(entry)[0] for entry in d.tpdo.entries[1:d.tpdo.count + 1]]
    return [(_SOURCES.index(TX_ATTRS[i]), d.tpdo.types[i].size) for i in indices]


def _rpdo_offsets(d: Drive) -> tuple[int, int]:
    """Where RPDO1's controlword and target torque start in its frame (the first of each if
    mapped twice, as `Drive.on_rpdo` takes them): both are 16 bits (objects.py)."""
    sizes = [d.rpdo.types[split_entry(entry)[0]].size for entry in d.rpdo.entries[1:d.rpdo.count + 1]]
    cw, tq = d._rpdo_where
    return sum(sizes[:cw]), sum(sizes[:tq])


@kernel("Tuple((i8, i8, f8, f8, f8, UniTuple(f8, 4), UniTuple(i8, 4), UniTuple(i8, 4)))"
        "(u1[::1], f8[::1], i8, i8, f8, f8, i8)")
def _steady_sync(buffer: np.ndarray, x: np.ndarray, k: int, sync_len: int, bus_t: float, t0: float,
                 bits: int) -> tuple:
    """Emulator._on_sync, _cycle, Drive.on_rpdo's decoding, Drive.on_sync and _send_all for a
    steady SYNC k. -1 and nothing changed if it is not."""
    si = buffer[:8 * _SI_LEN].view(np.int64)
    sf = buffer[8 * _SI_LEN:si[_BYTES_AT]].view(np.float64)
    data = buffer[si[_BYTES_AT]:]
    stamps, out = sf[_STAMPS:_STAMPS + 4], si[_OUT:_OUT + 8]
    none = (-1, bits, bus_t, 0.0, t0, (0.0, 0.0, 0.0, 0.0), (0, 0, 0, 0), (0, 0, 0, 0))
    period_s = sf[_PERIOD_S]
    now_us = k * si[_PERIOD_US]
    n = si[_SUBSTEPS]
    h = period_s / n
    if now_us >= si[_UNTIL_US] or sf[_EVENT_AT] <= t0 + (n - 1) * h:
        return none
    rpdo = si[_RPDO:_RPDO + 4]
    rpdo[:] = -1
    for i in range(2):
        b = _GLOBALS + i * _BLOCK
        if data[_RX_NEW + i]:                  # little-endian: controlword u16, target torque i16
            at = _RX + 8 * i
            cw_at, tq_at = at + si[b + _CW_AT], at + si[b + _TQ_AT]
            rpdo[2 * i] = np.int64(data[cw_at]) | np.int64(data[cw_at + 1]) << 8
            tq = np.int64(data[tq_at]) | np.int64(data[tq_at + 1]) << 8
            rpdo[2 * i + 1] = tq - 0x10000 if tq & 0x8000 else tq
        cw, master = rpdo[2 * i], si[b + _MASTER]
        if cw < 0 and si[b + _MISSED] + 1 >= si[b + _LOSS]:
            return none           # RPDO1 loss: EMCY and the 0x6007 reaction
        if cw >= 0 and cw != si[b + _CW]:
            return none           # a controlword that may change the state
        if master >= 0 and now_us - master > si[b + _CONSUMER_MS] * 1000:
            return none           # the master's heartbeat lost
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    dist = sf[_DIST:_DIST + 6 * si[_DIST_ROWS]].reshape(si[_DIST_ROWS], 6)
    tau1, tau2 = sf[_FGLOBALS + _TORQUE_NM], sf[_FGLOBALS + _FBLOCK + _TORQUE_NM]
    _substeps(x, sf[_PLANT_C:_PLANT_C + 12], dist, tau1, tau2, t0, h, 0, n)
    counts, speed = si[_COUNTS:_COUNTS + 2], si[_COUNTS + 2:_COUNTS + 4]
    for i in range(2):
        b, fb = _GLOBALS + i * _BLOCK, _FGLOBALS + i * _FBLOCK
        raw = si[b + _DIRECTION] * x[i] / sf[fb + _RAD_PER_COUNT] + 1e-6
        v = x[2 + i] * sf[fb + _VEL_FACTOR]
        if not (-4e18 < raw < 4e18 and -0x80000000 <= v <= 0x7FFFFFFF):
            x[0], x[1], x[2], x[3] = x0, x1, x2, x3   # (the Python path raises on such a velocity)
            return none
        p = math.floor(raw) + si[b + _ZERO]
        counts[i] = p if -0x80000000 <= p <= 0x7FFFFFFF else (0x7FFFFFFF if p > 0 else -0x80000000)
        speed[i] = round(v)
    # the SYNC on the wire (Emulator._on_sync)
    load = bits / (period_s * sf[_BITRATE])
    t = k * period_s
    bus_t = (t if t > bus_t else bus_t) + sf[_FRAME_S + sync_len]
    bits = si[_FRAME_BITS + sync_len]
    frames = 0
    for i in range(2):       # Drive.on_sync of each, in node order
        b, fb = _GLOBALS + i * _BLOCK, _FGLOBALS + i * _FBLOCK
        cw, tq = rpdo[2 * i], rpdo[2 * i + 1]
        data[_RX_NEW + i] = 0
        si[b + _NOW], si[b + _POS], si[b + _VEL] = now_us, counts[i], speed[i]
        if cw >= 0:
            si[b + _MISSED] = 0
            si[b + _TARGET] = tq
        else:
            si[b + _MISSED] += 1
        units = 0
        limited = False
        if si[b + _DMODE] == MODE_CST and not si[b + _CW] & CW_HALT:      # Drive._update_torque
            limit, units = si[b + _MAX_TQ], si[b + _TARGET]
            limited = not -limit <= units <= limit
            if limited:
                units = limit if units > 0 else -limit
        si[b + _LIMIT], si[b + _TQ_ACT] = limited, units
        sf[fb + _TORQUE_NM] = units * sf[fb + _NM_PER_UNIT]
        si[b + _TO_TPDO] -= 1
        if si[b + _TO_TPDO] == 0:
            si[b + _TO_TPDO] = si[b + _TPDO_TYPE]
            status = STATUSWORD[OPERATION_ENABLED]
            if si[b + _DMODE] == MODE_CST:
                status |= SW_FOLLOWING
            if limited:
                status |= SW_INTERNAL_LIMIT
            at = 8 * frames
            for e in range(si[b + _TPDO_N]):     # little-endian, two's complement (struct "<")
                src, size = si[b + _LAYOUT + 2 * e], si[b + _LAYOUT + 2 * e + 1]
                value = (si[b + _ERROR] if src == _ERROR_CODE else status if src == _STATUS
                         else si[b + _DMODE] if src == _MODE else counts[i] if src == _POSITION
                         else speed[i] if src == _VELOCITY else units)
                for byte in range(size):
                    data[at] = (value >> (8 * byte)) & 0xFF
                    at += 1
            out[2 * frames], out[2 * frames + 1] = si[b + _TPDO_COB], at - 8 * frames
            frames += 1
        if si[b + _PRODUCER_MS] and now_us >= si[b + _HB_NEXT]:
            out[2 * frames], out[2 * frames + 1] = si[b + _HB_COB], 1
            data[8 * frames] = si[b + _NMT_STATE]
            si[b + _HB_NEXT] = now_us + si[b + _PRODUCER_MS] * 1000
            frames += 1
    for j in range(1, frames):    # lowest id first, stable (Emulator._send_all's sort)
        m = j
        while m > 0 and out[2 * (m - 1)] > out[2 * m]:
            for f in range(2):
                out[2 * m + f], out[2 * (m - 1) + f] = out[2 * (m - 1) + f], out[2 * m + f]
            for f in range(8):
                data[8 * m + f], data[8 * (m - 1) + f] = data[8 * (m - 1) + f], data[8 * m + f]
            m -= 1
    for j in range(frames):
        size = out[2 * j + 1]
        bus_t += sf[_FRAME_S + size]
        bits += si[_FRAME_BITS + size]
        stamps[j] = bus_t
        out[2 * j + 1] = si[_BYTES_AT] + 8 * j + size     # where its data ends in the buffer
    return (frames, bits, bus_t, load, t0 + n * h, (stamps[0], stamps[1], stamps[2], stamps[3]),
            (out[0], out[2], out[4], out[6]), (out[1], out[3], out[5], out[7]))
