"""The emulated drive's NMT slave (CiA 301): its state, which the heartbeat carries, the state
a command leads to, and which services each state lets through.

Resets are the drive's (drivers/sr800sim/drive.py): they restore its object values.
"""

from __future__ import annotations

from drivers import protocol

_STATE_AFTER = {protocol.NMT_START: protocol.HB_OPERATIONAL, protocol.NMT_STOP: protocol.HB_STOPPED,
                protocol.NMT_PRE_OPERATIONAL: protocol.HB_PRE_OPERATIONAL}


class NmtSlave:
    """One node's NMT state (a heartbeat's byte: boot-up, stopped, operational, pre-operational)."""

    def __init__(self) -> None:
        self.state = protocol.HB_BOOTUP

    def next_state(self, command: int) -> int | None:
        """The state a start, stop or enter pre-operational command leads to; None if it
        changes nothing (the node is there already, or it is no such command)."""
        new = _STATE_AFTER.get(command)
        return None if new == self.state else new

    @property
    def operational(self) -> bool:
        """PDOs only in operational."""
        return self.state == protocol.HB_OPERATIONAL

    @property
    def serves_sdo(self) -> bool:
        """SDO in pre-operational and operational; in stopped only NMT and heartbeat."""
        return self.state in (protocol.HB_PRE_OPERATIONAL, protocol.HB_OPERATIONAL)

    @property
    def sends_emcy(self) -> bool:
        """CiA 301: no EMCY in stopped."""
        return self.state != protocol.HB_STOPPED
