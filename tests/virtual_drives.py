"""The emulated drives as `hil emulate` serves them, or the drives on the canopen package
(drivers/peer402), on python-can's `virtual` interface, in a thread of the test: a run on that
channel meets drives on a bus of their own, not the embedded one."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import can

from configs import load as load_config
from drivers.peer402.serve import serve as peer_serve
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


@contextmanager
def peer_drives(channel: str, sets: list[str]) -> Iterator[dict]:
    """The drives on the canopen package (drivers/peer402) of config `sets` on `virtual` channel
    `channel` while the block runs, once both have sent their power-on boot-up; the dict
    yielded holds their final report after the block."""
    config = load_config(None, sets)
    report: dict = {}
    stop = threading.Event()
    monitor = can.Bus(interface="virtual", channel=channel)
    server = threading.Thread(target=lambda: report.update(
        peer_serve(can.Bus(interface="virtual", channel=channel), config, stop)))
    server.start()
    booted: set[int] = set()
    while booted != {0x700 + n for n in config.protocol.nodes}:
        msg = monitor.recv(10.0)
        assert msg is not None, "the peer drives sent no boot-up"
        if bytes(msg.data) == b"\x00":
            booted.add(msg.arbitration_id)
    monitor.shutdown()
    try:
        yield report
    finally:
        stop.set()
        server.join(5.0)
