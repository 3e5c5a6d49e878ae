"""Time a classic CAN frame takes on the wire, and the bus load of one cycle (docs/design.md §3).

Worst-case bit stuffing, 11-bit id, s data bytes, 3-bit inter-frame space included:
34 + 8s + 13 + floor((34 + 8s - 1) / 4) bits -> 55 (0 bytes), 65 (1), 95 (4), 135 (8).
The worst case, not the nominal ~111 bits for 8 bytes, because a loop that has to keep
its deadline must budget for the longest frame the data can produce. Pure functions.
"""

from __future__ import annotations

# Bits of a frame with 0..8 data bytes, indexed by the data length (tabulated: the loop
# looks these up for every frame, without a call).
FRAME_BITS = tuple(34 + 8 * s + 13 + (34 + 8 * s - 1) // 4 for s in range(9))

# An error frame: 6-bit flag (up to 12 with superposition) + 8-bit delimiter + 3-bit IFS.
ERROR_FRAME_BITS = 23


def frame_bits(dlc: int) -> int:
    """Bits on the wire of a classic frame with `dlc` data bytes, worst-case stuffing."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN carries 0 to 8 data bytes, not {dlc}")
    return FRAME_BITS[dlc]


def frame_time_s(dlc: int, bitrate: float) -> float:
    """Seconds a frame with `dlc` data bytes occupies the bus at `bitrate` bit/s."""
    return frame_bits(dlc) / bitrate


def bus_load(bits: int, period_s: float, bitrate: float) -> float:
    """Share of one period that `bits` occupy (1.0 = a saturated bus)."""
    return bits / (period_s * bitrate)


class BusLoad:
    """Bits on the wire in the current cycle; `end_cycle()` gives its load and starts anew."""

    __slots__ = ("bits", "_period_s", "_bitrate")

    def __init__(self, period_s: float, bitrate: float) -> None:
        self._period_s = period_s
        self._bitrate = bitrate
        self.bits = 0

    def add(self, dlc: int) -> None:
        self.bits += FRAME_BITS[dlc]

    def add_bits(self, bits: int) -> None:
        self.bits += bits

    def end_cycle(self) -> float:
        load = bus_load(self.bits, self._period_s, self._bitrate)
        self.bits = 0
        return load
