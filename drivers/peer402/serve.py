"""The canopen-based drives as their own process on a python-can bus.

    python -m drivers.peer402.serve [--config FILE] [--set KEY=VALUE]... [--bus INTERFACE:CHANNEL]

The drives' ids, joints and plant are the config's (as `hil emulate` reads it); a line on
stderr says when they are on the bus; SIGTERM or SIGINT ends them, and the last stdout line
is their final state as JSON. A bad config, flag or bus: one line, exit 2.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Sequence

import canopen

import configs
from drivers.bus import BusOpenError, open_bus
from drivers.peer402.drive import PeerArm


def serve(bus: object, config: configs.Config, stop: threading.Event) -> dict:
    """The drives on `bus` until `stop` is set; returns their report."""
    network = canopen.Network(bus)
    network.connect()
    arm = PeerArm(config, network)
    try:
        stop.wait()
    finally:
        arm.close()
        network.disconnect()
    return arm.report()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.peer402.serve",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--bus", default=None, metavar="INTERFACE:CHANNEL")
    args = parser.parse_args(argv)
    sets = list(args.set)
    if args.bus is not None:
        interface, sep, channel = args.bus.partition(":")
        if not sep or not interface or not channel:
            print(f"peer402: --bus must be INTERFACE:CHANNEL, got {args.bus!r}", file=sys.stderr)
            return 2
        sets += [f"bus.interface={interface}", f"bus.channel={channel}"]
    try:
        config = configs.load(args.config, sets)
        bus = open_bus(config, role="drives")
    except (ValueError, OSError, BusOpenError) as err:
        print(f"peer402: {err}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    print(f"peer402: drives {list(config.protocol.nodes)} on {config.bus.interface}:{config.bus.channel}",
          file=sys.stderr, flush=True)
    print(json.dumps(serve(bus, config, stop)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
