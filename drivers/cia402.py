"""CiA 402's power state machine as the master sees it, in one place: the states, the
statusword table that decodes them, their names, the transitions a controlword commands and
the controlword sequences the bring-up and the shut-down send (the shape of the `canopen`
package's profiles/p402.py).

One table, so that the start-up's waits, the safety monitor's trips (`JointState.drive_state`)
and the state names in messages cannot disagree about what a statusword means. CiA 301 (NMT,
SDO, PDO, EMCY) is drivers/protocol.py's. The emulated drive (drivers/sr800sim/power.py)
spells the profile on its own; tests/test_cia402_profile.py holds the two to this table.
"""

from __future__ import annotations

from enum import IntEnum
from itertools import pairwise


class Cia402State(IntEnum):
    """A drive's CiA 402 power state, decoded from its statusword (`state_of`)."""

    UNKNOWN = 0  # no CiA 402 state: a garbage statusword
    NOT_READY = 1
    SWITCH_ON_DISABLED = 2
    READY_TO_SWITCH_ON = 3
    SWITCHED_ON = 4
    OPERATION_ENABLED = 5
    QUICK_STOP_ACTIVE = 6
    FAULT_REACTION_ACTIVE = 7
    FAULT = 8

    @property
    def label(self) -> str:
        """The state's name as CiA 402 spells it."""
        return LABELS[self]


# The states by name, in the enum's order (UNKNOWN left out: no drive reports it).
(NOT_READY, SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED, QUICK_STOP_ACTIVE,
 FAULT_REACTION_ACTIVE, FAULT) = tuple(Cia402State)[1:]

# Statusword (0x6041): the drive is in a state when (statusword & mask) == value. Where bit 5
# (quick stop) does not tell states apart, the mask leaves it out (0x4F).
STATUSWORD: dict[Cia402State, tuple[int, int]] = {
    NOT_READY: (0x4F, 0x00),
    SWITCH_ON_DISABLED: (0x4F, 0x40),
    READY_TO_SWITCH_ON: (0x6F, 0x21),
    SWITCHED_ON: (0x6F, 0x23),
    OPERATION_ENABLED: (0x6F, 0x27),
    QUICK_STOP_ACTIVE: (0x6F, 0x07),
    FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    FAULT: (0x4F, 0x08),
}
LABELS = {
    Cia402State.UNKNOWN: "unknown",
    NOT_READY: "not ready to switch on",
    SWITCH_ON_DISABLED: "switch on disabled",
    READY_TO_SWITCH_ON: "ready to switch on",
    SWITCHED_ON: "switched on",
    OPERATION_ENABLED: "operation enabled",
    QUICK_STOP_ACTIVE: "quick stop active",
    FAULT_REACTION_ACTIVE: "fault reaction active",
    FAULT: "fault",
}
STATE_BITS = 0x6F  # every state's mask is within it: other bits never change the state


def _decode(bits: int) -> Cia402State:
    found = [state for state, (mask, value) in STATUSWORD.items() if bits & mask == value]
    assert len(found) <= 1  # the profile's states are disjoint
    return found[0] if found else Cia402State.UNKNOWN


# One tuple index per frame: the state of every value of the statusword's state bits.
STATE_OF_BITS = tuple(_decode(bits) for bits in range(STATE_BITS + 1))


def state_of(statusword: int) -> Cia402State:
    """The CiA 402 state a statusword reports (UNKNOWN for none: vendor bits do not count)."""
    return STATE_OF_BITS[statusword & STATE_BITS]


def state_name(statusword: int) -> str:
    """The state's name, or the statusword itself where it reports none."""
    state = state_of(statusword)
    return state.label if state else f"unknown (0x{statusword:04X})"


# Controlword (0x6040) commands.
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080  # acts on the rising edge of bit 7

MODE_CST = 10  # 0x6060 modes of operation: cyclic synchronous torque

# The transitions a master commands: (from, to) -> controlword, numbered as CiA 402 numbers
# them (0, 1, 13 and 14 the drive takes on its own), grouped by command as p402.py does.
TRANSITIONS: dict[tuple[Cia402State, Cia402State], int] = {
    **dict.fromkeys([(SWITCH_ON_DISABLED, READY_TO_SWITCH_ON), (SWITCHED_ON, READY_TO_SWITCH_ON),
                     (OPERATION_ENABLED, READY_TO_SWITCH_ON)], CW_SHUTDOWN),        # 2, 6, 8
    **dict.fromkeys([(READY_TO_SWITCH_ON, SWITCHED_ON), (OPERATION_ENABLED, SWITCHED_ON)],
                    CW_SWITCH_ON),                                                 # 3, 5
    **dict.fromkeys([(SWITCHED_ON, OPERATION_ENABLED), (QUICK_STOP_ACTIVE, OPERATION_ENABLED)],
                    CW_ENABLE_OPERATION),                                          # 4, 16
    **dict.fromkeys([(READY_TO_SWITCH_ON, SWITCH_ON_DISABLED), (OPERATION_ENABLED, SWITCH_ON_DISABLED),
                     (SWITCHED_ON, SWITCH_ON_DISABLED), (QUICK_STOP_ACTIVE, SWITCH_ON_DISABLED)],
                    CW_DISABLE_VOLTAGE),                                           # 7, 9, 10, 12
    (OPERATION_ENABLED, QUICK_STOP_ACTIVE): CW_QUICK_STOP,                         # 11
    (FAULT, SWITCH_ON_DISABLED): CW_FAULT_RESET,                                   # 15
}

# The bring-up's enable sequence, transitions 2, 3, 4: (controlword, the state it reaches).
ENABLE = tuple((TRANSITIONS[step], step[1]) for step in
               pairwise((SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED)))
# Out of fault first: bit 7 cleared, then set (transition 15 wants its rising edge).
FAULT_RESET = (CW_DISABLE_VOLTAGE, CW_FAULT_RESET)
# The shut-down after the holding controlword: to ready to switch on (transition 6 or 8),
# then voltage off (7), held for a second cycle.
SHUT_DOWN = (CW_SHUTDOWN, CW_DISABLE_VOLTAGE, CW_DISABLE_VOLTAGE)
