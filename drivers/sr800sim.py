"""`sr800sim`: the emulated SR-800 drives as a python-can interface plugin (docs/design.md §8).

    bus = can.Bus(interface="sr800sim", channel="sr800", config=cfg)

Frames sent on the bus go to an in-process `Emulator`; its replies come back from
`recv()` stamped in emulated time. The emulated clock advances one period per SYNC and
never on its own, so a lockstep master gets a bit-for-bit reproducible run. `recv()` waits
on a condition variable, so a master with a Notifier thread (e.g. the `canopen` package)
works too. Each bus instance has its own emulator (it is not a shared medium).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import can

from drivers import yamlconf
from drivers.emulator import Emulator

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "default.yaml"


def _merged(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) \
            else value
    return out


def load_config(config: dict | str | Path | None) -> dict:
    """A full config: the dict as given, or a YAML file laid over configs/default.yaml."""
    if isinstance(config, dict):
        return config
    defaults = yamlconf.load(DEFAULT_CONFIG.read_text())
    if config is None:
        return defaults
    over = yamlconf.load(Path(config).read_text()) or {}
    if not isinstance(over, dict):
        raise ValueError(f"{config}: top level must be a mapping of config keys")
    return _merged(defaults, over)


class SR800SimBus(can.BusABC):
    """A python-can bus whose other side is two emulated SR-800 servo amplifiers."""

    def __init__(self, channel: Any = "sr800", config: dict | str | Path | None = None,
                 can_filters: can.typechecking.CanFilters | None = None, **kwargs: object) -> None:
        try:
            self.emulator = Emulator(load_config(config))
        except (OSError, ValueError, KeyError, IndexError, TypeError) as err:
            raise can.CanInitializationError(f"sr800sim: bad emulator config ({err})") from err
        self.channel = channel if channel is not None else "sr800"
        nodes = ", ".join(str(d.node) for d in self.emulator.drives)
        self.channel_info = f"sr800sim {self.channel}: emulated SR-800 drives (nodes {nodes})"
        # A plain lock under the condition: `with lock` costs a tenth of `with condition`, and
        # only a reader that found nothing waits (and is counted, so senders notify only then).
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._waiting = 0
        self._accepts: dict[tuple[int, bool], bool] = {}
        self._closed = False
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """Filters act where the frames arrive, like SocketCAN's kernel filters: decided once
        per id, then looked up."""
        self._accepts = {}

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._lock:
            if self._closed:
                raise can.CanOperationError("sr800sim: bus is shut down")
            outbox = self.emulator.outbox
            before = len(outbox)
            self.emulator.receive(msg)
            if self._waiting and len(outbox) != before:
                self._cond.notify_all()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None
        accepts = self._accepts
        with self._lock:
            outbox = self.emulator.outbox
            while True:
                while outbox:
                    msg = outbox.popleft()
                    # Error frames pass every filter, as SocketCAN's error mask does.
                    if not msg.is_error_frame:
                        key = (msg.arbitration_id, msg.is_extended_id)
                        ok = accepts.get(key)
                        if ok is None:
                            ok = accepts[key] = self._matches_filters(msg)
                        if not ok:
                            continue
                    msg.channel = self.channel
                    return msg, True
                if self._closed:
                    raise can.CanOperationError("sr800sim: bus is shut down")
                if timeout is not None:
                    now = time.monotonic()
                    if deadline is None:
                        deadline = now + timeout
                    remaining = deadline - now
                    if remaining <= 0.0:
                        return None, True
                self._waiting += 1
                try:
                    self._cond.wait(None if timeout is None else remaining)
                finally:
                    self._waiting -= 1

    def shutdown(self) -> None:
        with self._lock:
            self._closed = True
            self._cond.notify_all()
        super().shutdown()
