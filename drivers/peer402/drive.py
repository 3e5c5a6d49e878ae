"""Two CiA 402 drives on `canopen.LocalNode`s and the SR-800 plant they move.

What canopen does: SDO server on the EDS's dictionary, NMT slave and heartbeat producer
(its own timer thread, on the wall clock), PDO maps read from the dictionary, EMCY producer.
What is written here: the power state machine (profile.py) fed by the controlword, the
objects whose value is the drive's state (read callbacks), the application's part of an NMT
reset (canopen's slave stays "initialising" after one: the application ends the reset and
enters pre-operational, which sends the boot-up and starts the heartbeat), the PDO maps
taken into use at NMT start, and the SYNC: RPDO1 applied, the plant stepped one period,
encoders latched, TPDO1 sent (transmission type 1 only: every SYNC).

Not modelled: heartbeat consumer and RPDO watchdog (canopen's LocalNode has neither), so a
master that dies leaves the torque on until NMT or the process ends.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

import canopen
from canopen.sdo import SdoAbortedError

import configs
from configs.schema import Config
from drivers import protocol
from drivers.peer402.profile import (
    FAULT_RESET_BIT,
    HALT_BIT,
    MODE_CST,
    OPERATION_ENABLED,
    QUICK_STOP_ACTIVE,
    STATUSWORD,
    SWITCH_ON_DISABLED,
    next_state,
)
from drivers.protocol import JointScaling, ProtocolIds
from drivers.sr800sim.plant import SR800Plant

EDS = Path(configs.__file__).resolve().parent / "sr800-drive.eds"  # the emulated drive's, shipped
EMCY_LEFT_OPERATIONAL = 0x8100  # communication: PDO traffic ended while torque was on
_U16, _I8, _I16 = struct.Struct("<H"), struct.Struct("<b"), struct.Struct("<h")


class PeerDrive:
    """One drive node: a LocalNode with the CiA 402 application behind it."""

    def __init__(self, node_id: int, scaling: JointScaling, tpdo1_map: Sequence[int],
                 rpdo1_map: Sequence[int]) -> None:
        """`tpdo1_map`, `rpdo1_map`: the mapping it powers up with; that and the joint's
        rated torque are the dictionary's values, as a DCF would commission them (the EDS's
        defaults are joint 1's)."""
        self.node = node = canopen.LocalNode(node_id, str(EDS))
        od = node.object_dictionary
        od[0x6076].value = round(scaling.rated_torque_nm * 1000.0)
        for index, entries in ((0x1A00, tpdo1_map), (0x1600, rpdo1_map)):
            od[index][0].value = len(entries)
            for sub in range(1, 9):
                od[index][sub].value = entries[sub - 1] if sub <= len(entries) else 0
        self.scaling = scaling
        self._nm_per_unit = scaling.direction * scaling.nm_per_unit
        self._live = {0x6041: lambda: self.statusword, 0x6061: lambda: self.mode,
                      0x6064: lambda: self.position, 0x606C: lambda: self.velocity,
                      0x6077: lambda: self.torque_actual, 0x6040: lambda: self.controlword,
                      0x6071: lambda: self.target_torque, 0x6072: lambda: self.max_torque,
                      0x603F: lambda: self.error_code}
        node.add_read_callback(self._read)
        node.add_write_callback(self._write)
        self.rpdo = node.rpdo.map[1]
        self.tpdo = node.tpdo.map[1]
        self.rpdo.add_callback(self._rpdo_received)
        self.malformed = 0  # RPDO1 frames of another length than mapped: counted, ignored
        self.position = self.velocity = 0
        self._reset_application()

    def _reset_application(self) -> None:
        self.state = SWITCH_ON_DISABLED
        self.controlword = self.target_torque = self.torque_actual = self.error_code = 0
        self.mode = 0
        self.max_torque = self.scaling.max_torque_permille
        self.torque_nm = 0.0
        self._rpdo: bytes | None = None
        self._pdo_live = False

    # --- canopen's hooks -----------------------------------------------------------------

    def attach(self, network: canopen.Network) -> None:
        """Join the network and power on: boot-up, pre-operational, heartbeat."""
        network.add_node(self.node)
        network.subscribe(0, self._on_nmt)  # after canopen's NmtSlave, which subscribed first
        self._boot()

    def _boot(self) -> None:
        self.node.nmt.state = "INITIALISING"      # canopen sends the boot-up frame
        self.node.nmt.state = "PRE-OPERATIONAL"   # and starts the 0x1017 heartbeat

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != 2 or data[1] not in (0, self.node.id):
            return
        command = data[0]
        if command in (protocol.NMT_RESET_NODE, protocol.NMT_RESET_COMMUNICATION):
            self._leave_operational()
            node_reset = command == protocol.NMT_RESET_NODE  # else only the communication area
            for index in [i for i in self.node.data_store if i < 0x2000 or node_reset]:
                del self.node.data_store[index]  # power-on values again (the dictionary's)
            if node_reset:
                self._reset_application()
            self._boot()
        elif command == protocol.NMT_START:
            self.node.tpdo.read()  # the mapping the master left in the dictionary
            self.node.rpdo.read()
            self._pdo_live = True
        elif command in (protocol.NMT_STOP, protocol.NMT_PRE_OPERATIONAL):
            self._leave_operational()

    def _leave_operational(self) -> None:
        if self._pdo_live and self.state == OPERATION_ENABLED:
            self.node.emcy.send(EMCY_LEFT_OPERATIONAL, 0x11)
            self.error_code = EMCY_LEFT_OPERATIONAL
            self.state = SWITCH_ON_DISABLED
            self._update_torque()
        self._pdo_live = False
        self._rpdo = None

    def _read(self, index: int, subindex: int, od: object) -> int | None:
        live = self._live.get(index)
        return None if live is None else live()

    def _write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        if index == 0x6040:
            self._set_controlword(_U16.unpack(data)[0])
        elif index == 0x6060:
            mode = _I8.unpack(data)[0]
            if mode != MODE_CST:
                raise SdoAbortedError(protocol.SDO_ABORT_VALUE_RANGE)
            self.mode = mode
        elif index == 0x6071:
            self.target_torque = _I16.unpack(data)[0]
        elif index == 0x6072:
            self.max_torque = _U16.unpack(data)[0]

    def _rpdo_received(self, pdo: canopen.pdo.PdoMap) -> None:
        """canopen keeps the last RPDO1 as it came; only one of the mapped length is applied
        (at the next SYNC), one of another length is counted and leaves the last good one.
        Outside NMT operational PDOs do not exist: canopen still hands them over, unheeded."""
        if not self._pdo_live:
            return
        if len(pdo.data) * 8 == pdo.length:
            self._rpdo = bytes(pdo.data)
        else:
            self.malformed += 1

    # --- the drive cycle -----------------------------------------------------------------

    @property
    def statusword(self) -> int:
        return STATUSWORD[self.state]

    def _set_controlword(self, controlword: int) -> None:
        previous, self.controlword = self.controlword, controlword
        self.state = next_state(self.state, controlword, previous)
        if controlword & FAULT_RESET_BIT and not previous & FAULT_RESET_BIT and self.error_code:
            self.error_code = 0  # the error acknowledged: EMCY "no error"
            self.node.emcy.reset()
        self._update_torque()

    def _update_torque(self) -> None:
        on = self.state == OPERATION_ENABLED and self.mode == MODE_CST and not self.controlword & HALT_BIT
        units = max(-self.max_torque, min(self.max_torque, self.target_torque)) if on else 0
        self.torque_actual = units
        self.torque_nm = units * self._nm_per_unit

    def on_sync(self, position: int, velocity: int) -> None:
        """A SYNC: the RPDO1 received since the last one applied, the encoder latched, TPDO1
        sent with what its mapping names."""
        self.position, self.velocity = position, velocity
        if not self._pdo_live:
            return
        if self.state == QUICK_STOP_ACTIVE:  # the quick stop ends: the drive is disabled
            self.state = SWITCH_ON_DISABLED
        if self._rpdo is not None:
            self.rpdo.data, self._rpdo = bytearray(self._rpdo), None
            for var in self.rpdo.map:
                self.node.set_data(var.index, var.subindex, var.get_data())
        self._update_torque()
        if self.tpdo.enabled and self.tpdo.trans_type == 1:
            node = self.node
            for var in self.tpdo.map:
                var.set_data(node.get_data(var.index, var.subindex))
            self.tpdo.transmit()


class PeerArm:
    """The two drives of the SR-800 on one canopen Network, and the arm's true plant."""

    def __init__(self, config: Config, network: canopen.Network) -> None:
        ids = ProtocolIds.from_config(config.protocol)
        self.period_s = config.loop.period_s
        self.plant = SR800Plant.of(config)
        self.scaling = tuple(JointScaling.from_config(j) for j in config.joints)
        emulator = config.emulator  # the power-on mapping the emulated drives have too
        self.drives = tuple(PeerDrive(node, sc, emulator.tpdo1_map, emulator.rpdo1_map)
                            for node, sc in zip(ids.nodes, self.scaling, strict=True))
        self.syncs = 0
        self._latch()
        network.subscribe(ids.sync_id, self._on_sync)
        for drive in self.drives:
            drive.attach(network)

    def _latch(self) -> list[tuple[int, int]]:
        q, dq = self.plant.q.tolist(), self.plant.dq.tolist()
        return [(sc.rad_to_counts(q[j]), round(dq[j] * sc.direction / sc.rad_per_count))
                for j, sc in enumerate(self.scaling)]

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """One period of the arm under the torque of the last one, then each drive's cycle."""
        self.syncs += 1
        self.plant.step([d.torque_nm for d in self.drives], self.period_s)
        for drive, (counts, velocity) in zip(self.drives, self._latch(), strict=True):
            drive.on_sync(counts, velocity)

    def close(self) -> None:
        """Stop the heartbeat timers (the network's owner disconnects it)."""
        for drive in self.drives:
            drive.node.nmt.stop_heartbeat()

    def report(self) -> dict:
        """Each drive's final state, JSON-ready."""
        return {"syncs": self.syncs,
                "drives": [{"node": d.node.id, "nmt": d.node.nmt.state, "state": d.state,
                            "statusword": d.statusword, "position": d.position,
                            "torque_actual": d.torque_actual, "malformed": d.malformed}
                           for d in self.drives]}
