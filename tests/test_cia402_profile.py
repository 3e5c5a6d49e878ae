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
MASTER = {state: emulated for emulated, state in EMULATED.items()}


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


@pytest.mark.parametrize(("step", "controlword"), cia402.TRANSITIONS.items(),
                         ids=[f"{a.label} -> {b.label}" for a, b in cia402.TRANSITIONS])
def test_every_transition_of_the_master_leads_the_emulated_drive_there(step, controlword) -> None:
    before, after = step
    assert power.next_state(MASTER[before], controlword, 0) == MASTER[after]


def test_the_sequences_walk_the_emulated_drive_up_and_down() -> None:
    state, previous = power.FAULT, 0
    for controlword in cia402.FAULT_RESET:
        state, previous = power.next_state(state, controlword, previous), controlword
    assert state == power.SWITCH_ON_DISABLED
    for controlword, reached in cia402.ENABLE:
        state, previous = power.next_state(state, controlword, previous), controlword
        assert EMULATED[state] is reached
    for controlword in cia402.SHUT_DOWN:
        state, previous = power.next_state(state, controlword, previous), controlword
    assert EMULATED[state] is Cia402State.SWITCH_ON_DISABLED


# --- the canopen-based drive (drivers/peer402/profile.py): a third spelling ----------------------

PEER = {
    peer.SWITCH_ON_DISABLED: Cia402State.SWITCH_ON_DISABLED,
    peer.READY_TO_SWITCH_ON: Cia402State.READY_TO_SWITCH_ON,
    peer.SWITCHED_ON: Cia402State.SWITCHED_ON,
    peer.OPERATION_ENABLED: Cia402State.OPERATION_ENABLED,
    peer.QUICK_STOP_ACTIVE: Cia402State.QUICK_STOP_ACTIVE,
    peer.FAULT: Cia402State.FAULT,
}
TO_PEER = {state: name for name, state in PEER.items()}


def test_each_peer_state_reports_a_statusword_the_master_decodes_to_it_vendor_bits_and_all() -> None:
    for name, state in PEER.items():
        statusword = peer.STATUSWORD[name]
        assert statusword & peer.VENDOR_BIT and cia402.state_of(statusword) is state, name
        assert cia402.state_name(statusword) == name == state.label


@pytest.mark.parametrize(("step", "controlword"), cia402.TRANSITIONS.items(),
                         ids=[f"{a.label} -> {b.label}" for a, b in cia402.TRANSITIONS])
def test_every_transition_of_the_master_leads_the_peer_drive_there(step, controlword) -> None:
    before, after = step
    assert peer.next_state(TO_PEER[before], controlword, 0) == TO_PEER[after]


def test_the_sequences_walk_the_peer_drive_up_and_down() -> None:
    state, previous = peer.FAULT, 0
    for controlword in cia402.FAULT_RESET:
        state, previous = peer.next_state(state, controlword, previous), controlword
    assert state == peer.SWITCH_ON_DISABLED
    for controlword, reached in cia402.ENABLE:
        state, previous = peer.next_state(state, controlword, previous), controlword
        assert PEER[state] is reached
    for controlword in cia402.SHUT_DOWN:
        state, previous = peer.next_state(state, controlword, previous), controlword
    assert PEER[state] is Cia402State.SWITCH_ON_DISABLED
