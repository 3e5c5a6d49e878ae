"""The emulated drive's CiA 402 power state machine: its states, the statusword it reports in
each, and the next state a controlword commands.

Deliberately its own spelling of the profile, not the master's drivers/cia402.py: the
emulator stands in for a drive from another vendor, as its plant stands in for the arm, and a
drive that shared the master's table would agree with any mistake in it.
tests/test_cia402_profile.py holds the two to one table: every state's statusword here
decodes to the same state there, and every transition there leads here where it says.

"Not ready to switch on" passes on its own at power-on, and the fault reaction is
instantaneous (torque off at once), so neither is ever reported.
"""

from __future__ import annotations

SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED, QUICK_STOP_ACTIVE, FAULT = range(6)
NAMES = ("switch on disabled", "ready to switch on", "switched on", "operation enabled",
         "quick stop active", "fault")

# Statusword per state: state bits, voltage enabled (bit 4) where powered, remote (bit 9).
STATUSWORD = (0x0240, 0x0231, 0x0233, 0x0237, 0x0217, 0x0208)
SW_INTERNAL_LIMIT = 0x0800   # bit 11: target torque saturated at 0x6072
SW_FOLLOWING = 0x1000        # bit 12 in CST: the drive follows the target torque
CW_FAULT_RESET = 0x0080      # bit 7: fault reset on its rising edge
CW_HALT = 0x0100             # bit 8: torque held at zero, state kept
MODE_CST = 10                # 0x6060: the one mode this drive has, cyclic synchronous torque


def next_state(state: int, controlword: int, previous: int) -> int:
    """Power state after `controlword` (previous controlword for the fault-reset edge)."""
    if state == FAULT:
        return SWITCH_ON_DISABLED if fault_reset(controlword, previous) else FAULT
    if controlword & CW_FAULT_RESET:
        return state  # fault reset outside fault: no command
    if not controlword & 0x02:  # disable voltage
        return SWITCH_ON_DISABLED
    if not controlword & 0x04:  # quick stop
        if state in (OPERATION_ENABLED, QUICK_STOP_ACTIVE):
            return QUICK_STOP_ACTIVE
        return SWITCH_ON_DISABLED
    if not controlword & 0x01:  # shutdown
        return state if state == QUICK_STOP_ACTIVE else READY_TO_SWITCH_ON
    if controlword & 0x08:  # (switch on +) enable operation
        return OPERATION_ENABLED if state != SWITCH_ON_DISABLED else state
    # switch on / disable operation
    if state in (READY_TO_SWITCH_ON, OPERATION_ENABLED):
        return SWITCHED_ON
    return state


def fault_reset(controlword: int, previous: int) -> bool:
    """The rising edge of bit 7: a fault reset (it also acknowledges errors outside fault)."""
    return bool(controlword & CW_FAULT_RESET and not previous & CW_FAULT_RESET)
