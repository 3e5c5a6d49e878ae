"""The bridge's master against drives it did not write: drivers/peer402, CiA 402 on the
`canopen` package's LocalNode (its SDO server, NMT slave and heartbeat producer, PDO maps,
EMCY producer), served on python-can's `virtual` interface in a thread of the test; the bridge
is `hil run`'s own path (hil.runtime.run.run) with the config's nodes and ids.

What the stack does that the project's emulator does not: its heartbeat follows the boot-up
within milliseconds and runs on the wall clock, it answers SDO from another thread, and its
statuswords carry vendor bits. See docs/robot.md, "Drive quirks"."""

from __future__ import annotations

from pathlib import Path

import can
import canopen
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from virtual_drives import peer_drives

from configs import load as load_config
from drivers import cia402, protocol
from drivers.frames import DIR_TX
from drivers.peer402.drive import PeerArm
from drivers.peer402.profile import STATUSWORD, SWITCH_ON_DISABLED
from hil.log.mcapio import read_log
from hil.runtime.run import run

IDS = protocol.ProtocolIds()
FACTORY = ["emulator.tpdo1_map=[0x60410010,0x60770010,0x60640020]",
           "emulator.rpdo1_map=[0x60710010,0x60400010]"]
# Real time in the test's process: the drives' canopen threads share the process (and its GIL)
# with the loop on a shared machine, so the loop runs at 4 ms, unpinned, at normal priority,
# and overruns are counted, not tripped on (timing is bench/'s business, not this test's); the
# PID baseline, whose gains follow the period, closes the loop (DTSMNAC is tuned for 1 ms).
REALTIME = ["loop.pacing=realtime", "loop.period_s=0.004", "loop.recv_timeout_s=0.003",
            "loop.overruns_trip=1000000", "realtime.sched_fifo=false", "realtime.cpu=null",
            "controller.kind=pid"]


def _sets(channel: str, log: Path, *more: str) -> list[str]:
    return ["bus.interface=virtual", f"bus.channel={channel}", "loop.progress=false", f"log.path={log}",
            *more]


def _sdo_downloads(frames: np.ndarray, node: int) -> set[int]:
    """The objects (index) the master wrote by SDO to `node`."""
    mine = frames[(frames["can_id"] == IDS.sdo_request(node)) & (frames["direction"] == DIR_TX)]
    return {int(d[1]) | int(d[2]) << 8 for d in mine["data"] if d[0] >> 5 == 1}


def test_the_bridge_maps_and_runs_the_canopen_drives_closed_loop_in_real_time(tmp_path: Path) -> None:
    log = tmp_path / "rt.mcap"
    sets = _sets("t_peer_rt", log, *REALTIME, "loop.duration_s=2")
    with peer_drives("t_peer_rt", sets) as drives:
        summary = run(load_config(None, sets))
    assert (summary["exit_reason"], summary["cycles"]) == ("done", 500)
    data = read_log(log)
    kinds = [e["kind"] for e in data.events]
    assert kinds[:3] == ["drives_operational", "drives_enabled", "control_start"]
    assert not {"warning", "config_mismatch", "emcy"} & set(kinds)
    for node in IDS.nodes:  # pdo_mapping: write: both PDOs mapped by SDO, then read back
        assert {0x1400, 0x1600, 0x1800, 0x1A00} <= _sdo_downloads(data.frames, node)
    # operation enabled with the vendor's bit 15 and "target reached" (bit 10), all through control
    assert set(data.records["statusword"].ravel().tolist()) == {0x8437}
    assert cia402.state_of(0x8437) is cia402.Cia402State.OPERATION_ENABLED
    assert np.abs(data.records["tau_act"]).max(axis=0).min() > 0  # the drives applied torque
    final = [(d["nmt"], d["state"]) for d in drives["drives"]]
    assert final == [("PRE-OPERATIONAL", "switch on disabled")] * 2


def test_drives_mapped_before_the_bridge_came_pass_check_and_run_to_the_end(tmp_path: Path) -> None:
    """pdo_mapping: check with the layout the drives power up with (another order than the
    bridge's own): nothing mapped by SDO, only read back; a lockstep run of exact length."""
    log = tmp_path / "check.mcap"
    layout = ["protocol.pdo_mapping=check", "protocol.tpdo1_map=[0x60410010,0x60770010,0x60640020]",
              "protocol.rpdo1_map=[0x60710010,0x60400010]"]
    sets = _sets("t_peer_check", log, *FACTORY, *layout, "loop.recv_timeout_s=0.05", "loop.duration_s=1")
    with peer_drives("t_peer_check", sets):
        summary = run(load_config(None, sets))
    assert (summary["exit_reason"], summary["cycles"]) == ("done", 1000)
    data = read_log(log)
    for node in IDS.nodes:
        assert not {0x1400, 0x1600, 0x1800, 0x1A00} & _sdo_downloads(data.frames, node)
    assert np.abs(data.records["tau_act"]).max(axis=0).min() > 0
    assert data.records["missed"].max() == 0


NMT_COMMANDS = (protocol.NMT_START, protocol.NMT_STOP, protocol.NMT_PRE_OPERATIONAL, protocol.NMT_RESET_NODE,
                protocol.NMT_RESET_COMMUNICATION)
FRAMES = st.lists(st.one_of(
    st.tuples(st.sampled_from([IDS.sync_id, IDS.rpdo1(1), IDS.rpdo1(2)]), st.binary(max_size=8)),
    st.tuples(st.just(IDS.nmt_id), st.tuples(st.sampled_from(NMT_COMMANDS), st.sampled_from([0, 1, 2]))
              .map(bytes))), max_size=40)


@settings(max_examples=100)
@given(frames=FRAMES)
def test_frames_of_any_content_are_counted_or_served_and_the_drives_still_answer(frames) -> None:
    """SYNCs and RPDO1s of any length and NMT commands in any order, handed to the drives as
    canopen's listener hands them: an RPDO1 of another length than mapped is counted (while
    PDOs are live), nothing raises, and after a reset node each drive answers SDO."""
    bus, listener = (can.Bus(interface="virtual", channel="t_peer_frames") for _ in range(2))
    network = canopen.Network(bus)
    arm = PeerArm(load_config(None, []), network)
    try:
        network.notify(IDS.nmt_id, bytearray((protocol.NMT_START, 0)), 0.0)
        live, wrong = {1: True, 2: True}, {1: 0, 2: 0}
        for cob, data in frames:
            network.notify(cob, bytearray(data), 0.0)
            if cob == IDS.nmt_id:
                for node in live if data[1] == 0 else [data[1]]:
                    live[node] = data[0] == protocol.NMT_START
            elif cob != IDS.sync_id and live[cob - IDS.rpdo1(0)] and len(data) != 4:
                wrong[cob - IDS.rpdo1(0)] += 1
        assert {d.node.id: d.malformed for d in arm.drives} == wrong
        network.notify(IDS.nmt_id, bytearray((protocol.NMT_RESET_NODE, 0)), 0.0)
        while listener.recv(0.0) is not None:
            pass
        for node in IDS.nodes:
            network.notify(IDS.sdo_request(node), bytearray(protocol.encode_sdo_upload(0x6041, 0)), 0.0)
            reply = listener.recv(1.0)
            while reply.arbitration_id != IDS.sdo_response(node):
                reply = listener.recv(1.0)
            assert bytes(reply.data) == protocol.encode_sdo_upload_response(
                0x6041, 0, STATUSWORD[SWITCH_ON_DISABLED].to_bytes(2, "little"))
    finally:
        arm.close()
        bus.shutdown()
        listener.shutdown()
