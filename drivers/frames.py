"""How a logged CAN frame says what it is: its direction and its flag bits.

Defined here, not in the log package, because the CANopen master stamps them on every frame
it hands to the logger and drivers never import hil; the log's frame layout imports them.
"""

from __future__ import annotations

from collections.abc import Callable

DIR_RX, DIR_TX = 0, 1  # the frame's `direction` byte: received by the bridge, sent by it

# The frame's `flags` byte.
FLAG_ERROR_FRAME = 1   # a SocketCAN error frame (the id holds the error class)
FLAG_REMOTE_FRAME = 2  # an RTR frame: dlc is the requested length, no data
FLAG_EXTENDED_ID = 4   # a 29-bit identifier

FrameHook = Callable[[int, int, int, int, int, bytes], object]
"""What the CANopen master calls for every frame it sends or receives:
hook(t_ns, can_id, dlc, direction, flags, data), dlc at most 8 (the log keeps classic frames,
longer data is cut). The order is the logged frame's own (hil/log/channels.py FRAME_STRUCT),
so the logger's hook is one struct pack into its ring."""
