"""`sr800sim`: the emulated SR-800 drives as a python-can interface plugin (docs/design.md §8).

    bus = can.Bus(interface="sr800sim", channel="sr800", config=cfg)

Frames sent on the bus go to an in-process `Emulator`; its replies come back from
`recv()` stamped in emulated time. The emulated clock advances one period per SYNC and
never on its own, so a lockstep master gets a bit-for-bit reproducible run. `recv()` waits
on a condition variable, so a master with a Notifier thread (e.g. the `canopen` package)
works too. Each bus instance has its own emulator (it is not a shared medium).

Like SocketCAN, a closed bus raises can.CanOperationError with errno EBADF, and with
`faults.bus_down_at_s` the interface goes down at that robot time (`ip link set canX down`):
from the SYNC that reaches it on, every send and receive raises with errno ENETDOWN.
"""

from __future__ import annotations

import errno
import math
import threading
import time
from pathlib import Path
from typing import Any

import can

import configs
from configs import Config
from drivers.sr800sim.emulator import Emulator


def emulator_config(config: Config | dict | str | Path | None) -> Config:
    """The emulator's config: as given, a mapping laid over the defaults, a YAML profile, or
    the defaults (None)."""
    if isinstance(config, Config):
        return config
    if isinstance(config, dict):
        return configs.from_mapping(config)
    return configs.load(config)


class SR800SimBus(can.BusABC):
    """A python-can bus whose other side is two emulated SR-800 servo amplifiers."""

    # recv(timeout) listens `timeout` of the emulator's robot time past the last frame heard
    # (a delayed frame comes when the master has listened long enough, whatever the host's
    # clock did meanwhile): a master keeps its receive window in robot time here, not wall time.
    robot_timed = True

    def __init__(self, channel: Any = "sr800", config: Config | dict | str | Path | None = None,
                 can_filters: can.typechecking.CanFilters | None = None, **kwargs: object) -> None:
        try:
            self.emulator = Emulator(emulator_config(config))
        except ValueError as err:   # ConfigError is one
            raise can.CanInitializationError(f"sr800sim: bad emulator config ({err})") from err
        self.channel = channel if channel is not None else "sr800"
        nodes = ", ".join(str(d.node) for d in self.emulator.drives)
        self.channel_info = f"sr800sim {self.channel}: emulated SR-800 drives (nodes {nodes})"
        # A plain lock under the condition: `with lock` costs a tenth of `with condition`, and
        # only a reader that found nothing waits (and is counted, so senders notify only then).
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._waiting = 0
        self._accepts: dict[int, bool] = {}  # by id, bit 29 set for an extended one
        self._closed = False
        down_at = self.emulator.faults.settings.bus_down_at_s
        # the emulator's SYNC count from which the interface is down (never: beyond any count)
        self._down_k = math.inf if down_at is None else math.ceil(down_at / self.emulator.period_s - 1e-9)
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """Filters act where the frames arrive, like SocketCAN's kernel filters: decided once
        per id, then looked up."""
        self._accepts = {}

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._lock:
            if self._closed or self.emulator.k >= self._down_k:
                self._refuse()
            outbox = self.emulator.outbox
            before = len(outbox) if self._waiting else None  # counted only for a waiting reader
            self.emulator.receive(msg)
            if before is not None and len(outbox) != before:
                self._cond.notify_all()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """BusABC.recv without its retry loop (its clock reads cost ~1 µs a frame, three frames
        a cycle in lockstep): this filters where the frames arrive and waits out the whole
        timeout itself."""
        deadline = None
        accepts = self._accepts
        with self._lock:
            if self.emulator.k >= self._down_k:
                self._refuse()
            outbox = self.emulator.outbox
            while True:
                while outbox:
                    msg = outbox.popleft()
                    # Error frames pass every filter, as SocketCAN's error mask does.
                    if not msg.is_error_frame:
                        key = msg.arbitration_id | (0x20000000 if msg.is_extended_id else 0)
                        ok = accepts.get(key)
                        if ok is None:
                            ok = accepts[key] = self._matches_filters(msg)
                        if not ok:
                            continue
                    msg.channel = self.channel
                    return msg
                if self._closed:
                    self._refuse()
                emulator = self.emulator  # a delayed frame (faults.delay_us) heard while waiting
                if emulator.held and emulator.release(
                        timeout if deadline is None else deadline - time.monotonic()):
                    continue
                if timeout is not None:
                    now = time.monotonic()
                    if deadline is None:
                        deadline = now + timeout
                    remaining = deadline - now
                    if remaining <= 0.0:
                        return None
                self._waiting += 1
                try:
                    self._cond.wait(None if timeout is None else remaining)
                finally:
                    self._waiting -= 1

    def on_wire(self) -> tuple[can.Message, ...]:
        """The frames on this wire that no receive has taken yet, left where they are. The
        emulated clock stands still until the master's first SYNC, so before the master sends
        anything this is all that a listener could hear, however long it listened."""
        with self._lock:
            return tuple(self.emulator.outbox)

    def _refuse(self) -> None:
        """The error SocketCAN gives on a closed socket, or on an interface that is down."""
        if self._closed:
            raise can.CanOperationError("sr800sim: bus is shut down", errno.EBADF)
        raise can.CanOperationError("sr800sim: Network is down (faults.bus_down_at_s)", errno.ENETDOWN)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """BusABC's hook, for anything that calls it: recv() already filtered."""
        return self.recv(timeout), True

    def shutdown(self) -> None:
        with self._lock:
            self._closed = True
            self._cond.notify_all()
        super().shutdown()
