"""The kernel's CAN receive lists (/proc/net/can/rcvlist_*): who filters what, seen from outside.

A socket with CAN_RAW_FILTER appears in rcvlist_fil once per filter, keyed by its socket
(the `userdata` column); a socket that takes everything appears in rcvlist_all instead.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

PROC = Path("/proc/net/can")


def receive_list(name: str, device: str = "vcan0") -> dict[str, list[tuple[int, int, int]]]:
    """{socket: [(can_id, can_mask, matches), ...]} of one receive list."""
    sockets: dict[str, list[tuple[int, int, int]]] = defaultdict(list)
    for line in (PROC / name).read_text().splitlines():
        cols = line.split()
        if len(cols) == 7 and cols[0] == device and cols[6] == "raw":
            sockets[cols[4]].append((int(cols[1], 16), int(cols[2], 16), int(cols[5])))
    return dict(sockets)
