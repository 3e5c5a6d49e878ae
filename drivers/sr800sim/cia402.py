"""One emulated SR-800 servo amplifier: a CiA 301 node with a CiA 402 drive in CST mode.

I/O-free and deterministic. The emulator hands it received frames and the emulated time
(integer microseconds, so periods compare exactly); the drive appends what it sends to a
shared list as (node, cob_id, data) and the emulator puts those frames on the wire.

What it models (docs/design.md §3):
- NMT: boot-up (boot-up frame 0x00, then pre-operational), operational, stopped, reset
  node / communication. SDO works in pre-operational and operational, PDOs only in
  operational, nothing but NMT and heartbeat in stopped. A heartbeat is also sent right
  after each NMT state change, so a master can see "operational" without waiting 0x1017.
- Heartbeat producer (0x1017, ms of emulated time) and consumer of the master (0x1016
  sub 1 = node << 16 | ms; supervision starts with the first heartbeat, as CiA 301 says).
- The power state machine driven by the controlword (drivers/sr800sim/power.py). Quick
  stop in torque mode: torque off at once, the drive stays in quick stop active (0x605A = 6
  behaviour) until disable voltage or enable operation.
- SYNC cycle: RPDO1 (controlword, target torque) is stored and applied at the next SYNC;
  then the encoder is latched and TPDO1 sent. Both PDOs carry what 0x1A00 / 0x1600 map
  (drivers/sr800sim/pdo.py: CiA 301's mapping rules); at power-on and after reset
  communication that is `emulator.*_map`, not the bridge's layout, so a master must map them.
  Torque acts only in operation enabled and mode 10, not while the halt bit (8) is set,
  saturated at 0x6072.
- Communication loss: `rpdo_loss_syncs` SYNCs in a row without RPDO1 in operation
  enabled, or the master's heartbeat missing for 0x1016's time -> EMCY 0x8250 / 0x8130 and
  the 0x6007 reaction (1 fault, 2 disable voltage, 3 quick stop; 0 "no action" is refused).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter

from configs.build import fail
from configs.pdo import OBJ_CONTROLWORD, OBJ_TARGET_TORQUE
from configs.schema import EmulatorConfig, JointConfig, ProtocolConfig
from drivers import protocol
from drivers.protocol import JointScaling, ProtocolIds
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

DEVICE_TYPE = 0x00020192     # CiA 402 servo drive
SUPPORTED_MODES = 1 << 9     # 0x6502: cyclic synchronous torque only
VENDOR_ID = 0x00000000       # an emulator has no CiA vendor id
PRODUCT_CODE = 0x00000800    # "SR-800"
REVISION = 0x00010000

ERR_GENERIC = 0x01
ERR_COMMUNICATION = 0x10
ERR_PROFILE = 0x20
EMCY_COMM = 0x8100           # communication, generic (PDO traffic ended while enabled)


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
                fail(f"{where}.{key}", "the emulated drive refuses this mapping "
                     f"({protocol.SDO_ABORT_MEANING.get(code, 'more than 8 entries')})")
        return cls(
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


_U8, _U16, _U32 = struct.Struct("<B"), struct.Struct("<H"), struct.Struct("<I")
_I8, _I16, _I32 = struct.Struct("<b"), struct.Struct("<h"), struct.Struct("<i")

# Object dictionary: (index, sub) -> (type, attribute, writable).
OBJECTS: dict[tuple[int, int], tuple[struct.Struct, str, bool]] = {
    (0x1000, 0): (_U32, "device_type", False),
    (0x1001, 0): (_U8, "error_register", False),
    (0x1006, 0): (_U32, "cycle_period_us", True),
    (0x1016, 0): (_U8, "consumer_entries", False),
    (0x1016, 1): (_U32, "consumer_heartbeat", True),
    (0x1017, 0): (_U16, "producer_heartbeat_ms", True),
    (0x1018, 0): (_U8, "identity_entries", False),
    (0x1018, 1): (_U32, "vendor_id", False),
    (0x1018, 2): (_U32, "product_code", False),
    (0x1018, 3): (_U32, "revision", False),
    (0x1018, 4): (_U32, "serial_number", False),
    (0x603F, 0): (_U16, "error_code", False),
    (0x6007, 0): (_I16, "abort_connection_option", True),
    (0x6040, 0): (_U16, "controlword", True),
    (0x6041, 0): (_U16, "statusword", False),
    (0x6060, 0): (_I8, "mode", True),
    (0x6061, 0): (_I8, "mode", False),
    (0x6064, 0): (_I32, "position", False),
    (0x606C, 0): (_I32, "velocity", False),
    (0x6071, 0): (_I16, "target_torque", True),
    (0x6072, 0): (_U16, "max_torque", True),
    (0x6076, 0): (_U32, "rated_torque_mnm", False),
    (0x6077, 0): (_I16, "torque_actual", False),
    (0x6502, 0): (_U32, "supported_modes", False),
    (0x1400, 0): (_U8, "pdo_comm_entries", False),
    (0x1400, 1): (_U32, "rpdo.cob", True),
    (0x1400, 2): (_U8, "rpdo.type", True),
    (0x1600, 0): (_U8, "rpdo.count", True),
    **{(0x1600, i): (_U32, f"rpdo.entries.{i}", True) for i in range(1, 9)},
    (0x1800, 0): (_U8, "pdo_comm_entries", False),
    (0x1800, 1): (_U32, "tpdo.cob", True),
    (0x1800, 2): (_U8, "tpdo.type", True),
    (0x1A00, 0): (_U8, "tpdo.count", True),
    **{(0x1A00, i): (_U32, f"tpdo.entries.{i}", True) for i in range(1, 9)},
}
_INDICES = frozenset(index for index, _ in OBJECTS)
# Names as the EDS gives them (drivers/sr800sim/eds.py writes it from this dictionary).
OBJECT_NAMES = {
    0x1000: "Device type", 0x1001: "Error register", 0x1006: "Communication cycle period",
    0x1016: "Consumer heartbeat time", 0x1017: "Producer heartbeat time", 0x1018: "Identity object",
    0x1400: "RPDO1 communication parameter", 0x1600: "RPDO1 mapping parameter",
    0x1800: "TPDO1 communication parameter", 0x1A00: "TPDO1 mapping parameter",
    0x603F: "Error code", 0x6007: "Abort connection option code", 0x6040: "Controlword",
    0x6041: "Statusword", 0x6060: "Modes of operation", 0x6061: "Modes of operation display",
    0x6064: "Position actual value", 0x606C: "Velocity actual value", 0x6071: "Target torque",
    0x6072: "Max torque", 0x6076: "Motor rated torque", 0x6077: "Torque actual value",
    0x6502: "Supported drive modes",
}
# What TPDO1 and RPDO1 may carry (sub 0 of these objects), with the drive attribute behind each.
TX_MAPPABLE = {i: OBJECTS[(i, 0)][0] for i in (0x603F, 0x6041, 0x6061, 0x6064, 0x606C, 0x6077)}
RX_MAPPABLE = {i: OBJECTS[(i, 0)][0] for i in (OBJ_CONTROLWORD, OBJ_TARGET_TORQUE)}
_TX_ATTRS = {i: OBJECTS[(i, 0)][1] for i in TX_MAPPABLE}
_RX_ATTRS = {i: OBJECTS[(i, 0)][1] for i in RX_MAPPABLE}


def _values_of(names: tuple[str, ...]) -> Callable[[object], tuple]:
    """The mapped objects' values in mapping order, as a tuple, by one C call per frame (an
    attribute may be a property); attrgetter of one name returns the value itself."""
    get = attrgetter(*names)
    return get if len(names) > 1 else lambda drive: (get(drive),)


class Drive:
    """State and behaviour of one drive node; frames out go to `tx` as (node, cob_id, data)."""

    device_type = DEVICE_TYPE
    supported_modes = SUPPORTED_MODES
    consumer_entries = 1
    identity_entries = 4
    pdo_comm_entries = 2
    vendor_id = VENDOR_ID
    product_code = PRODUCT_CODE
    revision = REVISION

    def __init__(self, settings: DriveSettings, tx: list[tuple[int, int, bytes]]) -> None:
        self.settings = settings
        self.node = settings.node
        self.tx = tx
        ids = settings.ids
        self._tpdo_id = ids.tpdo1(self.node)
        self._emcy_id = ids.emcy(self.node)
        self._hb_id = ids.heartbeat(self.node)
        self._sdo_id = ids.sdo_response(self.node)
        sc = settings.scaling
        self.serial_number = self.node
        self.rated_torque_mnm = round(sc.rated_torque_nm * 1000.0)
        self._nm_per_unit = sc.direction * sc.nm_per_unit
        self.position = 0
        self.velocity = 0
        self.now_us = 0
        self.nmt = protocol.HB_BOOTUP
        self.tpdo = Pdo(self._tpdo_id, settings.tpdo1_map, TX_MAPPABLE, _TX_ATTRS, rx=False)
        self.rpdo = Pdo(ids.rpdo1(self.node), settings.rpdo1_map, RX_MAPPABLE, _RX_ATTRS, rx=True)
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
        self.torque_actual = 0
        self.torque_nm = 0.0
        self.limit_active = False
        self.error_code = 0
        self.error_register = 0
        self._rpdo: tuple[int, int] | None = None
        self._missed_syncs = 0

    def _reset_communication(self) -> None:
        """Power-on values of the 0x1000 area; heartbeat supervision restarts."""
        s = self.settings
        self.cycle_period_us = s.cycle_period_us
        self.producer_heartbeat_ms = s.producer_heartbeat_ms
        self.consumer_heartbeat = s.consumer_heartbeat
        self._master_hb_us: int | None = None
        self._next_hb_us = 0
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
        """Send the boot-up frame and enter pre-operational (power-on, after a reset)."""
        self.now_us = now_us
        self._rpdo = None
        self.nmt = protocol.HB_PRE_OPERATIONAL
        self.tx.append((self.node, self._hb_id, b"\x00"))
        self._next_hb_us = now_us + self.producer_heartbeat_ms * 1000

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
        new = {protocol.NMT_START: protocol.HB_OPERATIONAL, protocol.NMT_STOP: protocol.HB_STOPPED,
               protocol.NMT_PRE_OPERATIONAL: protocol.HB_PRE_OPERATIONAL}.get(command)
        if new is None or new == self.nmt:
            return
        if new != protocol.HB_OPERATIONAL:
            self._leave_operational()
        self.nmt = new
        self._send_heartbeat(now_us)

    def on_rpdo(self, data: bytes) -> bool:
        """Store RPDO1 for the next SYNC; False if it was malformed."""
        frame = self._rpdo_struct
        if self.nmt != protocol.HB_OPERATIONAL or frame is None:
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
        if (self.consumer_heartbeat >> 16) & 0x7F == node and self.consumer_heartbeat & 0xFFFF:
            self._master_hb_us = now_us

    def on_sync(self, now_us: int, position: int, velocity: int, heard: bool) -> None:
        """One drive cycle: a SYNC (`heard`), or a tick of its clock without one."""
        self.now_us = now_us
        self.position = position
        self.velocity = velocity
        operational = self.nmt == protocol.HB_OPERATIONAL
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
        last_hb = self._master_hb_us  # the master's heartbeat, once it has been heard
        if last_hb is not None and now_us - last_hb > (self.consumer_heartbeat & 0xFFFF) * 1000:
            self._master_hb_us = None  # supervision restarts with the next heartbeat
            self._comm_loss(protocol.EMCY_HEARTBEAT)
        self._update_torque()
        if operational and heard and self._tpdo_pack is not None:
            self._syncs_to_tpdo -= 1
            if not self._syncs_to_tpdo:
                self._syncs_to_tpdo = self.tpdo.type
                self.tx.append((self.node, self._tpdo_id, self._tpdo_pack(*self._tpdo_values(self))))
        ms = self.producer_heartbeat_ms
        if ms and now_us >= self._next_hb_us:
            self._send_heartbeat(now_us)

    def on_sdo(self, data: bytes) -> bool:
        """Serve one expedited SDO request; False if it was malformed."""
        if self.nmt not in (protocol.HB_PRE_OPERATIONAL, protocol.HB_OPERATIONAL):
            return True
        request = protocol.decode_sdo(data)
        if request is None:
            return False
        command, index, sub, payload = request
        if command == protocol.SDO_ABORT:
            return True
        ccs = command >> 5
        if ccs == 2:
            response = self._upload(index, sub)
        elif ccs == 1:
            response = self._download(command, index, sub, payload)
        else:
            response = protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_COMMAND)
        self.tx.append((self.node, self._sdo_id, response))
        return True

    def inject_fault(self, code: int) -> None:
        """An internal drive fault (e.g. 0x7120 motor): EMCY and fault, torque off."""
        self._emcy(code, ERR_GENERIC | ERR_PROFILE)
        self._enter_fault(code)

    # --- SDO server ----------------------------------------------------------------------

    def _upload(self, index: int, sub: int) -> bytes:
        entry = OBJECTS.get((index, sub))
        if entry is None:
            code = protocol.SDO_ABORT_NO_SUBINDEX if index in _INDICES else protocol.SDO_ABORT_NO_OBJECT
            return protocol.encode_sdo_abort(index, sub, code)
        kind, attr, _ = entry
        return protocol.encode_sdo_upload_response(index, sub, kind.pack(self.value_of(attr)))

    def value_of(self, attr: str) -> int:
        """The value behind one OBJECTS entry (a PDO parameter is "tpdo.cob", ...)."""
        pdo, _, field = attr.partition(".")
        return getattr(self, attr) if not field else getattr(self, pdo).get(field)

    def _download(self, command: int, index: int, sub: int, payload: bytes) -> bytes:
        entry = OBJECTS.get((index, sub))
        if entry is None:
            code = protocol.SDO_ABORT_NO_SUBINDEX if index in _INDICES else protocol.SDO_ABORT_NO_OBJECT
            return protocol.encode_sdo_abort(index, sub, code)
        kind, attr, writable = entry
        if not command & 0x02:  # segmented transfer: every object here fits in 4 bytes
            return protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_COMMAND)
        if not writable:
            return protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_READ_ONLY)
        if command & 0x01 and 4 - ((command >> 2) & 0x03) != kind.size:
            return protocol.encode_sdo_abort(index, sub, protocol.SDO_ABORT_LENGTH)
        code = self._write(attr, kind.unpack(payload[: kind.size])[0])
        if code:
            return protocol.encode_sdo_abort(index, sub, code)
        return protocol.encode_sdo_download_response(index, sub)

    def _write(self, attr: str, value: int) -> int:
        """Store one written object; returns an SDO abort code, 0 if accepted."""
        pdo, _, field = attr.partition(".")
        if field:
            code = getattr(self, pdo).set(field, value)
            self._remap()
            return code
        if attr == "controlword":
            self._set_controlword(value)
            self._update_torque()
        elif attr == "mode":
            if value != MODE_CST:
                return protocol.SDO_ABORT_VALUE_RANGE
            self.mode = value
        elif attr == "abort_connection_option":
            if not 1 <= value <= 3:
                return protocol.SDO_ABORT_VALUE_RANGE
            self.abort_connection_option = value
        elif attr == "max_torque":
            if value > 0x7FFF:
                return protocol.SDO_ABORT_VALUE_RANGE
            self.max_torque = value
        elif attr == "producer_heartbeat_ms":
            self.producer_heartbeat_ms = value
            self._next_hb_us = self.now_us + value * 1000
        elif attr == "consumer_heartbeat":
            if value >> 23:
                return protocol.SDO_ABORT_VALUE_RANGE
            self.consumer_heartbeat = value
            self._master_hb_us = None
        elif attr == "cycle_period_us":
            if value == 0:
                return protocol.SDO_ABORT_VALUE_RANGE
            self.cycle_period_us = value
        else:  # target_torque: acts from the next SYNC, like RPDO1
            self.target_torque = value
        return 0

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
            self._clear_error()  # fault reset also acknowledges errors that caused no fault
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
        self._emcy(code, ERR_GENERIC | ERR_COMMUNICATION)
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
        if self.nmt == protocol.HB_OPERATIONAL and self.state == OPERATION_ENABLED:
            self._comm_loss(EMCY_COMM)

    def _enter_fault(self, code: int) -> None:
        self.state = FAULT
        self.error_code = code
        self.target_torque = 0
        self._update_torque()

    def _clear_error(self) -> None:
        if self.error_register or self.error_code:
            self.error_code = 0
            self.error_register = 0
            self._emcy(protocol.EMCY_NO_ERROR, 0)

    def _emcy(self, code: int, register: int) -> None:
        self.error_register |= register
        if code:
            self.error_code = code
        if self.nmt != protocol.HB_STOPPED:  # CiA 301: no EMCY in stopped
            self.tx.append((self.node, self._emcy_id, protocol.encode_emcy(code, self.error_register)))

    def _send_heartbeat(self, now_us: int) -> None:
        self.tx.append((self.node, self._hb_id, bytes((self.nmt,))))
        self._next_hb_us = now_us + self.producer_heartbeat_ms * 1000
