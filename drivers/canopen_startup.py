"""Bringing the drives up and down (docs/design.md §6).

Up: NMT reset communication, boot-up seen (or a heartbeat, from a drive that sends none),
then in pre-operational over SDO: a first request asked again while a drive still
initialising does not answer, each drive's identity read (0x1018, 0x1008, 0x100A), its DCF's
objects written and read back (drivers/dcf.py), the bridge's own parameters (CST mode, cycle
period, heartbeats, comm-loss reaction, max torque, then the PDO mapping: written and read
back, or only read back); NMT start, heartbeats seen, then the CiA 402 enable sequence driven
by the controlword of the cyclic torque frame with zero torque. docs/robot.md §7 has the
drive quirks these steps allow for.
Down: zero torque for a few SYNCs, disable, NMT pre-operational.

Every bound is seconds on a clock, never a count of cycles (a cycle that waits out a long
receive window would stretch a count into hours): the waits without SYNC (boot-up, SDO) on
the monotonic clock, the cyclic steps on the clock they are given, the monotonic one on a
real bus, the SYNC count on an in-process emulator (whose drives live on it).
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from configs.schema import Config
from drivers import protocol
from drivers.canopen_master import DriveLink, SdoError, SdoTimeout
from drivers.cia402 import (
    CW_ENABLE_OPERATION,
    CW_SHUTDOWN,
    ENABLE,
    FAULT,
    FAULT_RESET,
    MODE_CST,
    SHUT_DOWN,
    Cia402State,
    state_name,
    state_of,
)
from drivers.identity import read_identity


class StartupError(RuntimeError):
    """The drives did not come up as asked; the message says which step and node."""


IdleCycle = Callable[[int], None]  # one SYNC cycle with zero torque and this controlword
Clock = Callable[[], float]        # seconds: what a cyclic step's deadline is counted on


def until(clock: Clock, timeout_s: float) -> Callable[[], bool]:
    """A deadline `timeout_s` from now on `clock`: the returned call says whether it passed."""
    end = clock() + timeout_s
    return lambda: clock() >= end


@dataclass(frozen=True)
class DriveParameters:
    """What the start-up writes to every drive besides its joint's max torque (config keys
    loop.period_s and protocol.*), and each drive's commissioning (its DCF's objects, in
    protocol.nodes' order)."""

    period_s: float                # 0x1006 communication cycle period
    producer_heartbeat_ms: int     # 0x1017
    consumer_heartbeat_ms: int     # 0x1016:1, watching the master's heartbeat
    abort_connection_option: int   # 0x6007: the reaction to a lost master
    pdo_mapping: str = "write"     # "write": map the PDOs and read back; "check": only read back
    tpdo1_map: tuple[int, ...] = protocol.TPDO1_LAYOUT  # 0x1A00 entries
    rpdo1_map: tuple[int, ...] = protocol.RPDO1_LAYOUT  # 0x1600 entries
    commission: tuple[tuple[Commission, ...], ...] = ((), ())

    @classmethod
    def from_config(cls, config: Config,
                    commission: tuple[tuple[Commission, ...], ...] = ((), ())) -> DriveParameters:
        proto = config.protocol
        return cls(period_s=config.loop.period_s, producer_heartbeat_ms=proto.producer_heartbeat_ms,
                   consumer_heartbeat_ms=proto.consumer_heartbeat_ms,
                   abort_connection_option=proto.abort_connection_option,
                   pdo_mapping=proto.pdo_mapping, tpdo1_map=proto.tpdo1_map, rpdo1_map=proto.rpdo1_map,
                   commission=commission)


@dataclass(frozen=True)
class Commission:
    """One object a DCF sets: written by SDO at bring-up and read back (drivers/dcf.py)."""

    index: int
    sub: int
    value: bytes
    where: str       # the DCF it came from, for messages

    @property
    def name(self) -> str:
        return f"0x{self.index:04X}:{self.sub}"


@dataclass(frozen=True)
class Write:
    """One parameter the bridge writes to a drive: its object, type, value and config key."""

    index: int
    sub: int
    kind: struct.Struct
    value: int
    key: str

    def data(self) -> bytes:
        return self.kind.pack(self.value)


_I8, _I16, _U16, _U32 = struct.Struct("<b"), struct.Struct("<h"), struct.Struct("<H"), struct.Struct("<I")


def parameter_writes(ids: protocol.ProtocolIds, joint: protocol.JointScaling,
                     params: DriveParameters) -> list[Write]:
    """The bridge's own parameters of one drive, in the order it writes them (before the PDOs)."""
    return [Write(0x6060, 0, _I8, MODE_CST, "CST: the one mode the bridge runs"),
            Write(0x1006, 0, _U32, round(params.period_s * 1e6), "loop.period_s"),
            Write(0x1017, 0, _U16, params.producer_heartbeat_ms, "protocol.producer_heartbeat_ms"),
            Write(0x1016, 1, _U32, (ids.master_node_id << 16) | params.consumer_heartbeat_ms,
                  "protocol.consumer_heartbeat_ms, protocol.master_node_id"),
            Write(0x6007, 0, _I16, params.abort_connection_option, "protocol.abort_connection_option"),
            Write(0x6072, 0, _U16, joint.max_torque_permille, "joints[].max_torque_permille")]


SDO_RETRY_S = 0.1  # how long the first SDO to a drive waits before it is asked again


def configure_drives(link: DriveLink, joints: Sequence[protocol.JointScaling], params: DriveParameters,
                     timeout_s: float) -> list[tuple[str, str]]:
    """Reset communication, wait for boot-up, read each drive's identity (kept in
    link.drives[i].identity), write its DCF's objects, then the drive parameters; returns
    notes for the log as (event kind, text). The boot-up and then the whole SDO configuration
    each get `timeout_s` of monotonic time."""
    before = [d.bootups for d in link.drives]
    await_bootup(link, timeout_s)
    notes = []
    deadline = time.monotonic() + timeout_s
    for i, d in enumerate(link.drives):
        joint = joints[i]
        try:
            link.sdo_deadline = deadline  # every transfer shares the one bound
            first_answer(link, i, deadline, timeout_s)
            d.identity = read_identity(link, i)
            commission(link, i, params.commission[i] if i < len(params.commission) else ())
            for write in parameter_writes(link.ids, joint, params):
                link.sdo_download(i, write.index, write.sub, write.data())
            mode = struct.unpack("<b", link.sdo_upload(i, 0x6061, 0)[:1])[0]
            rated_mnm = struct.unpack("<I", link.sdo_upload(i, 0x6076, 0).ljust(4, b"\0"))[0]
            map_pdos(link, i, params)
        except SdoError as err:
            raise StartupError(str(err)) from None
        finally:
            link.sdo_deadline = None
        if mode != MODE_CST:
            raise StartupError(f"node {d.node}: mode of operation display is {mode}, not 10 (CST)")
        rated_cfg = joint.rated_torque_nm * 1000.0
        if rated_mnm and abs(rated_mnm - rated_cfg) > 0.5:
            notes.append(("config_mismatch",
                          f"node {d.node}: drive reports rated torque {rated_mnm / 1000:.3f} N·m, "
                          f"config says {rated_cfg / 1000:.3f} N·m (config is used for scaling)"))
    notes += [("warning", f"node {d.node}: sent no boot-up after NMT reset communication; "
                          "its heartbeat was taken instead")
              for d, b in zip(link.drives, before, strict=True) if d.bootups == b]
    return notes


def await_bootup(link: DriveLink, timeout_s: float) -> None:
    """NMT reset communication, then every drive heard from within `timeout_s`: its boot-up,
    or its heartbeat from a drive that sends no boot-up (one powered on before the bridge that
    announces itself only at power-on). Each is counted per frame: a drive's heartbeat may
    follow its boot-up before the other drive's boot-up is in. A drive whose heartbeat says
    it is operational or stopped (it ignored the reset) is sent to pre-operational."""
    heard = [d.heartbeats for d in link.drives]
    link.send_nmt(protocol.NMT_RESET_COMMUNICATION)
    if not link.wait_for(lambda: all(d.heartbeats > h for d, h in zip(link.drives, heard, strict=True)),
                         timeout_s):
        missing = [d.node for d, h in zip(link.drives, heard, strict=True) if d.heartbeats == h]
        raise StartupError(f"no boot-up frame from node(s) {missing} after NMT reset communication "
                           f"within {timeout_s:g} s, nor a heartbeat")
    for d in link.drives:
        if d.heartbeat_state in (protocol.HB_OPERATIONAL, protocol.HB_STOPPED):
            link.send_nmt(protocol.NMT_PRE_OPERATIONAL, d.node)


def first_answer(link: DriveLink, i: int, deadline: float, timeout_s: float) -> None:
    """The drive's first SDO (an upload of 0x1018:1, the one object CiA 301 makes every device
    have), asked again every SDO_RETRY_S while it gets no answer, until the monotonic
    `deadline`: after a reset a drive may take time before it serves SDO (CiA 301 bounds
    none), and one that never does is named."""
    while True:
        try:
            link.sdo_upload(i, 0x1018, 1, timeout_s=min(SDO_RETRY_S, deadline - time.monotonic()))
            return
        except SdoTimeout:
            if time.monotonic() >= deadline:
                raise SdoTimeout(f"node {link.drives[i].node}: no SDO response within {timeout_s:g} s "
                                 f"of NMT reset communication (asked every {SDO_RETRY_S:g} s)") from None


def commission(link: DriveLink, i: int, objects: Sequence[Commission]) -> None:
    """Write a DCF's objects to drive i in their order and read each back: a refusal or a
    value that does not read back stops the bring-up, naming the node, object and abort code."""
    node = link.drives[i].node
    for obj in objects:
        try:
            link.sdo_download(i, obj.index, obj.sub, obj.value)
            got = link.sdo_upload(i, obj.index, obj.sub)
        except SdoError as err:
            code = "no answer" if err.code is None else protocol.abort_text(err.code)
            raise StartupError(f"node {node}: DCF {obj.where}: object {obj.name} refused: {code}") from None
        # an expedited answer without its size carries 4 bytes: the value and padding
        padded = len(got) == protocol.SDO_EXPEDITED_MAX > len(obj.value)
        if got != obj.value and not (padded and got[:len(obj.value)] == obj.value):
            raise StartupError(f"node {node}: DCF {obj.where}: object {obj.name} wrote "
                               f"0x{obj.value.hex().upper()}, reads back 0x{got.hex().upper()}")


def start_operation(link: DriveLink, idle: IdleCycle, timeout_s: float, clock: Clock) -> None:
    """NMT start, then SYNC cycles until the heartbeats say operational, for at most
    `timeout_s` on `clock`."""
    link.send_nmt(protocol.NMT_START)
    passed = until(clock, timeout_s)
    while True:
        idle(CW_SHUTDOWN)
        if all(d.heartbeat_state == protocol.HB_OPERATIONAL for d in link.drives):
            return
        if passed():
            break
    missing = [d.node for d in link.drives if d.heartbeat_state != protocol.HB_OPERATIONAL]
    raise StartupError(f"node(s) {missing} did not report operational within {timeout_s:g} s of NMT start")


def _step(link: DriveLink, idle: IdleCycle, controlword: int, state: Cia402State, timeout_s: float,
          clock: Clock) -> None:
    passed = until(clock, timeout_s)
    while True:
        idle(controlword)
        if all(d.fresh and state_of(d.statusword) is state for d in link.drives):
            return
        if passed():
            break
    states = ", ".join(f"node {d.node}: {state_name(d.statusword)}" for d in link.drives)
    raise StartupError(f"drives did not reach '{state.label}' within {timeout_s:g} s ({states})")


def enable_drives(link: DriveLink, idle: IdleCycle, timeout_s: float, clock: Clock,
                  operation: bool = True) -> None:
    """CiA 402: fault reset if needed, then drivers.cia402.ENABLE (shutdown, switch on, enable
    operation; the last not with torque off), each state reached within `timeout_s` on `clock`."""
    idle(CW_SHUTDOWN)
    if any(state_of(d.statusword) is FAULT for d in link.drives):
        for controlword in FAULT_RESET:
            idle(controlword)
    for controlword, state in ENABLE if operation else ENABLE[:-1]:
        _step(link, idle, controlword, state, timeout_s, clock)


def shut_down(link: DriveLink, idle: IdleCycle, holding: int = CW_ENABLE_OPERATION) -> None:
    """Zero torque applied (one SYNC after it was sent, still in the `holding` state), then
    drivers.cia402.SHUT_DOWN (drives disabled), NMT pre-operational."""
    for controlword in (holding, *SHUT_DOWN):
        idle(controlword)
    link.send_nmt(protocol.NMT_PRE_OPERATIONAL)


_Pdo = tuple[int, int, int, tuple[int, ...], str]


def _pdos(ids: protocol.ProtocolIds, node: int, params: DriveParameters) -> tuple[_Pdo, _Pdo]:
    """(communication index, mapping index, COB-ID, entries, config key) of RPDO1 and TPDO1."""
    return ((0x1400, 0x1600, ids.rpdo1(node), params.rpdo1_map, "protocol.rpdo1_map"),
            (0x1800, 0x1A00, ids.tpdo1(node), params.tpdo1_map, "protocol.tpdo1_map"))


def pdo_objects(ids: protocol.ProtocolIds, node: int, params: DriveParameters) -> list[Write]:
    """Every PDO object as the bring-up leaves it (what it writes, or with `check` expects)."""
    return [w for pdo in _pdos(ids, node, params) for w in _pdo_objects(*pdo)]


def _pdo_objects(comm: int, mapping: int, cob: int, entries: tuple[int, ...], key: str) -> list[Write]:
    """One PDO's objects: the COB-ID valid, every SYNC, the count and the entries."""
    u8 = struct.Struct("<B")
    return [Write(comm, 1, _U32, cob, "COB-ID, PDO valid"),
            Write(comm, 2, u8, protocol.PDO_SYNC_EVERY, "every SYNC"),
            Write(mapping, 0, u8, len(entries), f"{len(entries)} entries, {key}"),
            *(Write(mapping, sub, _U32, e, f"{key}[{sub - 1}]") for sub, e in enumerate(entries, 1))]


def map_pdos(link: DriveLink, i: int, params: DriveParameters) -> None:
    """CiA 301's mapping sequence for RPDO1 and TPDO1 (unless only checking), then every
    object read back: a drive that kept anything else stops the bring-up, naming it."""
    node = link.drives[i].node
    u8, u32 = struct.Struct("<B").pack, _U32.pack
    write = params.pdo_mapping == "write"
    for pdo in _pdos(link.ids, node, params):
        comm, mapping, cob, entries, _ = pdo
        if write:
            link.sdo_download(i, comm, 1, u32(cob | protocol.PDO_INVALID))  # the PDO stops existing
            link.sdo_download(i, comm, 2, u8(protocol.PDO_SYNC_EVERY))
            try:
                link.sdo_download(i, mapping, 0, u8(0))
            except SdoError as err:  # the first write a drive with a fixed mapping refuses
                raise StartupError(f"{err}: {_fixed_mapping_hint(link, i)}") from None
            for sub, entry in enumerate(entries, 1):
                link.sdo_download(i, mapping, sub, u32(entry))
            link.sdo_download(i, mapping, 0, u8(len(entries)))
            link.sdo_download(i, comm, 1, u32(cob))
        for want in _pdo_objects(*pdo):
            got = int.from_bytes(link.sdo_upload(i, want.index, want.sub), "little")
            if want.index == comm and want.sub == 1:
                got &= ~protocol.PDO_NO_RTR
            if got != want.value:
                fix = ("the drive did not keep what was written" if write else
                       "map the drive, or set protocol.pdo_mapping=write")
                raise StartupError(f"node {node}: PDO object 0x{want.index:04X}:{want.sub} reads 0x{got:X}, "
                                   f"expected 0x{want.value:X} ({want.key}): {fix}")


FIXED_MAPPING = "the drive's PDO mapping cannot be written"


def _fixed_mapping_hint(link: DriveLink, i: int) -> str:
    """What to do about a drive that refuses to be mapped: take its mapping as it is, read
    from it, in the config items (--set form) that say so."""
    items = ["protocol.pdo_mapping=check"]
    try:
        for mapping, key in ((0x1A00, "tpdo1_map"), (0x1600, "rpdo1_map")):
            count = int.from_bytes(link.sdo_upload(i, mapping, 0), "little")
            entries = [int.from_bytes(link.sdo_upload(i, mapping, sub), "little")
                       for sub in range(1, count + 1)]
            items.append(f"protocol.{key}=[{','.join(f'0x{e:08X}' for e in entries)}]")
    except SdoError:
        return f"{FIXED_MAPPING}: map it with its vendor's tool, then set {items[0]}"
    return f"{FIXED_MAPPING}: to use it as it is, set " + " ".join(items)
