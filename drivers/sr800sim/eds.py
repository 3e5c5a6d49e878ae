"""The EDS (CiA 306) of the emulated SR-800 drive, written from its object dictionary
(drivers/sr800sim/objects.py `OBJECTS`): one source, so the file a CANopen tool loads and the
drive that answers never disagree (tests/test_eds.py reads every object back over SDO).

Default values are a freshly powered-up drive's as configs/default.yaml commissions joint 1;
node-dependent ones are written as $NODEID expressions. Regenerate after changing either:
    python -m drivers.sr800sim.eds configs/sr800-drive.eds
"""

from __future__ import annotations

import sys
from pathlib import Path

import configs
from configs.schema import Config
from drivers.sr800sim.drive import Drive, DriveSettings
from drivers.sr800sim.objects import (
    OBJECT_NAMES,
    OBJECTS,
    PRODUCT_CODE,
    REVISION,
    RX_MAPPABLE,
    TX_MAPPABLE,
    VENDOR_ID,
    Entry,
)

SHIPPED = Path(configs.__file__).resolve().parent / "sr800-drive.eds"
# CiA 301 data type codes of the struct formats the dictionary uses.
DATA_TYPES = {"<b": 0x0002, "<h": 0x0003, "<i": 0x0004, "<B": 0x0005, "<H": 0x0006, "<I": 0x0007,
              "VISIBLE_STRING": 0x0009, "OCTET_STRING": 0x000A}
MANDATORY = (0x1000, 0x1001, 0x1018)
_SUB_NAMES = {0: "Highest sub-index supported"}
_CONST = {0x1000, 0x1008, 0x100A}  # never change: device type, name, software version
_NODE_RELATIVE = {(0x1018, 4), (0x1400, 1), (0x1800, 1)}  # serial number, PDO COB-IDs: base + node


def _value(drive: Drive, index: int, sub: int, entry: Entry) -> str:
    value = entry.read(drive)
    kind = entry.kind
    if (index, sub) in _NODE_RELATIVE:
        base = value - drive.node
        return f"$NODEID+0x{base:X}"
    if kind.format == "VISIBLE_STRING":
        return value.decode("ascii")
    if kind.format == "OCTET_STRING":
        return value.hex().upper()
    if kind.format in ("<b", "<h", "<i"):
        return str(value)
    return f"0x{value:0{kind.size * 2}X}"


def _access(index: int, writable: bool) -> str:
    if index in RX_MAPPABLE:
        return "rww"
    return "rw" if writable else ("const" if index in _CONST else "ro")


def _variable(drive: Drive, index: int, sub: int, name: str) -> list[str]:
    entry = OBJECTS[(index, sub)]
    mappable = sub == 0 and (index in TX_MAPPABLE or index in RX_MAPPABLE)
    return [f"ParameterName={name}", "ObjectType=0x7", f"DataType=0x{DATA_TYPES[entry.kind.format]:04X}",
            f"AccessType={_access(index, entry.write is not None)}",
            f"DefaultValue={_value(drive, index, sub, entry)}",
            f"PDOMapping={int(mappable)}"]


def eds_text(config: Config, joint: int = 0) -> str:
    """The EDS of the emulated drive of `joint` (0 or 1) as `config` commissions it."""
    settings = DriveSettings.commissioned(config.protocol, config.joints[joint], joint, config.loop.period_s,
                                          config.emulator)
    drive = Drive(settings, [])
    subs: dict[int, list[int]] = {}
    for index, sub in OBJECTS:
        subs.setdefault(index, []).append(sub)
    manufacturer = [i for i in sorted(subs) if 0x2000 <= i <= 0x5FFF]
    optional = [i for i in sorted(subs) if i not in MANDATORY and i not in manufacturer]
    lines = ["[FileInfo]", "FileName=sr800-drive.eds", "FileVersion=1", "FileRevision=0", "EDSVersion=4.0",
             "Description=Emulated SR-800 servo amplifier: CiA 402 cyclic synchronous torque (sr800-hil)",
             "CreatedBy=drivers/sr800sim/eds.py", "",
             "[DeviceInfo]", "VendorName=sr800-hil emulator", f"VendorNumber=0x{VENDOR_ID:08X}",
             "ProductName=SR-800 emulated servo amplifier", f"ProductNumber=0x{PRODUCT_CODE:08X}",
             f"RevisionNumber=0x{REVISION:08X}", "OrderCode=none",
             *(f"BaudRate_{k}={int(k == 1000)}" for k in (10, 20, 50, 125, 250, 500, 800, 1000)),
             "SimpleBootUpMaster=0", "SimpleBootUpSlave=1", "Granularity=8", "DynamicChannelsSupported=0",
             "GroupMessaging=0", "NrOfRXPDO=1", "NrOfTXPDO=1", "LSS_Supported=0", "",
             "[DummyUsage]", *(f"Dummy000{i}=0" for i in range(1, 8)), ""]
    for section, indices in (("MandatoryObjects", MANDATORY), ("OptionalObjects", optional),
                             ("ManufacturerObjects", manufacturer)):
        lines += [f"[{section}]", f"SupportedObjects={len(indices)}"]
        lines += [f"{n}=0x{index:04X}" for n, index in enumerate(indices, 1)] + [""]
    for index in sorted(subs):
        name = OBJECT_NAMES[index]
        if subs[index] == [0]:
            lines += [f"[{index:04X}]", *_variable(drive, index, 0, name), ""]
            continue
        kind = "0x8" if index == 0x1016 else "0x9"
        lines += [f"[{index:04X}]", f"ParameterName={name}", f"ObjectType={kind}",
                  f"SubNumber={len(subs[index])}", ""]
        for sub in subs[index]:
            sub_name = _SUB_NAMES.get(sub, f"{name} {sub}")
            lines += [f"[{index:04X}sub{sub}]", *_variable(drive, index, sub, sub_name), ""]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """Write the EDS of configs/default.yaml's drive to argv[0] (stdout without one)."""
    text = eds_text(configs.load())
    if argv:
        Path(argv[0]).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
