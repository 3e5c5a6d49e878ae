"""Run the emulated drives as their own process on a real python-can bus (`hil emulate`).

    serve(open_bus(config, role="drives"), Emulator(config), stop_event)

One thread: receive a frame (bounded wait), hand it to the emulator, let the drives' clock
follow the wall clock when the master has gone quiet, send whatever the drives put on the
wire. Send errors (a full transmit queue raises ENOBUFS on SocketCAN) are counted, not
raised: a drive that cannot transmit just misses that frame.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import can

from drivers.sr800sim.emulator import Emulator


def serve(bus: can.BusABC, emulator: Emulator, stop: threading.Event | Callable[[], bool],
          poll_s: float | None = None, clock: Callable[[], float] = time.monotonic) -> dict:
    """Serve until `stop` is set (or returns True); returns the emulator's report."""
    stopped = stop.is_set if isinstance(stop, threading.Event) else stop
    poll = emulator.period_s if poll_s is None else poll_s
    outbox = emulator.outbox
    send_errors = 0
    sent = 0
    while True:
        while outbox:
            try:
                bus.send(outbox.popleft())
                sent += 1
            except (can.CanError, OSError):
                send_errors += 1
        if stopped():
            break
        msg = bus.recv(poll)
        if msg is not None:
            emulator.receive(msg)
        emulator.supervise_wallclock(clock())
    return {**emulator.report(), "sent": sent, "send_errors": send_errors}
