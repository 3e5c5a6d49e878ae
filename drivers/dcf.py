"""Commissioning from a DCF (CiA 306), config key `protocol.dcf`: one file per node, whose
objects with a ParameterValue the bring-up writes by SDO in the file's order and reads back
(drivers/canopen_startup.py `commission`).

Everything is checked before anything is sent, each problem one ConfigError line (exit 2):
the file (a regular, bounded INI file, read strictly: a section or key given twice is an
error), each object against the drive's EDS (configs/sr800-drive.eds: there, writable, its
value of its type and within its range) and against the bridge: the objects the bring-up
writes itself (drivers/canopen_startup.py `parameter_writes`, `pdo_objects`, and every
other sub of those indices and of the PDO parameters 0x1400-0x1BFF) may only hold what the
bridge writes, and are then left to the bridge (written once, in its own order).
"""

from __future__ import annotations

import re
from pathlib import Path

import configs
from configs import Config, ConfigError
from configs.build import short
from drivers.canopen_master import SDO_MAX_UPLOAD
from drivers.canopen_startup import Commission, DriveParameters, Write, parameter_writes, pdo_objects
from drivers.dcffile import BITS, SIGNED, TYPE_NAMES, WRITES, Eds, read_text, to_int
from drivers.protocol import JointScaling, ProtocolIds

SHIPPED_EDS = Path(configs.__file__).resolve().parent / "sr800-drive.eds"
MAX_PATH = 4096                          # a path longer than PATH_MAX is named in part
PDO_PARAMETERS = range(0x1400, 0x1C00)   # RPDO/TPDO communication and mapping objects
_NODEID = re.compile(r"\+?\$NODEID\+?", re.IGNORECASE)

Commissioning = tuple[tuple[Commission, ...], ...]


def bridge_objects(config: Config, joint: int) -> dict[tuple[int, int], Write]:
    """What the bring-up writes to the drive of `joint` (or, pdo_mapping=check, expects)."""
    ids = ProtocolIds.from_config(config.protocol)
    params = DriveParameters.from_config(config)
    writes = parameter_writes(ids, JointScaling.from_config(config.joints[joint]), params)
    writes += pdo_objects(ids, ids.nodes[joint], params)
    return {(w.index, w.sub): w for w in writes}


def _integer(text: str | None, node: int) -> int | None:
    """An integer as CiA 306 writes one (0x.., decimal, $NODEID+..), None if it is none."""
    if text is None:
        return None
    plain = text.replace(" ", "")
    relative = "$NODEID" in plain.upper()
    plain = _NODEID.sub("", plain) if relative else plain
    try:
        return (int(plain, 0) if plain else 0) + (node if relative else 0)
    except ValueError:
        return None


def encode_value(keys: dict[str, str], text: str, node: int) -> bytes:
    """ParameterValue `text` of an object described by `keys` (DataType, LowLimit, HighLimit)
    as the bytes SDO carries; ValueError saying what is wrong with it."""
    code = to_int(keys.get("datatype"))
    if code in BITS:
        value = _integer(text, node)
        if value is None:
            raise ValueError(f"ParameterValue={short(text)}: not an integer ({TYPE_NAMES[code]})")
        bits = BITS[code]
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if code in SIGNED else (0, (1 << bits) - 1)
        low, high = _integer(keys.get("lowlimit"), node), _integer(keys.get("highlimit"), node)
        lo, hi = max(lo, low) if low is not None else lo, min(hi, high) if high is not None else hi
        if not lo <= value <= hi:
            raise ValueError(f"ParameterValue={short(text)}: out of range {lo}..{hi} ({TYPE_NAMES[code]})")
        return value.to_bytes(bits // 8, "little", signed=code in SIGNED)
    if code == 0x0009:
        if not (text.isascii() and text.isprintable()):
            raise ValueError(f"ParameterValue={short(text)}: not printable ASCII (VISIBLE_STRING)")
        value = text.encode("ascii")
    elif code == 0x000A:
        try:
            value = bytes.fromhex(text)
        except ValueError:
            raise ValueError(f"ParameterValue={short(text)}: not hex bytes (OCTET_STRING)") from None
    else:
        named = f"0x{code:04X}" if code is not None else "none"
        raise ValueError(f"data type {named}: the bridge writes integers and strings only")
    if len(value) > SDO_MAX_UPLOAD:
        raise ValueError(f"ParameterValue: {len(value)} bytes, more than {SDO_MAX_UPLOAD}")
    return value


def check_object(eds_keys: dict[str, str] | None, keys: dict[str, str], index: int, sub: int, node: int,
                 bridge: dict[tuple[int, int], Write]) -> bytes | None:
    """The bytes a DCF's object (its section's `keys`) writes, None if the bridge writes that
    very value itself; ValueError naming the problem (not in the EDS, read-only, type, range,
    contradicting the config)."""
    if eds_keys is None:
        raise ValueError("is not in the drive's EDS")
    access = eds_keys.get("accesstype", "").lower()
    if access not in WRITES:
        raise ValueError(f"is read-only (AccessType={access or 'unstated'} in the EDS)")
    code, own = to_int(eds_keys.get("datatype")), to_int(keys.get("datatype"))
    if own is not None and own != code:
        raise ValueError(f"has DataType 0x{own:04X}, the EDS says "
                         f"{TYPE_NAMES.get(code, 'another') if code is not None else 'none'}")
    text = keys["parametervalue"]
    value = encode_value(eds_keys, text, node)
    ours = bridge.get((index, sub))
    if ours is not None:
        if value != ours.data():
            raise ValueError(f"ParameterValue={short(text)} contradicts the config: the bridge writes "
                             f"0x{ours.value:X} ({ours.key})")
        return None
    if index in PDO_PARAMETERS or any(index == i for i, _ in bridge):
        raise ValueError(f"is configured by the bridge (0x{index:04X}: heartbeats, 0x6007, PDOs, what "
                         "bring-up writes): a DCF may only repeat the values the bridge writes")
    return value


def load_dcf(path: str, config: Config, joint: int, eds: Eds) -> tuple[Commission, ...]:
    """The objects one node's DCF writes, in its order, every one checked (ConfigError)."""
    where = f"config key protocol.dcf[{joint}] ({path if len(path) <= MAX_PATH else short(path)})"
    dcf = Eds(read_text(path, where), where, strict=True)
    node = config.protocol.nodes[joint]
    said = _integer(dcf.commissioning.get("nodeid"), node)
    if said is not None and said != node:
        raise ConfigError(f"{where}: the DCF of node {said} ([DeviceComissioning] NodeID), "
                          f"protocol.nodes[{joint}] is {node}")
    bridge = bridge_objects(config, joint)
    objects = []
    for (index, sub), keys in dcf.objects.items():
        if "parametervalue" not in keys:
            continue
        try:
            value = check_object(eds.variable(index, sub), keys, index, sub, node, bridge)
        except ValueError as err:
            raise ConfigError(f"{where}: object 0x{index:04X}:{sub} {err}") from None
        if value is not None:
            objects.append(Commission(index, sub, value, str(path)))
    return tuple(objects)


def commissioning(config: Config) -> Commissioning:
    """Each node's DCF objects (an empty tuple for a null `protocol.dcf` entry)."""
    paths = config.protocol.dcf
    if not any(paths):
        return tuple(() for _ in paths)
    eds = Eds(read_text(SHIPPED_EDS, str(SHIPPED_EDS)), str(SHIPPED_EDS))
    return tuple(() if path is None else load_dcf(path, config, j, eds) for j, path in enumerate(paths))
