"""drivers/sr800sim/ under the `canopen` package's master: a third-party CANopen master drives the
emulated SR-800 over sr800sim.

Its Notifier thread receives while this thread sends: the plugin has to be thread-safe and
wake a blocked recv(). No knowledge of the emulator's internals is used, only CiA 301/402.
"""

from __future__ import annotations

import struct
import threading
import time

import can
import canopen
import pytest
from design_map import design_mapped

from drivers import cia402, protocol


def eventually(predicate, timeout_s: float = 5.0) -> bool:
    """Poll a condition another thread makes true (no timing is asserted)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True


@pytest.fixture
def network():
    bus = can.Bus(interface="sr800sim", channel="sr800", config=design_mapped())
    net = canopen.Network(bus)
    net.NOTIFIER_CYCLE = 0.05  # a quick disconnect
    net.connect()
    yield net
    net.disconnect()


class Encoders:
    """The latest TPDO1 of each node, and an event per SYNC once both arrived."""

    def __init__(self, net: canopen.Network, nodes: tuple[int, ...]) -> None:
        self.latest: dict[int, tuple[int, int, int]] = {}
        self.pending: set[int] = set()
        self.nodes = nodes
        self.both = threading.Event()
        self.lock = threading.Lock()
        for node in nodes:
            net.subscribe(0x180 + node, self.on_tpdo)

    def on_tpdo(self, cob_id: int, data: bytearray, timestamp: float) -> None:
        with self.lock:
            self.latest[cob_id - 0x180] = struct.unpack("<Hih", bytes(data))
            self.pending.discard(cob_id - 0x180)
            if not self.pending:
                self.both.set()

    def cycle(self, net: canopen.Network, controlword: int, torques: dict[int, int]) -> dict:
        """SYNC, wait for every encoder frame, then send the torque frames for the next SYNC."""
        with self.lock:
            self.pending = set(self.nodes)
            self.both.clear()
        net.sync.transmit()
        assert self.both.wait(5.0), "no encoder frames after SYNC"
        for node in self.nodes:
            net.send_message(0x200 + node, struct.pack("<Hh", controlword, torques.get(node, 0)))
        return dict(self.latest)


def test_canopen_master_enables_cst_and_moves_both_joints(network):
    nodes = {n: network.add_node(canopen.RemoteNode(n, canopen.ObjectDictionary())) for n in (1, 2)}
    booted = {n: threading.Event() for n in nodes}

    def on_heartbeat(cob_id: int, data: bytearray, timestamp: float) -> None:
        if data[0] == protocol.HB_BOOTUP:
            booted[cob_id - 0x700].set()

    for n in nodes:  # (the emulator answers at once: listen before asking)
        network.subscribe(0x700 + n, on_heartbeat)
    network.nmt.state = "RESET COMMUNICATION"
    for n, node in nodes.items():
        assert booted[n].wait(5.0), f"no boot-up from node {n}"
        assert struct.unpack("<I", node.sdo.upload(0x1000, 0))[0] & 0xFFFF == 402  # a CiA 402 device
        with pytest.raises(canopen.SdoAbortedError) as err:
            node.sdo.download(0x6060, 0, struct.pack("<b", 1))  # profile position: refused
        assert err.value.code == protocol.SDO_ABORT_VALUE_RANGE
        with pytest.raises(canopen.SdoAbortedError) as err:
            node.sdo.upload(0x2100, 0)
        assert err.value.code == protocol.SDO_ABORT_NO_OBJECT
        node.sdo.download(0x6060, 0, struct.pack("<b", cia402.MODE_CST))
        assert struct.unpack("<b", node.sdo.upload(0x6061, 0))[0] == cia402.MODE_CST
        node.sdo.download(0x1017, 0, struct.pack("<H", 50))
    network.nmt.send_command(protocol.NMT_START)
    for node in nodes.values():  # the state-change heartbeat, seen by canopen's NMT master
        assert eventually(lambda node=node: node.nmt.state == "OPERATIONAL")

    encoders = Encoders(network, (1, 2))
    for controlword in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
        encoders.cycle(network, controlword, {})
    start = encoders.cycle(network, cia402.CW_ENABLE_OPERATION, {1: 300, 2: -300})
    assert all(cia402.state_of(start[n][0]) is cia402.OPERATION_ENABLED for n in (1, 2))
    for node in nodes.values():
        statusword = struct.unpack("<H", node.sdo.upload(0x6041, 0))[0]
        assert cia402.state_of(statusword) is cia402.OPERATION_ENABLED
    for _ in range(200):
        last = encoders.cycle(network, cia402.CW_ENABLE_OPERATION, {1: 300, 2: -300})
    assert last[1][2] == 300 and last[2][2] == -300  # torque actual
    assert last[1][1] > start[1][1] + 100  # joint 1 turned positive, joint 2 negative (counts)
    assert last[2][1] < start[2][1] - 100
    torque_actual = struct.unpack("<h", nodes[1].sdo.upload(0x6077, 0))[0]
    assert torque_actual == 300

    # The master goes quiet. The next SYNC applies its last RPDO1; after protocol.rpdo_loss_syncs
    # more SYNCs without one the drive lets go.
    emcy: list[int] = []
    network.subscribe(0x081, lambda cob, data, ts: emcy.append(struct.unpack("<H", bytes(data[:2]))[0]))
    for _ in range(10):
        network.sync.transmit()
    assert struct.unpack("<h", nodes[1].sdo.upload(0x6077, 0))[0] == 300
    network.sync.transmit()
    assert struct.unpack("<h", nodes[1].sdo.upload(0x6077, 0))[0] == 0
    assert eventually(lambda: emcy == [protocol.EMCY_RPDO_TIMEOUT])
