"""Opening the CAN bus of a run: any python-can interface, with the role's receive filters.

The filters are exact-id (mask 0x7FF, standard ids only). On SocketCAN they are applied in
the kernel, so the loop never wakes for a frame it does not want; error frames are not
subject to them (SocketCAN's error mask, and sr800sim, pass them through).
"""

from __future__ import annotations

import can

from configs import Config
from drivers.protocol import ProtocolIds

ROLES = ("master", "drives")


class BusOpenError(RuntimeError):
    """The bus could not be opened; the message is one line naming interface, channel, reason."""


def receive_filters(ids: ProtocolIds, role: str) -> list[dict]:
    """python-can `can_filters` for the ids `role` receives."""
    if role == "master":
        wanted = ids.master_ids()
    elif role == "drives":
        wanted = ids.drive_ids()
    else:
        raise ValueError(f"bus role must be one of {ROLES}, not {role!r}")
    return [{"can_id": cob, "can_mask": 0x7FF, "extended": False} for cob in wanted]


def open_bus(config: Config, role: str = "master", interface: str | None = None,
             channel: str | int | None = None) -> can.BusABC:
    """Open config bus.interface / bus.channel (or the overrides) for `role`. The embedded
    emulator is given the whole config: it is the robot, plant and drives included."""
    interface = interface or config.bus.interface
    channel = channel if channel is not None else config.bus.channel
    kwargs: dict = {"can_filters": receive_filters(ProtocolIds.from_config(config.protocol), role)}
    if interface == "sr800sim":
        kwargs["config"] = config
    else:
        kwargs["bitrate"] = config.bus.bitrate
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except Exception as err:  # python-can raises anything from CanError to OSError and ImportError
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if isinstance(err, OSError) and err.errno == 97:
            reason += " (this kernel has no SocketCAN support)"
        raise BusOpenError(f"cannot open CAN bus {interface}:{channel}: {reason}") from err
    if interface == "socketcan":
        drop_queued_frames(bus)
    return bus


def drop_queued_frames(bus: can.BusABC, limit: int = 10_000) -> int:
    """Discard what a just-opened bus has queued; returns how many frames that was.

    python-can's socketcan binds the socket before it installs the kernel filters, and
    trusts the kernel afterwards (no software check): a frame that arrives in between is
    delivered though no filter matches it (seen in the vcan lane: a heartbeat on a socket
    filtered for EMCY only). Nothing of value is queued microseconds after opening, before
    any frame was sent."""
    dropped = 0
    while dropped < limit and bus.recv(0.0) is not None:
        dropped += 1
    return dropped
