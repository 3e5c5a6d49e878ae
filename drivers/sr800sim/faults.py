"""Seeded fault injection for the emulated drives (config `faults.*`, docs/design.md §4).

Every kind of fault draws from its own random stream, seeded from `faults.seed` and the
kind's name: a run is reproducible, and switching one fault on does not change the
sequence of another. Streams are only drawn from when their rate is above zero, so a
fault-free run costs one attribute test per frame. Every injected fault is counted in the
emulator's stats dict.

Frame faults (drop, malformed, encoder glitch) hit the cyclic encoder frame (TPDO1) only:
start-up services (NMT, SDO, heartbeat, EMCY) stay reliable, so a scenario exercises the
loop, not the start-up's retries. Delay and jitter apply to every frame of the node.
"""

from __future__ import annotations

import random
import struct

from configs.schema import FaultsConfig

_POSITION = struct.Struct("<i")
UNKNOWN_ID_BASE = 0x480  # TPDO3's default range: nothing of this profile uses it


class FaultInjector:
    """Decides, reproducibly, which frames and cycles a fault hits; counts into `stats`."""

    def __init__(self, settings: FaultsConfig, stats: dict[str, int]) -> None:
        self.settings = settings
        self.stats = stats
        seed = settings.seed

        def stream(kind: str) -> random.Random:
            return random.Random(f"{seed}:{kind}")

        self._drop, self._malformed, self._glitch = stream("drop"), stream("malformed"), stream("glitch")
        self._jitter, self._error = stream("jitter"), stream("error_frame")
        s = settings
        self.frame_faults = s.drop_rate > 0 or s.malformed_rate > 0 or s.encoder_glitch_rate > 0
        self.timing_faults = s.delay_us > 0 or s.jitter_us > 0
        self._silence_us = None if s.silence_at_s is None else round(s.silence_at_s * 1e6)
        self._fault_us = None if s.drive_fault_at_s is None else round(s.drive_fault_at_s * 1e6)
        for key in ("dropped", "malformed_dlc", "malformed_id", "malformed_garbage", "encoder_glitches",
                    "error_frames", "silenced_tx", "silenced_rx", "drive_faults", "delayed"):
            stats.setdefault(key, 0)

    def hits(self, node: int) -> bool:
        return self.settings.node is None or self.settings.node == node

    def silence_due(self, now_us: int) -> bool:
        """Whether the cable pull has happened (for some node) by now."""
        return self._silence_us is not None and now_us >= self._silence_us

    def silenced(self, node: int, now_us: int) -> bool:
        """The node's cable is pulled from faults.silence_at_s on: it neither hears nor talks."""
        return self._silence_us is not None and now_us >= self._silence_us and self.hits(node)

    def drive_fault_due(self, now_us: int) -> bool:
        """True once, on the first cycle at or after faults.drive_fault_at_s."""
        if self._fault_us is None or now_us < self._fault_us:
            return False
        self._fault_us = None
        return True

    def next_cycle_fault_us(self) -> int | None:
        """When the next fault that acts in the drive cycle is due (the drive fault not yet
        injected, the cable pull), None if there is none."""
        due = [us for us in (self._fault_us, self._silence_us) if us is not None]
        return min(due) if due else None

    def delay_s(self, node: int) -> float:
        """Extra latency of one reply: faults.delay_us plus uniform [0, jitter_us)."""
        if not self.hits(node):
            return 0.0
        s = self.settings
        self.stats["delayed"] += 1
        jitter = self._jitter.random() * s.jitter_us if s.jitter_us > 0 else 0.0
        return (s.delay_us + jitter) * 1e-6

    def tpdo(self, node: int, cob_id: int, data: bytes) -> tuple[int, bytes] | None:
        """The encoder frame as it reaches the wire: None if dropped, else (id, bytes)."""
        if not self.hits(node):
            return cob_id, data
        s, stats = self.settings, self.stats
        if s.drop_rate > 0 and self._drop.random() < s.drop_rate:
            stats["dropped"] += 1
            return None
        if s.encoder_glitch_rate > 0 and self._glitch.random() < s.encoder_glitch_rate:
            stats["encoder_glitches"] += 1
            wild = self._glitch.randrange(-0x80000000, 0x80000000)
            data = data[:2] + _POSITION.pack(wild) + data[6:]
        if s.malformed_rate > 0 and self._malformed.random() < s.malformed_rate:
            rng = self._malformed
            kind = rng.randrange(3)
            if kind == 0:  # wrong DLC
                stats["malformed_dlc"] += 1
                return cob_id, data[: rng.randrange(8)]
            if kind == 1:  # an id nobody expects
                stats["malformed_id"] += 1
                return UNKNOWN_ID_BASE + node, data
            stats["malformed_garbage"] += 1
            return cob_id, rng.randbytes(8)
        return cob_id, data

    def error_frame(self) -> bool:
        """Whether this cycle carries an error frame (faults.error_frame_rate per SYNC)."""
        rate = self.settings.error_frame_rate
        if rate > 0 and self._error.random() < rate:
            self.stats["error_frames"] += 1
            return True
        return False
