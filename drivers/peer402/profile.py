"""CiA 402's power state machine as this drive reads the standard: the command a controlword
gives, the state it leads to, and the statusword of each state.

Its own spelling (not drivers/cia402.py, not drivers/sr800sim/power.py), with the readings
the standard leaves open taken differently from the emulator's: vendor bit 15 and bit 5 are
set where the standard says "don't care", "target reached" (bit 10) is set while torque is
followed, "switch on + enable operation" from ready to switch on goes straight through
(transitions 3 and 4), and quick stop active falls to switch on disabled at the next SYNC
(0x605A's default reaction) instead of staying there.
"""

from __future__ import annotations

SWITCH_ON_DISABLED = "switch on disabled"
READY_TO_SWITCH_ON = "ready to switch on"
SWITCHED_ON = "switched on"
OPERATION_ENABLED = "operation enabled"
QUICK_STOP_ACTIVE = "quick stop active"
FAULT = "fault"

VENDOR_BIT = 0x8000  # bit 15: manufacturer specific
STATUSWORD = {
    SWITCH_ON_DISABLED: VENDOR_BIT | 0x0060,
    READY_TO_SWITCH_ON: VENDOR_BIT | 0x0031,
    SWITCHED_ON: VENDOR_BIT | 0x0033,
    OPERATION_ENABLED: VENDOR_BIT | 0x0437,
    QUICK_STOP_ACTIVE: VENDOR_BIT | 0x0017,
    FAULT: VENDOR_BIT | 0x0008,
}
FAULT_RESET_BIT = 0x0080
HALT_BIT = 0x0100
MODE_CST = 10

# (state, command) -> next state; a pair not listed leaves the state as it is.
_NEXT = {
    (SWITCH_ON_DISABLED, "shutdown"): READY_TO_SWITCH_ON,
    (READY_TO_SWITCH_ON, "switch on"): SWITCHED_ON,
    (READY_TO_SWITCH_ON, "enable operation"): OPERATION_ENABLED,
    (SWITCHED_ON, "enable operation"): OPERATION_ENABLED,
    (SWITCHED_ON, "shutdown"): READY_TO_SWITCH_ON,
    (OPERATION_ENABLED, "switch on"): SWITCHED_ON,
    (OPERATION_ENABLED, "shutdown"): READY_TO_SWITCH_ON,
    (OPERATION_ENABLED, "quick stop"): QUICK_STOP_ACTIVE,
    (QUICK_STOP_ACTIVE, "enable operation"): OPERATION_ENABLED,
}


def command(controlword: int) -> str | None:
    """The device control command of a controlword (bit 7 set: none but the fault reset)."""
    if controlword & FAULT_RESET_BIT:
        return None
    if not controlword & 0x02:
        return "disable voltage"
    if not controlword & 0x04:
        return "quick stop"
    if not controlword & 0x01:
        return "shutdown"
    return "enable operation" if controlword & 0x08 else "switch on"


def next_state(state: str, controlword: int, previous: int) -> str:
    """The state after `controlword` (`previous`: the one before, for the fault-reset edge)."""
    if state == FAULT:
        rising = controlword & FAULT_RESET_BIT and not previous & FAULT_RESET_BIT
        return SWITCH_ON_DISABLED if rising else FAULT
    cmd = command(controlword)
    if cmd == "disable voltage" or (cmd == "quick stop" and state != OPERATION_ENABLED):
        return SWITCH_ON_DISABLED
    return _NEXT.get((state, cmd), state)
