"""Is the bus free? Before it sends anything, the bridge listens for another master.

A second master that reset the drives (NMT reset communication, the bring-up's first frame)
would end the run that owns them on their EMCY. So `hil run` and `hil doctor` first listen
for `listen_window_s` and count what only a master, or drives under a master, put on the
wire: a SYNC (protocol.sync_id), an NMT command, a heartbeat of a node that is none of the
drives (CANopen heartbeats do not say who is a master: any other node counts), an RPDO1 or
SDO request to one of the drives, and a drive whose heartbeat says NMT operational (driven
by someone; or left so by a master that died). `tally` is the pure part; `listen` reads a
real bus for the window on the monotonic clock.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

import can

from drivers.bus import BusOpenError, drop_queued_frames
from drivers.canopen_master import describe_error
from drivers.protocol import HB_OPERATIONAL, ProtocolIds

LISTEN_SYNC_PERIODS = 10         # SYNCs at the configured rate the window holds at least
LISTEN_HEARTBEAT_PERIODS = 1.5   # producer heartbeat periods it holds at least


class BusOwned(RuntimeError):
    """Another master owns the bus; the message is the one line that says what was seen."""


def listen_window_s(period_s: float, producer_heartbeat_ms: int) -> float:
    """How long to listen: 10 SYNC periods (loop.period_s) and 1.5 heartbeat periods
    (protocol.producer_heartbeat_ms), whichever is longer: 0.15 s with the defaults."""
    return max(LISTEN_SYNC_PERIODS * period_s, LISTEN_HEARTBEAT_PERIODS * producer_heartbeat_ms * 1e-3)


def listen_filters(ids: ProtocolIds) -> list[dict]:
    """python-can filters for what `tally` counts: NMT, SYNC, every heartbeat, and the
    drives' RPDO1 and SDO requests."""
    exact = [ids.nmt_id, ids.sync_id] + [f(n) for n in ids.nodes for f in (ids.rpdo1, ids.sdo_request)]
    return ([{"can_id": cob, "can_mask": 0x7FF, "extended": False} for cob in exact]
            + [{"can_id": ids.heartbeat_base, "can_mask": 0x780, "extended": False}])


def tally(frames: Iterable[can.Message], ids: ProtocolIds) -> dict[str, int]:
    """What of another master these frames show, each with its count, in the order first seen."""
    seen: dict[str, int] = {}
    drives = set(ids.nodes)
    named = {ids.sync_id: f"SYNC 0x{ids.sync_id:03X}", ids.nmt_id: f"NMT 0x{ids.nmt_id:03X}"}
    for n in ids.nodes:
        named[ids.rpdo1(n)] = f"RPDO1 0x{ids.rpdo1(n):03X} to node {n}"
        named[ids.sdo_request(n)] = f"SDO request 0x{ids.sdo_request(n):03X} to node {n}"
    for msg in frames:
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            continue
        cob = msg.arbitration_id
        what = named.get(cob)
        node = cob - ids.heartbeat_base
        if what is None and 0 < node < 128:
            if node not in drives:
                what = f"heartbeat 0x{cob:03X} of node {node}, not a drive"
            elif bytes(msg.data[:1]) == bytes((HB_OPERATIONAL,)):
                what = f"node {node} operational (heartbeat 0x{cob:03X})"
        if what is not None:
            seen[what] = seen.get(what, 0) + 1
    return seen


def verdict(seen: dict[str, int], window_s: float) -> str | None:
    """The one line naming what was seen, most often first (ties by name: the same line for the
    same bus, whichever frame happened to come first), or None: the bus is free."""
    if not seen:
        return None
    ordered = sorted(seen.items(), key=lambda item: (-item[1], item[0]))
    what = ", ".join(f"{name} seen {n} time{'s' if n != 1 else ''}" for name, n in ordered)
    return f"another master owns the bus: {what} in {window_s:.2f} s; nothing was sent"


def listen(bus: can.BusABC, ids: ProtocolIds, window_s: float) -> dict[str, int]:
    """`tally` of what `bus` hears in `window_s` of monotonic time, sending nothing. The bus's
    filters are widened for the window and put back after it, and what it queued is dropped
    (it is history: nothing of the run's has been sent yet)."""
    previous = bus.filters
    bus.set_filters(listen_filters(ids))
    heard: list[can.Message] = []
    try:
        deadline = time.monotonic() + window_s
        while (remaining := deadline - time.monotonic()) > 0:
            msg = bus.recv(remaining)
            if msg is not None:
                heard.append(msg)
    except can.CanError as err:
        raise BusOpenError(f"cannot listen on the bus: {describe_error(err)}") from err
    finally:
        bus.set_filters(previous)
        drop_queued_frames(bus)
    return tally(heard, ids)
