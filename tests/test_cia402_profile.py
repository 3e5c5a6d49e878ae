"""drivers/cia402.py, drivers/sr800sim/power.py and drivers/peer402/profile.py: CiA 402 in one
table, the master's profile (decode, names, transitions, sequences) and the emulated drive's and
the canopen-based drive's own spellings of it held to it."""

from __future__ import annotations

import pytest
from drive_rig import Rig

from drivers import cia402
from drivers.cia402 import Cia402State
from drivers.peer402 import profile as peer
from drivers.sr800sim import power

# The emulated drive's states as the master names them (the two numberings differ on purpose).
EMULATED = {
    power.SWITCH_ON_DISABLED: Cia402State.SWITCH_ON_DISABLED,
    power.READY_TO_SWITCH_ON: Cia402State.READY_TO_SWITCH_ON,
    power.SWITCHED_ON: Cia402State.SWITCHED_ON,
    power.OPERATION_ENABLED: Cia402State.OPERATION_ENABLED,
    power.QUICK_STOP_ACTIVE: Cia402State.QUICK_STOP_ACTIVE,
    power.FAULT: Cia402State.FAULT,
}


def test_every_statusword_decodes_to_the_one_state_it_matches() -> None:
    for sw in range(0x10000):
        matches = [s for s, (mask, value) in cia402.STATUSWORD.items() if sw & mask == value]
        assert [cia402.state_of(sw)] == (matches or [Cia402State.UNKNOWN]), hex(sw)


def test_state_names_cover_the_table() -> None:
    table = {0x00: "not ready to switch on", 0x40: "switch on disabled", 0x21: "ready to switch on",
             0x23: "switched on", 0x27: "operation enabled", 0x07: "quick stop active",
             0x0F: "fault reaction active", 0x08: "fault"}
    for statusword, name in table.items():
        assert cia402.state_name(statusword | 0x0200) == name
    assert cia402.state_name(0x0001) == "unknown (0x0001)"
    assert Cia402State.QUICK_STOP_ACTIVE.label == "quick stop active"


@pytest.mark.parametrize("mode", [0, cia402.MODE_CST])
@pytest.mark.parametrize("limit", [False, True])
def test_each_emulated_state_reports_the_statusword_the_master_decodes_to_it(mode: int, limit: bool) -> None:
    drive = Rig().drive
    drive.mode, drive.limit_active = mode, limit
    for emulated, state in EMULATED.items():
        drive.state = emulated
        assert cia402.state_of(drive.statusword) is state, (state, hex(drive.statusword))
        assert cia402.state_name(drive.statusword) == power.NAMES[emulated] == state.label


# --- the canopen-based drive (drivers/peer402/profile.py): a third spelling ----------------------

PEER = {
    peer.SWITCH_ON_DISABLED: Cia402State.SWITCH_ON_DISABLED,
    peer.READY_TO_SWITCH_ON: Cia402State.READY_TO_SWITCH_ON,
    peer.SWITCHED_ON: Cia402State.SWITCHED_ON,
    peer.OPERATION_ENABLED: Cia402State.OPERATION_ENABLED,
    peer.QUICK_STOP_ACTIVE: Cia402State.QUICK_STOP_ACTIVE,
    peer.FAULT: Cia402State.FAULT,
}


def test_each_peer_state_reports_a_statusword_the_master_decodes_to_it_vendor_bits_and_all() -> None:
    for name, state in PEER.items():
        statusword = peer.STATUSWORD[name]
        assert statusword & peer.VENDOR_BIT and cia402.state_of(statusword) is state, name
        assert cia402.state_name(statusword) == name == state.label


# Each drive's own spelling: its module (next_state, FAULT, SWITCH_ON_DISABLED) and its states as
# the master names them.
SPELLINGS = {"emulated": (power, EMULATED), "peer402": (peer, PEER)}


@pytest.mark.parametrize("spelling", SPELLINGS)
@pytest.mark.parametrize(("step", "controlword"), cia402.TRANSITIONS.items(),
                         ids=[f"{a.label} -> {b.label}" for a, b in cia402.TRANSITIONS])
def test_every_transition_of_the_master_leads_each_drive_there(spelling: str, step, controlword) -> None:
    module, states = SPELLINGS[spelling]
    own = {state: name for name, state in states.items()}
    before, after = step
    assert module.next_state(own[before], controlword, 0) == own[after]


@pytest.mark.parametrize("spelling", SPELLINGS)
def test_the_sequences_walk_each_drive_up_and_down(spelling: str) -> None:
    module, states = SPELLINGS[spelling]
    state, previous = module.FAULT, 0
    for controlword in cia402.FAULT_RESET:
        state, previous = module.next_state(state, controlword, previous), controlword
    assert state == module.SWITCH_ON_DISABLED
    for controlword, reached in cia402.ENABLE:
        state, previous = module.next_state(state, controlword, previous), controlword
        assert states[state] is reached
    for controlword in cia402.SHUT_DOWN:
        state, previous = module.next_state(state, controlword, previous), controlword
    assert states[state] is Cia402State.SWITCH_ON_DISABLED
