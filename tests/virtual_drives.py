"""The emulated drives as `hil emulate` serves them, on python-can's `virtual` interface, in a
thread of the test: a run on that channel meets drives on a bus of their own, not the embedded one."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import can

from configs import load as load_config
from drivers.sr800sim.emulator import Emulator
from drivers.sr800sim.serve import serve


@contextmanager
def emulated_drives(channel: str, sets: list[str]) -> Iterator[None]:
    """The drives of config `sets` served on `virtual` channel `channel` while the block runs."""
    drives = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    server = threading.Thread(target=serve, args=(drives, Emulator(load_config(None, sets)), stop))
    server.start()
    try:
        yield
    finally:
        stop.set()
        server.join(5.0)
        drives.shutdown()
