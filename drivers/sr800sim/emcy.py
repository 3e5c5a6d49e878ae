"""The emulated drive's EMCY producer (CiA 301) with the error register (0x1001) and error
code (0x603F) it reports."""

from __future__ import annotations

from drivers import protocol
from drivers.sr800sim.nmt import NmtSlave

# Error register bits (0x1001)
ERR_GENERIC = 0x01
ERR_COMMUNICATION = 0x10
ERR_PROFILE = 0x20
EMCY_COMM = 0x8100           # communication, generic (PDO traffic ended while enabled)


class EmcyProducer:
    """One node's errors and its EMCY frames, out to `tx` as (node, cob_id, data)."""

    def __init__(self, node: int, cob_id: int, nmt: NmtSlave, tx: list[tuple[int, int, bytes]]) -> None:
        self.node = node
        self.cob_id = cob_id
        self.nmt = nmt
        self.tx = tx
        self.reset()

    def reset(self) -> None:
        """No error (power-on, application reset)."""
        self.error_code = 0
        self.error_register = 0

    def send(self, code: int, register: int) -> None:
        """Report an error (`code` 0: an error reset): register bits added, code kept."""
        self.error_register |= register
        if code:
            self.error_code = code
        if self.nmt.sends_emcy:
            self.tx.append((self.node, self.cob_id, protocol.encode_emcy(code, self.error_register)))

    def clear(self) -> None:
        """Errors acknowledged (a fault reset): an error reset EMCY if there were any."""
        if self.error_register or self.error_code:
            self.error_code = 0
            self.error_register = 0
            self.send(protocol.EMCY_NO_ERROR, 0)
