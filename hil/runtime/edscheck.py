"""`hil doctor --eds FILE`: can this drive, as its EDS or DCF (CiA 306) describes it, run
the bridge before it is ever powered? Every object the bring-up and the loop use must be
there with its data type and access, the PDOs must exist and hold the configured mapping
(`protocol.tpdo1_map`, `protocol.rpdo1_map`), and every object mapped must be mappable.

The file is read by drivers/dcffile.py (bounded: MAX_BYTES, MAX_SECTIONS, MAX_SUBS; anything
past is one line and exit 2). A DCF's values (ParameterValue) are checked too: against the
type, range and access its own sections give, and against what the config makes the bridge
write (drivers/dcf.py, the same check a run makes of protocol.dcf).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from configs import Config
from configs.build import short
from configs.pdo import split_entry
from drivers.dcffile import BITS as _BITS
from drivers.dcffile import READS, TYPE_NAMES, WRITES, Eds, read_text
from drivers.dcffile import to_int as _int


@dataclass(frozen=True)
class Need:
    """One object the bridge uses: its type, whether it writes it, and what to do without it."""

    index: int
    sub: int
    type: str
    write: bool
    what: str
    fix: str


_CST = "a CiA 402 drive with cyclic synchronous torque (mode 10) has it; check the firmware / profile"
NEEDS = (
    Need(0x1006, 0, "UNSIGNED32", True, "communication cycle period", "the drive must take the SYNC period"),
    Need(
        0x1016,
        1,
        "UNSIGNED32",
        True,
        "consumer heartbeat time",
        "without it a dead bridge leaves torque on: pick a drive with heartbeat consumer 0x1016",
    ),
    Need(
        0x1017, 0, "UNSIGNED16", True, "producer heartbeat time", "the bridge watches the drive's heartbeat"
    ),
    Need(0x6007, 0, "INTEGER16", True, "abort connection option code", _CST),
    Need(0x6040, 0, "UNSIGNED16", True, "controlword", _CST),
    Need(0x6041, 0, "UNSIGNED16", False, "statusword", _CST),
    Need(0x6060, 0, "INTEGER8", True, "modes of operation", _CST),
    Need(0x6061, 0, "INTEGER8", False, "modes of operation display", _CST),
    Need(0x6064, 0, "INTEGER32", False, "position actual value", _CST),
    Need(0x6071, 0, "INTEGER16", True, "target torque", _CST),
    Need(0x6072, 0, "UNSIGNED16", True, "max torque", _CST),
    Need(0x6076, 0, "UNSIGNED32", False, "motor rated torque", _CST),
    Need(0x6077, 0, "INTEGER16", False, "torque actual value", _CST),
)
_PDO_FIX = (
    "the bridge uses {pdo}: a drive without it needs another PDO number, which the bridge "
    "does not map; pick a drive (or firmware) with {pdo}"
)


def _pdo_needs(config: Config) -> list[Need]:
    """The PDO parameters the bring-up writes (or, with pdo_mapping=check, only reads)."""
    write = config.protocol.pdo_mapping == "write"
    needs = []
    for comm, mapping, pdo, entries in (
        (0x1400, 0x1600, "RPDO1", config.protocol.rpdo1_map),
        (0x1800, 0x1A00, "TPDO1", config.protocol.tpdo1_map),
    ):
        fix = _PDO_FIX.format(pdo=pdo)
        needs += [
            Need(comm, 1, "UNSIGNED32", write, f"{pdo} COB-ID", fix),
            Need(comm, 2, "UNSIGNED8", write, f"{pdo} transmission type", fix),
            Need(mapping, 0, "UNSIGNED8", write, f"{pdo} number of mapped objects", fix),
        ]
        needs += [
            Need(
                mapping,
                sub,
                "UNSIGNED32",
                write,
                f"{pdo} mapping entry {sub}",
                f"{pdo} must hold {len(entries)} entries (protocol.{pdo.lower()}_map)",
            )
            for sub in range(1, len(entries) + 1)
        ]
    return needs


def _check_need(eds: Eds, need: Need, mapped: str | None) -> tuple[str, str, str, str]:
    """(name, status, detail, fix) of one needed object; `mapped`: the PDO it must go in."""
    name = f"0x{need.index:04X}:{need.sub}"
    keys = eds.variable(need.index, need.sub)
    if keys is None:
        return name, "fail", f"{need.what}: missing", need.fix
    code = _int(keys.get("datatype"))
    type_name = TYPE_NAMES.get(code, f"type 0x{code:04X}" if code is not None else "no DataType")
    access = keys.get("accesstype", "").lower()
    problems = []
    if type_name != need.type:
        problems.append(f"{type_name}, the bridge needs {need.type}")
    if access not in (WRITES if need.write else READS):
        problems.append(f"access {access or 'unknown'}, the bridge {'writes' if need.write else 'reads'} it")
    if mapped and _int(keys.get("pdomapping"), 0) != 1:
        problems.append(f"not mappable, the bridge maps it into {mapped}")
    detail = f"{need.what}: {type_name} {access}" + (f", mappable into {mapped}" if mapped else "")
    if problems:
        return name, "fail", f"{need.what}: " + "; ".join(problems), need.fix
    return name, "ok", detail, ""


def _check_extra(eds: Eds, entry: int, pdo: str) -> tuple[str, str, str, str]:
    """An object the config maps besides the bridge's own: present, mappable, that long."""
    index, sub, bits = split_entry(entry)
    name, what = f"0x{index:04X}:{sub}", f"mapped entry 0x{entry:08X}"
    fix = f"remove 0x{entry:08X} from protocol.{pdo.lower()}_map, or give it the object's length"
    keys = eds.variable(index, sub)
    if keys is None:
        return name, "fail", f"{what}: missing", fix
    code = _int(keys.get("datatype"))
    if _BITS.get(code) != bits:
        return name, "fail", f"{what}: {TYPE_NAMES.get(code, 'type unknown')}, not {bits} bits", fix
    return _check_need(eds, Need(index, sub, TYPE_NAMES[code], False, what, fix), pdo)


def _check_values(eds: Eds, config: Config) -> list[tuple[str, str, str, str]]:
    """A DCF's ParameterValues: each of its object's type, within its range, writable, and
    not contradicting what the bridge writes (drivers/dcf.py's check of protocol.dcf)."""
    from drivers.dcf import bridge_objects, check_object

    nodes = config.protocol.nodes
    said = _int(eds.commissioning.get("nodeid"))
    joint = nodes.index(said) if said in nodes else 0
    bridge = bridge_objects(config, joint)
    results = []
    for (index, sub), keys in eds.objects.items():
        if "parametervalue" not in keys:
            continue
        name = f"0x{index:04X}:{sub}"
        try:
            check_object(keys, keys, index, sub, nodes[joint], bridge)
        except ValueError as err:
            results.append((name, "fail", f"DCF value: {str(err).replace('the EDS', 'this file')}",
                            "correct the ParameterValue, or remove it (and let the bridge write its own)"))
            continue
        type_name = TYPE_NAMES.get(_int(keys.get("datatype")), "?")
        results.append((name, "ok", f"DCF value {short(keys['parametervalue'])}: {type_name} "
                                    f"{keys.get('accesstype', '').lower()}, in range", ""))
    return results


def read_eds(path: str | Path) -> str:
    """The text of an EDS/DCF file, bounded (drivers/dcffile.py)."""
    return read_text(path, f"--eds {path}")


def check_eds(text: str, where: str, config: Config) -> list[tuple[str, str, str, str]]:
    """One (name, status, detail, fix) per object the bridge needs, then the mapped objects
    the config adds and whether the PDOs hold the mapping."""
    eds = Eds(text, f"--eds {where}")
    proto = config.protocol
    mapped_in = {split_entry(e)[0]: "TPDO1" for e in proto.tpdo1_map}
    mapped_in |= {split_entry(e)[0]: "RPDO1" for e in proto.rpdo1_map}
    results = [_check_need(eds, need, mapped_in.get(need.index)) for need in NEEDS]
    known = {need.index for need in NEEDS}
    for pdo, entries in (("TPDO1", proto.tpdo1_map), ("RPDO1", proto.rpdo1_map)):
        results += [_check_extra(eds, entry, pdo) for entry in entries if split_entry(entry)[0] not in known]
    results += [_check_need(eds, need, None) for need in _pdo_needs(config)]
    for pdo, key, count in (
        ("RPDO1", "nrofrxpdo", len(proto.rpdo1_map)),
        ("TPDO1", "nroftxpdo", len(proto.tpdo1_map)),
    ):
        n = _int(eds.device.get(key))
        ok = n is None or n >= 1
        results.append(
            (
                pdo,
                "ok" if ok else "fail",
                f"{key}={n if n is not None else 'unstated'}; mapping of {count} entries",
                "" if ok else _PDO_FIX.format(pdo=pdo),
            )
        )
    return results + _check_values(eds, config)
