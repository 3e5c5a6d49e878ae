"""`hil emulate`: the emulated SR-800 drives as their own process on any python-can bus.

Runs until SIGINT/SIGTERM; prints one JSON line of the drives' final state and the
emulator's counters on exit, so a test (or a user) can see what the drives did.
"""

from __future__ import annotations

import json
import signal
import sys
import threading

from configs import Config
from drivers.bus import open_bus
from drivers.sr800sim.emulator import Emulator
from drivers.sr800sim.serve import serve


def emulate(config: Config) -> int:
    stop = threading.Event()
    received: list[int] = []

    def _handle(signum, _frame) -> None:
        received.append(signum)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _handle)
    bus = open_bus(config, role="drives")
    emulator = Emulator(config)
    bus_name = f"{config.bus.interface}:{config.bus.channel}"
    nodes = list(config.protocol.nodes)
    print(f"hil emulate: SR-800 drives {nodes} on {bus_name}", file=sys.stderr, flush=True)
    try:
        stats = serve(bus, emulator, stop)
    finally:
        bus.shutdown()
    print(json.dumps(stats, default=str), flush=True)
    return 128 + received[0] if received else 0
