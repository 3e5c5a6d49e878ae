"""The DBC of the configured protocol (docs/design.md §3): every frame the bridge and its
drives exchange, for cantools, SavvyCAN or Vector tools. Written from the config — ids, the
PDO mapping (`protocol.tpdo1_map`, `protocol.rpdo1_map`), each joint's scaling — so it follows
a change of `joints[]`; configs/sr800.dbc is this module's output for configs/default.yaml
(tests/test_dbc.py checks both that and the codec).

    python -m drivers.dbcgen [--config FILE] [--set KEY=VALUE]... [--out PATH]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import configs
from configs import Config
from configs.pdo import (
    OBJ_CONTROLWORD,
    OBJ_POSITION_ACTUAL,
    OBJ_STATUSWORD,
    OBJ_TARGET_TORQUE,
    OBJ_TORQUE_ACTUAL,
    split_entry,
)
from drivers.genfile import emit
from drivers.protocol import JointScaling, ProtocolIds

SHIPPED = Path(configs.__file__).resolve().parent / "sr800.dbc"
_SIGNALS = {
    OBJ_STATUSWORD: "Statusword",
    OBJ_POSITION_ACTUAL: "PositionActual",
    OBJ_TORQUE_ACTUAL: "TorqueActual",
    OBJ_CONTROLWORD: "Controlword",
    OBJ_TARGET_TORQUE: "TargetTorque",
}
_SIGNED = {OBJ_POSITION_ACTUAL, OBJ_TORQUE_ACTUAL, OBJ_TARGET_TORQUE}
_STATES = '0 "BootUp" 4 "Stopped" 5 "Operational" 127 "PreOperational"'
_EMCY = '0 "ErrorReset" 28960 "MotorFault" 33024 "Communication" 33072 "HeartbeatLost" 33360 "RpdoTimeout"'
_CONTROLWORDS = (
    '0 "DisableVoltage" 2 "QuickStop" 6 "Shutdown" 7 "SwitchOn" 15 "EnableOperation" 128 "FaultReset"'
)
_STATUSWORD = (
    "CiA 402 0x6041. State = statusword & 0x6F (0x4F): 0x40 switch on disabled, 0x21 ready to "
    "switch on, 0x23 switched on, 0x27 operation enabled, 0x07 quick stop active, 0x08 fault. "
    "Bit 11 torque limited, bit 12 following the CST target."
)


def _signal(
    name: str,
    start: int,
    bits: int,
    signed: bool,
    scale: tuple[float, float, float, float],
    unit: str,
    receivers: str,
) -> str:
    factor, offset, low, high = (_num(x) for x in scale)
    sign = "-" if signed else "+"
    return f' SG_ {name} : {start}|{bits}@1{sign} ({factor},{offset}) [{low}|{high}] "{unit}" {receivers}'


def _num(x: float) -> str:
    """A DBC number: whole ones as integers, others to full precision."""
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def _raw(bits: int, signed: bool) -> tuple[float, float, float, float]:
    if signed:
        return 1, 0, -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
    return 1, 0, 0, 2**bits - 1


def _physical(sc: JointScaling, index: int) -> tuple[tuple[float, float, float, float], str]:
    """(factor, offset, min, max) and unit of a scaled signal, else the raw range."""
    if index == OBJ_POSITION_ACTUAL:
        factor = sc.direction * sc.rad_per_count
        ends = sorted(factor * (c - sc.zero_offset_counts) for c in (-(2**31), 2**31 - 1))
        return (factor, -factor * sc.zero_offset_counts, ends[0], ends[1]), "rad"
    factor = sc.direction * sc.nm_per_unit
    return (factor, 0.0, -sc.max_torque_nm, sc.max_torque_nm), "N.m"


def _pdo(
    name: str, cob: int, entries: tuple[int, ...], suffix: str, sender: str, receivers: str, sc: JointScaling
) -> list[str]:
    length = sum(split_entry(e)[2] for e in entries) // 8
    lines = [f"BO_ {cob} {name}_{suffix}: {length} {sender}"]
    start = 0
    for entry in entries:
        index, sub, bits = split_entry(entry)
        signal = _SIGNALS.get(index, f"Object{index:04X}sub{sub}")
        signed = index in _SIGNED
        if index in (OBJ_POSITION_ACTUAL, OBJ_TORQUE_ACTUAL, OBJ_TARGET_TORQUE):
            scale, unit = _physical(sc, index)
        else:
            scale, unit = _raw(bits, signed), ""
        lines.append(_signal(f"{signal}_{suffix}", start, bits, signed, scale, unit, receivers))
        start += bits
    return lines


def _u(name: str, start: int, bits: int, high: int, receivers: str) -> str:
    return _signal(name, start, bits, False, (1, 0, 0, high), "", receivers)


def dbc_text(config: Config) -> str:
    """The DBC for this config's ids, mapping and joints."""
    ids = ProtocolIds.from_config(config.protocol)
    proto = config.protocol
    drives = [f"Drive_J{j + 1}" for j in range(2)]
    all_drives = ",".join(drives)
    out = [
        'VERSION "SR-800 CiA 402 CST profile 1"',
        "",
        "NS_ :",
        "\tCM_",
        "\tBA_DEF_",
        "\tBA_",
        "\tBA_DEF_DEF_",
        "\tVAL_",
        "",
        "BS_:",
        "",
        f"BU_: Master {' '.join(drives)}",
        "",
        "",
        f"BO_ {ids.nmt_id} NMT: 2 Master",
        _u("NMT_Command", 0, 8, 255, all_drives),
        _u("NMT_Node", 8, 8, 127, all_drives),
        "",
        f"BO_ {ids.sync_id} SYNC: 1 Master",
        _signal("SYNC_Counter", 0, 8, False, (1, 0, 1, 240), "", all_drives),
        "",
    ]
    comments, cycle_ids, values = [], [ids.sync_id], []
    for j, node in enumerate(ids.nodes):
        s, drive = f"J{j + 1}", drives[j]
        sc = JointScaling.from_config(config.joints[j])
        joint = config.joints[j]
        out += [
            f"BO_ {ids.emcy(node)} EMCY_{s}: 8 {drive}",
            _u(f"ErrorCode_{s}", 0, 16, 65535, "Master"),
            _u(f"ErrorRegister_{s}", 16, 8, 255, "Master"),
            _u(f"Vendor_{s}", 24, 40, 2**40 - 1, "Master"),
            "",
        ]
        out += _pdo("TPDO1", ids.tpdo1(node), proto.tpdo1_map, s, drive, "Master", sc) + [""]
        out += _pdo("RPDO1", ids.rpdo1(node), proto.rpdo1_map, s, "Master", drive, sc) + [""]
        for kind, cob, sender, receiver, short in (
            ("SDO_Resp", ids.sdo_response(node), drive, "Master", "SDORsp"),
            ("SDO_Req", ids.sdo_request(node), "Master", drive, "SDOReq"),
        ):
            out += [
                f"BO_ {cob} {kind}_{s}: 8 {sender}",
                _u(f"{short}_Command_{s}", 0, 8, 255, receiver),
                _u(f"{short}_Index_{s}", 8, 16, 65535, receiver),
                _u(f"{short}_Subindex_{s}", 24, 8, 255, receiver),
                _u(f"{short}_Data_{s}", 32, 32, 2**32 - 1, receiver),
                "",
            ]
        out += [
            f"BO_ {ids.heartbeat(node)} Heartbeat_{s}: 1 {drive}",
            _u(f"NMT_State_{s}", 0, 8, 127, "Master"),
            "",
        ]
        rated = f"{joint.rated_torque_nm:g} N.m assumed for joint {j + 1}"
        tp, rp = ids.tpdo1(node), ids.rpdo1(node)
        comments += [
            f'CM_ BO_ {ids.emcy(node)} "EMCY of joint {j + 1}: 0x8250 RPDO timeout, 0x8130 heartbeat lost, '
            '0x8100 PDO traffic ended, 0x7120 drive fault, 0x0000 error reset.";',
            f'CM_ BO_ {tp} "Encoder frame of joint {j + 1}, sent on every SYNC: as mapped by '
            'protocol.tpdo1_map (0x1A00).";',
            f'CM_ SG_ {tp} Statusword_{s} "{_STATUSWORD}";',
            f'CM_ SG_ {tp} PositionActual_{s} "Raw value: encoder counts 0x6064. rad = counts x 2 pi / '
            f"({joint.counts_per_rev} counts/rev x {joint.gear_ratio:g}:1 gear), "
            f"direction {joint.direction}, "
            f'zero at {joint.zero_offset_counts} counts (joints[{j}] of the config).";',
            f'CM_ SG_ {tp} TorqueActual_{s} "Raw value 0x6077: 0.1 % of rated torque ({rated}), '
            'after saturation at 0x6072.";',
            f'CM_ BO_ {rp} "Torque frame of joint {j + 1}: as mapped by protocol.rpdo1_map (0x1600), '
            'applied from the next SYNC on.";',
            f'CM_ SG_ {rp} TargetTorque_{s} "Raw value 0x6071: 0.1 % of rated torque ({rated}); the '
            f'drive saturates it at 0x6072 ({joint.max_torque_permille / 10:g} %).";',
            f'CM_ BO_ {ids.sdo_response(node)} "SDO response of joint {j + 1} (CiA 301), as an initiate '
            'or expedited frame; a segment (command bits 5-7 zero) carries 7 bytes after its command '
            'instead; an abort (command 0x80) carries its abort code in Data.";',
            f'CM_ BO_ {ids.sdo_request(node)} "SDO request of joint {j + 1} (CiA 301), as an initiate or '
            'expedited frame; a download segment (command bits 5-7 zero) carries 7 bytes after its '
            'command instead; an abort (command 0x80) carries its abort code in Data.";',
            f'CM_ BO_ {ids.heartbeat(node)} "Heartbeat of joint {j + 1} every 0x1017 ms '
            f'({proto.producer_heartbeat_ms} by default), also right after each NMT state change.";',
        ]
        cycle_ids += [ids.tpdo1(node), ids.rpdo1(node)]
        values += [
            f"VAL_ {ids.emcy(node)} ErrorCode_{s} {_EMCY} ;",
            f"VAL_ {rp} Controlword_{s} {_CONTROLWORDS} ;",
            f"VAL_ {ids.heartbeat(node)} NMT_State_{s} {_STATES} ;",
        ]
    master_hb = ids.master_heartbeat
    out += [f"BO_ {master_hb} Heartbeat_Master: 1 Master", _u("NMT_State_Master", 0, 8, 127, all_drives), ""]
    period_ms = config.loop.period_s * 1e3
    out += [
        'CM_ "SR-800 HIL bridge: CiA 301/402 cyclic synchronous torque profile of docs/design.md '
        f"section 3 (nodes {ids.nodes[0]} and {ids.nodes[1]}, master {proto.master_node_id}). "
        "Generated from the config "
        'by drivers/dbcgen.py; checked against drivers/protocol.py by tests/test_dbc.py.";',
        f'CM_ BO_ {ids.nmt_id} "CiA 301 NMT: command, node id (0 = all nodes).";',
        f'CM_ BO_ {ids.sync_id} "SYNC with the CiA 301 counter 1..240 (drives also accept SYNC with '
        f'no data). One SYNC starts one {period_ms:g} ms cycle.";',
        *comments,
        f"CM_ BO_ {master_hb} \"Heartbeat of the bridge (node {proto.master_node_id}), watched by each "
        "drive's 0x1016 consumer.\";",
        'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;',
        'BA_DEF_DEF_ "GenMsgCycleTime" 0;',
        *(f'BA_ "GenMsgCycleTime" BO_ {cob} {max(1, round(period_ms))};' for cob in cycle_ids),
        f'VAL_ {ids.nmt_id} NMT_Command 1 "Start" 2 "Stop" 128 "EnterPreOperational" 129 "ResetNode" '
        '130 "ResetCommunication" ;',
        *values,
        f"VAL_ {master_hb} NMT_State_Master {_STATES} ;",
        "",
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.dbcgen", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", metavar="FILE")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", metavar="PATH", help="write here (default: stdout)")
    args = parser.parse_args(argv)
    return emit("dbcgen", lambda: dbc_text(configs.load(args.config, args.sets)), args.out)


if __name__ == "__main__":
    raise SystemExit(main())
