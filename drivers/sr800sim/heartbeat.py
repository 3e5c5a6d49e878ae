"""The emulated drive's heartbeat (CiA 301): producer (0x1017, ms of emulated time) and
consumer of the master (0x1016 sub 1 = node << 16 | ms; supervision starts with the first
heartbeat heard, as CiA 301 says)."""

from __future__ import annotations

from drivers import protocol


class Heartbeat:
    """One node's heartbeat producer and its consumer of the master; frames out to `tx`."""

    def __init__(self, node: int, cob_id: int, tx: list[tuple[int, int, bytes]]) -> None:
        self.node = node
        self.cob_id = cob_id
        self.tx = tx

    def reset(self, producer_ms: int, consumer: int) -> None:
        """Power-on values (reset communication): supervision restarts."""
        self.producer_ms = producer_ms
        self.consumer = consumer
        self._master_us: int | None = None  # when the master's heartbeat was last heard
        self._next_us = 0

    def send(self, state: int, now_us: int) -> None:
        """A heartbeat carrying the NMT `state` (boot-up included); the next one is due a
        producer time later."""
        self.tx.append((self.node, self.cob_id, bytes((state,))))
        self._next_us = now_us + self.producer_ms * 1000

    def due(self, now_us: int) -> bool:
        return bool(self.producer_ms) and now_us >= self._next_us

    def heard(self, node: int, now_us: int) -> None:
        """A heartbeat of `node`: it feeds the consumer if that is the watched one."""
        if (self.consumer >> 16) & 0x7F == node and self.consumer & 0xFFFF:
            self._master_us = now_us

    def master_lost(self, now_us: int) -> bool:
        """The master's heartbeat, once heard, missing for the consumer time; supervision then
        restarts with the next one."""
        last = self._master_us
        if last is not None and now_us - last > (self.consumer & 0xFFFF) * 1000:
            self._master_us = None
            return True
        return False

    def write_producer(self, ms: int, now_us: int) -> int:
        """0x1017 written: the next heartbeat a producer time from now."""
        self.producer_ms = ms
        self._next_us = now_us + ms * 1000
        return 0

    def write_consumer(self, value: int) -> int:
        """0x1016:1 written (node in bits 16..22, ms below): supervision restarts."""
        if value >> 23:
            return protocol.SDO_ABORT_VALUE_RANGE
        self.consumer = value
        self._master_us = None
        return 0
