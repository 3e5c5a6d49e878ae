"""One emulated SR-800 servo amplifier: a CiA 301 node with a CiA 402 drive in CST mode.

I/O-free and deterministic. The emulator hands it received frames and the emulated time
(integer microseconds, so periods compare exactly); the drive appends what it sends to a
shared list as (node, cob_id, data) and the emulator puts those frames on the wire.

The drive holds the services, one module each, as the `canopen` package's LocalNode does:
the NMT slave (nmt.py), the SDO server (sdo.py) on the object dictionary (objects.py), the
heartbeat producer and consumer (heartbeat.py), the EMCY producer (emcy.py) and the PDOs
(pdo.py); the power state machine is power.py's. Here: what ties them together, and the torque.

What it models (docs/design.md §3):
- NMT: boot-up (boot-up frame 0x00, then pre-operational), operational, stopped, reset
  node / communication. SDO works in pre-operational and operational, PDOs only in
  operational, nothing but NMT and heartbeat in stopped. A heartbeat is also sent right
  after each NMT state change, so a master can see "operational" without waiting 0x1017.
- The power state machine driven by the controlword. Quick stop in torque mode: torque off
  at once, the drive stays in quick stop active (0x605A = 6 behaviour) until disable voltage
  or enable operation.
- SYNC cycle: RPDO1 (controlword, target torque) is stored and applied at the next SYNC;
  then the encoder is latched and TPDO1 sent. Both PDOs carry what 0x1A00 / 0x1600 map
  (CiA 301's mapping rules); at power-on and after reset communication that is
  `emulator.*_map`, not the bridge's layout, so a master must map them.
  Torque acts only in operation enabled and mode 10, not while the halt bit (8) is set,
  saturated at 0x6072.
- Quirks of real drives, off unless `emulator.*` selects them: a fixed PDO mapping (0x1600 /
  0x1A00 read-only), no boot-up frame (its heartbeat instead), SDO unanswered for the first
  requests after a reset.
- Communication loss: `rpdo_loss_syncs` SYNCs in a row without RPDO1 in operation
  enabled, or the master's heartbeat missing for 0x1016's time -> EMCY 0x8250 / 0x8130 and
  the 0x6007 reaction (1 fault, 2 disable voltage, 3 quick stop; 0 "no action" is refused).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter

from configs.schema import EmulatorConfig, JointConfig, ProtocolConfig
from drivers import protocol
from drivers.protocol import JointScaling, ProtocolIds
from drivers.sr800sim.emcy import EMCY_COMM, ERR_COMMUNICATION, ERR_GENERIC, ERR_PROFILE, EmcyProducer
from drivers.sr800sim.errors import EmulatorError
from drivers.sr800sim.heartbeat import Heartbeat
from drivers.sr800sim.nmt import NmtSlave
from drivers.sr800sim.objects import RX_ATTRS, RX_MAPPABLE, TX_ATTRS, TX_MAPPABLE
from drivers.sr800sim.pdo import Pdo, mapping_problem
from drivers.sr800sim.power import (
    CW_HALT,
    FAULT,
    MODE_CST,
    OPERATION_ENABLED,
    QUICK_STOP_ACTIVE,
    STATUSWORD,
    SW_FOLLOWING,
    SW_INTERNAL_LIMIT,
    SWITCH_ON_DISABLED,
    fault_reset,
    next_state,
)
from drivers.sr800sim.sdo import SdoServer


@dataclass(frozen=True)
class DriveSettings:
    """Commissioned values of one drive: what it powers up with, from the run config."""

    node: int
    ids: ProtocolIds
    scaling: JointScaling
    cycle_period_us: int
    producer_heartbeat_ms: int
    consumer_heartbeat: int
    rpdo_loss_syncs: int
    abort_connection_option: int
    tpdo1_map: tuple[int, ...]
    rpdo1_map: tuple[int, ...]
    fixed_pdo_mapping: bool = False    # quirks (EmulatorConfig): the mapping cannot be written,
    bootup_frame: bool = True          # a heartbeat instead of the boot-up frame,
    sdo_ignored_after_reset: int = 0   # SDO requests unanswered after each reset

    @classmethod
    def commissioned(cls, proto: ProtocolConfig, joint: JointConfig, index: int,
                     period_s: float, emulator: EmulatorConfig | None = None) -> DriveSettings:
        """Drive `index` (joint index + 1's node) as the bridge would commission it; its PDO
        mapping the `emulator` section's (a factory mapping), else the bridge's."""
        ids = ProtocolIds.from_config(proto)
        where = "emulator" if emulator is not None else "protocol"
        maps = emulator if emulator is not None else proto
        for key, mappable in (("tpdo1_map", TX_MAPPABLE), ("rpdo1_map", RX_MAPPABLE)):
            entries = getattr(maps, key)
            code = len(entries) > 8 or mapping_problem(entries, mappable)
            if code:
                raise EmulatorError(f"{where}.{key}", "the emulated drive refuses this mapping "
                                    f"({protocol.SDO_ABORT_MEANING.get(code, 'more than 8 entries')})")
        quirks = {} if emulator is None else {
            "fixed_pdo_mapping": emulator.fixed_pdo_mapping, "bootup_frame": emulator.bootup_frame,
            "sdo_ignored_after_reset": emulator.sdo_ignored_after_reset}
        return cls(
            **quirks,
            tpdo1_map=tuple(maps.tpdo1_map),
            rpdo1_map=tuple(maps.rpdo1_map),
            node=ids.nodes[index],
            ids=ids,
            scaling=JointScaling.from_config(joint),
            cycle_period_us=round(period_s * 1e6),
            producer_heartbeat_ms=proto.producer_heartbeat_ms,
            consumer_heartbeat=(ids.master_node_id << 16) | proto.consumer_heartbeat_ms,
            rpdo_loss_syncs=proto.rpdo_loss_syncs,
            abort_connection_option=proto.abort_connection_option,
        )


def _values_of(names: tuple[str, ...]) -> Callable[[object], tuple]:
    """The mapped objects' values in mapping order, as a tuple, by one C call per frame (an
    attribute may be a property); attrgetter of one name returns the value itself."""
    get = attrgetter(*names)
    return get if len(names) > 1 else lambda drive: (get(drive),)


class Drive:
    """State and behaviour of one drive node; frames out go to `tx` as (node, cob_id, data)."""

    def __init__(self, settings: DriveSettings, tx: list[tuple[int, int, bytes]]) -> None:
        self.settings = settings
        self.node = node = settings.node
        self.tx = tx
        ids = settings.ids
        self._tpdo_id = ids.tpdo1(node)
        sc = settings.scaling
        self.rated_torque_mnm = round(sc.rated_torque_nm * 1000.0)
        self._nm_per_unit = sc.direction * sc.nm_per_unit
        self.position = 0
        self.velocity = 0
        self.now_us = 0
        self._sdo_ignored = 0
        self.nmt = NmtSlave()
        self.emcy = EmcyProducer(node, ids.emcy(node), self.nmt, tx)
        self.heartbeat = Heartbeat(node, ids.heartbeat(node), tx)
        self.sdo = SdoServer(self, ids.sdo_response(node), tx)
        self.tpdo = Pdo(self._tpdo_id, settings.tpdo1_map, TX_MAPPABLE, TX_ATTRS, rx=False)
        self.rpdo = Pdo(ids.rpdo1(node), settings.rpdo1_map, RX_MAPPABLE, RX_ATTRS, rx=True)
        self._reset_communication()
        self._reset_application()

    # --- power-on and resets -------------------------------------------------------------

    def _reset_application(self) -> None:
        """Power-on values of the 0x6000 area and the power state machine."""
        self.state = SWITCH_ON_DISABLED
        self.controlword = 0
        self.mode = 0  # no mode until the master asks for CST
        self.target_torque = 0
        self.max_torque = self.settings.scaling.max_torque_permille
        self.abort_connection_option = self.settings.abort_connection_option
        self.commissioning_record = b""  # 0x2001: what a DCF left in the drive
        self.torque_actual = 0
        self.torque_nm = 0.0
        self.limit_active = False
        self.emcy.reset()
        self._rpdo: tuple[int, int] | None = None
        self._missed_syncs = 0

    def _reset_communication(self) -> None:
        """Power-on values of the 0x1000 area; heartbeat supervision restarts."""
        s = self.settings
        self.cycle_period_us = s.cycle_period_us
        self.sdo.forget()
        self.heartbeat.reset(s.producer_heartbeat_ms, s.consumer_heartbeat)
        self.tpdo.reset()
        self.rpdo.reset()
        self._remap()

    def _remap(self) -> None:
        """The PDO codecs for the mapping now in force (after a reset or a mapping write)."""
        self._syncs_to_tpdo = self.tpdo.type
        codec = self.tpdo.codec
        self._tpdo_pack = None if codec is None else codec[0].pack
        self._tpdo_values = None if codec is None else _values_of(codec[1])
        codec = self.rpdo.codec
        self._rpdo_struct = None if codec is None else codec[0]
        attrs = () if codec is None else codec[1]
        self._rpdo_where = (attrs.index("controlword") if "controlword" in attrs else None,
                            attrs.index("target_torque") if "target_torque" in attrs else None)

    def boot(self, now_us: int) -> None:
        """Send the boot-up frame and enter pre-operational (power-on, after a reset); a drive
        without boot-up frame sends the heartbeat of the state it enters instead, and one still
        initialising leaves the first SDO requests unanswered."""
        self.now_us = now_us
        self._rpdo = None
        self._sdo_ignored = self.settings.sdo_ignored_after_reset
        self.nmt.state = protocol.HB_PRE_OPERATIONAL
        self.heartbeat.send(protocol.HB_BOOTUP if self.settings.bootup_frame else self.nmt.state, now_us)

    # --- what the drive hears ------------------------------------------------------------

    def on_nmt(self, command: int, now_us: int) -> None:
        self.now_us = now_us
        if command == protocol.NMT_RESET_NODE:  # the application reset takes the torque off
            self._reset_communication()
            self._reset_application()
            self.boot(now_us)
            return
        if command == protocol.NMT_RESET_COMMUNICATION:
            self._leave_operational()
            self._reset_communication()
            self.boot(now_us)
            return
        new = self.nmt.next_state(command)
        if new is None:
            return
        if new != protocol.HB_OPERATIONAL:
            self._leave_operational()
        self.nmt.state = new
        self.heartbeat.send(new, now_us)

    def on_rpdo(self, data: bytes) -> bool:
        """Store RPDO1 for the next SYNC; False if it was malformed."""
        frame = self._rpdo_struct
        if not self.nmt.operational or frame is None:
            return True
        if len(data) != frame.size:
            return False
        values = frame.unpack(data)
        cw, torque = self._rpdo_where
        self._rpdo = (self.controlword if cw is None else values[cw],
                      self.target_torque if torque is None else values[torque])
        return True

    def on_heartbeat(self, node: int, now_us: int) -> None:
        """A heartbeat of another node: feeds the 0x1016 consumer if it is the watched one."""
        self.heartbeat.heard(node, now_us)

    def on_sync(self, now_us: int, position: int, velocity: int, heard: bool) -> None:
        """One drive cycle: a SYNC (`heard`), or a tick of its clock without one."""
        self.now_us = now_us
        self.position = position
        self.velocity = velocity
        operational = self.nmt.operational
        if operational:
            rpdo = self._rpdo
            if rpdo is not None and heard:
                self._rpdo = None
                self._missed_syncs = 0
                self.target_torque = rpdo[1]
                self._set_controlword(rpdo[0])
            else:
                self._missed_syncs += 1
                if self.state == OPERATION_ENABLED and self._missed_syncs >= self.settings.rpdo_loss_syncs:
                    self._comm_loss(protocol.EMCY_RPDO_TIMEOUT)
        heartbeat = self.heartbeat
        if heartbeat.master_lost(now_us):
            self._comm_loss(protocol.EMCY_HEARTBEAT)
        self._update_torque()
        if operational and heard and self._tpdo_pack is not None:
            self._syncs_to_tpdo -= 1
            if not self._syncs_to_tpdo:
                self._syncs_to_tpdo = self.tpdo.type
                self.tx.append((self.node, self._tpdo_id, self._tpdo_pack(*self._tpdo_values(self))))
        if heartbeat.due(now_us):
            heartbeat.send(self.nmt.state, now_us)

    def on_sdo(self, data: bytes) -> bool:
        """Serve one expedited SDO request; False if it was malformed."""
        if self._sdo_ignored and self.nmt.serves_sdo:
            self._sdo_ignored -= 1
            return True
        return self.sdo.on_request(data)

    def inject_fault(self, code: int) -> None:
        """An internal drive fault (e.g. 0x7120 motor): EMCY and fault, torque off."""
        self.emcy.send(code, ERR_GENERIC | ERR_PROFILE)
        self._enter_fault(code)

    # --- what SDO downloads do beyond storing (drivers/sr800sim/objects.py names them) ----

    def write_controlword(self, controlword: int) -> int:
        """0x6040 by SDO: the state changes at once."""
        self._set_controlword(controlword)
        self._update_torque()
        return 0

    def write_pdo(self, pdo: Pdo, field: str, value: int) -> int:
        """A PDO parameter: the PDO checks it, then the codecs follow the mapping. A drive
        with a fixed mapping refuses its mapping objects as read-only."""
        if self.settings.fixed_pdo_mapping and (field == "count" or field.startswith("entries")):
            return protocol.SDO_ABORT_READ_ONLY
        code = pdo.set(field, value)
        self._remap()
        return code

    # --- internals -----------------------------------------------------------------------

    @property
    def statusword(self) -> int:
        sw = STATUSWORD[self.state]
        if self.state == OPERATION_ENABLED and self.mode == MODE_CST:
            sw |= SW_FOLLOWING
        if self.limit_active:
            sw |= SW_INTERNAL_LIMIT
        return sw

    def _set_controlword(self, controlword: int) -> None:
        previous, self.controlword = self.controlword, controlword
        old = self.state
        self.state = next_state(old, controlword, previous)
        if fault_reset(controlword, previous):
            self.emcy.clear()  # fault reset also acknowledges errors that caused no fault
        if self.state == OPERATION_ENABLED and old != OPERATION_ENABLED:
            self._missed_syncs = 0

    def _update_torque(self) -> None:
        """Torque applied from now on: the target in operation enabled + CST, else zero."""
        if (self.state == OPERATION_ENABLED and self.mode == MODE_CST
                and not self.controlword & CW_HALT):
            limit = self.max_torque
            units = self.target_torque
            self.limit_active = not -limit <= units <= limit
            if self.limit_active:
                units = limit if units > 0 else -limit
        else:
            self.limit_active = False
            units = 0
        self.torque_actual = units
        self.torque_nm = units * self._nm_per_unit

    def _comm_loss(self, code: int) -> None:
        """EMCY, then the 0x6007 reaction if the drive was putting out torque."""
        self.emcy.send(code, ERR_GENERIC | ERR_COMMUNICATION)
        self._abort_connection(code)

    def _abort_connection(self, code: int) -> None:
        self.target_torque = 0
        self._rpdo = None
        if self.state not in (OPERATION_ENABLED, QUICK_STOP_ACTIVE):
            return
        option = self.abort_connection_option
        if option == 1:
            self._enter_fault(code)
        elif option == 3:
            self.state = QUICK_STOP_ACTIVE
        else:
            self.state = SWITCH_ON_DISABLED
        self._update_torque()

    def _leave_operational(self) -> None:
        """PDO traffic ends: a drive never keeps torque without it (EMCY 0x8100)."""
        if self.nmt.operational and self.state == OPERATION_ENABLED:
            self._comm_loss(EMCY_COMM)

    def _enter_fault(self, code: int) -> None:
        self.state = FAULT
        self.emcy.error_code = code
        self.target_torque = 0
        self._update_torque()
