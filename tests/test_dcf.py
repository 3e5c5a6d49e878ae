"""Commissioning from a DCF (protocol.dcf, drivers/dcf.py): its values reach the emulated drive by
SDO in the file's order, segmented where longer than 4 bytes, are read back and are in the
log's raw frames; a refusal or a value that does not read back stops the bring-up (exit 1,
naming node, object and abort code); every bad DCF is one line and exit 2 before anything is
sent; `python -m drivers.dcfgen` writes a DCF that the bridge and the `canopen` package load."""

from __future__ import annotations

import re
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import can
import canopen
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import configs
from configs import ConfigError
from drivers import protocol
from drivers.canopen_master import DriveLink
from drivers.canopen_startup import Commission, DriveParameters, StartupError, configure_drives
from drivers.dcf import bridge_objects, commissioning
from drivers.dcfgen import dcf_text
from drivers.dcfgen import main as dcfgen
from drivers.protocol import JointScaling, ProtocolIds
from hil.log.mcapio import read_log
from hil.runtime.edscheck import check_eds
from hil.runtime.run import run

RECORD = b"commissioned by test_dcf: joint 1, 2026".hex().upper()   # 0x2001, 39 bytes


def dcf(path: Path, *objects: str, head: str = "[DeviceInfo]\nVendorName=test\n") -> str:
    """A DCF of `objects` (each "[section]\\nKey=value..."), written to `path`."""
    path.write_text(head + "\n" + "\n\n".join(objects) + "\n")
    return str(path)


def load(*paths: str | None) -> configs.Config:
    return configs.load(None, [f"protocol.dcf=[{', '.join('null' if p is None else p for p in paths)}]"])


def sdo_payloads(frames, can_id: int, index: int) -> list[bytes]:
    """The values downloaded to (0x60N) or uploaded from (0x58N) a drive for `index`, each
    transfer's bytes joined, from a log's raw frames."""
    rows = [bytes(f["data"][:f["dlc"]]) for f in frames if f["can_id"] == can_id]
    initiate = 1 if can_id & 0x780 == 0x600 else 2   # download request, upload response
    values, k = [], 0
    while k < len(rows):
        row = rows[k]
        k += 1
        if row[1:3] != struct.pack("<H", index) or row[0] >> 5 != initiate:
            continue
        if row[0] & 0x02:                                     # expedited
            values.append(protocol.sdo_expedited_payload(row[0], row[4:8]))
            continue
        value = b""
        while k < len(rows) and (segment := protocol.decode_sdo_segment(rows[k])) is not None:
            value += segment[1]
            k += 1
            if segment[2]:
                break
        values.append(value)
    return values


def test_a_dcfs_values_reach_the_drive_by_sdo_and_are_read_back_in_the_log(tmp_path: Path) -> None:
    path = dcf(tmp_path / "j1.dcf", f"[2001]\nParameterValue={RECORD}", "[6071]\nParameterValue=0",
               "[1017]\nParameterValue=100")   # 0x1017 as the bridge writes it: left to the bridge
    config = configs.load(None, [f"protocol.dcf=[{path}, null]", "loop.duration_s=0.05",
                                 f"log.path={tmp_path / 'run.mcap'}", "loop.progress=false"])
    summary = run(config)
    assert (summary["exit_code"], summary["exit_reason"]) == (0, "done")
    frames = read_log(summary["log"]).frames
    record = bytes.fromhex(RECORD)
    assert sdo_payloads(frames, 0x601, 0x2001) == [record]     # written in segments...
    assert sdo_payloads(frames, 0x581, 0x2001) == [record]     # ...and read back in segments
    assert sdo_payloads(frames, 0x601, 0x6071) == [b"\0\0"]
    assert sdo_payloads(frames, 0x602, 0x2001) == []            # node 2 has no DCF
    requests = [bytes(f["data"][:4]) for f in frames if f["can_id"] == 0x601 and f["data"][0] >> 5 in (1, 2)]
    order = [struct.unpack_from("<H", r, 1)[0] for r in requests]
    # identity first, then the DCF in its order, then the bridge's own parameters and PDOs
    assert order.index(0x100A) < order.index(0x2001) < order.index(0x6071) < order.index(0x6060)
    assert order.count(0x1017) == 1
    assert summary["drives"][0]["device_name"] == "SR-800 emulated servo amplifier"
    assert read_log(summary["log"]).summary["drives"] == summary["drives"]


def test_a_value_the_drive_refuses_stops_the_bring_up_naming_node_object_and_abort(tmp_path: Path) -> None:
    path = dcf(tmp_path / "long.dcf", "[2001]\nParameterValue=" + "AB" * 1025)  # the drive keeps 1024
    config = configs.load(None, [f"protocol.dcf=[null, {path}]", f"log.path={tmp_path / 'run.mcap'}",
                                 "loop.progress=false"])
    summary = run(config)
    assert summary["exit_code"] == 1
    assert summary["exit_reason"] == (f"startup_failed: node 2: DCF {path}: object 0x2001:0 refused: code "
                                      "0x06070012 (data type does not match, length too high)")
    log = read_log(summary["log"])
    assert log.complete and [e["kind"] for e in log.events] == ["startup_failed", "safe_stop"]
    controlwords = {struct.unpack_from("<H", f["data"])[0] for f in log.frames if f["can_id"] == 0x202}
    assert controlwords and not controlwords & {0x0F, 0x07}   # never switched on, let alone enabled


def test_a_value_that_does_not_read_back_stops_the_bring_up() -> None:
    bus = can.Bus(interface="sr800sim", channel="dcf-readback")
    server = bus.emulator.drives[0].sdo
    serve = server.on_request

    def on_request(data: bytes) -> bool:   # the drive keeps "abd" when told "abc"
        ok = serve(data)
        node, cob, response = server.tx[-1]
        if response[1:3] == b"\x01\x20" and response[0] >> 5 == 2:
            server.tx[-1] = (node, cob, protocol.encode_sdo_upload_response(0x2001, 0, b"abd"))
        return ok

    server.on_request = on_request
    config = configs.load()
    params = DriveParameters.from_config(config, ((Commission(0x2001, 0, b"abc", "x.dcf"),), ()))
    try:
        with pytest.raises(StartupError, match=r"^node 1: DCF x\.dcf: object 0x2001:0 wrote 0x616263, "
                                               r"reads back 0x616264$"):
            configure_drives(DriveLink(bus, ProtocolIds()),
                             [JointScaling.from_config(j) for j in config.joints], params, 2.0)
    finally:
        bus.shutdown()


BAD = [
    ("[2002]\nParameterValue=1", "object 0x2002:0 is not in the drive's EDS"),
    ("[1008]\nParameterValue=another name", "object 0x1008:0 is read-only (AccessType=const in the EDS)"),
    ("[6041]\nParameterValue=0", "object 0x6041:0 is read-only (AccessType=ro in the EDS)"),
    ("[6071]\nParameterValue=40000", "object 0x6071:0 ParameterValue='40000': out of range -32768..32767 "
                                     "(INTEGER16)"),
    ("[6071]\nParameterValue=ten", "object 0x6071:0 ParameterValue='ten': not an integer (INTEGER16)"),
    ("[6071]\nDataType=0x0007\nParameterValue=1",
     "object 0x6071:0 has DataType 0x0007, the EDS says INTEGER16"),
    ("[2001]\nParameterValue=xyz", "object 0x2001:0 ParameterValue='xyz': not hex bytes (OCTET_STRING)"),
    ("[1017]\nParameterValue=200", "object 0x1017:0 ParameterValue='200' contradicts the config: the bridge "
                                   "writes 0x64 (protocol.producer_heartbeat_ms)"),
    ("[1600sub1]\nParameterValue=0x60400008", "object 0x1600:1 ParameterValue='0x60400008' contradicts the "
                                              "config: the bridge writes 0x60400010 (protocol.rpdo1_map[0])"),
    ("[1A00sub5]\nParameterValue=0", "object 0x1A00:5 is configured by the bridge (0x1A00: heartbeats, "
                                      "0x6007, PDOs, what bring-up writes): a DCF may only repeat the values "
                                      "the bridge writes"),
    ("[DeviceComissioning]\nNodeID=5",
     "the DCF of node 5 ([DeviceComissioning] NodeID), protocol.nodes[0] is 1"),
    ("[6071]\nParameterValue=1\n[6071]\nParameterValue=2", "not an EDS/DCF (DuplicateSectionError)"),
    ("[6071]\nParameterValue=1\nParameterValue=2", "not an EDS/DCF (DuplicateOptionError)"),
]


@pytest.mark.parametrize(("body", "says"), BAD)
def test_every_bad_dcf_is_one_line_naming_file_and_object(tmp_path: Path, body: str, says: str) -> None:
    path = dcf(tmp_path / "bad.dcf", body)
    with pytest.raises(ConfigError) as err:
        commissioning(load(path, None))
    assert str(err.value) == f"config key protocol.dcf[0] ({path}): {says}"


def test_an_unparsable_or_missing_dcf_is_one_line(tmp_path: Path) -> None:
    for path, says in ((tmp_path / "none.dcf", "cannot read (No such file or directory)"),
                       (Path(dcf(tmp_path / "x.dcf", "", head="[FileInfo]\n")),
                        "not an EDS/DCF (no [DeviceInfo] section)"),
                       (tmp_path, "not a regular file")):
        with pytest.raises(ConfigError, match=rf"^config key protocol\.dcf\[1\] \(.*\): {re.escape(says)}$"):
            commissioning(load(None, str(path)))


def test_hil_run_with_a_bad_dcf_exits_2_with_one_line_before_the_bus_or_the_log(tmp_path: Path) -> None:
    path = dcf(tmp_path / "bad.dcf", "[6072]\nParameterValue=100")   # the bridge writes 2500 (joints[0])
    log = tmp_path / "run.mcap"
    r = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--set", f"protocol.dcf=[{path}, null]",
                        "--log", str(log), "--no-progress"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == (f"hil run: config key protocol.dcf[0] ({path}): object 0x6072:0 "
                        "ParameterValue='100' contradicts the config: the bridge writes 0x9C4 "
                        "(joints[].max_torque_permille)\n")
    assert not log.exists()


@pytest.mark.parametrize("node", [1, 2])
def test_dcfgen_writes_what_the_bridge_configures_and_both_readers_load_it(tmp_path: Path, node: int) -> None:
    config = configs.load(None, ["protocol.producer_heartbeat_ms=250"])
    out = tmp_path / f"n{node}.dcf"
    args = ["--set", "protocol.producer_heartbeat_ms=250", "--node", str(node), "--out", str(out)]
    assert dcfgen(args) == 0
    assert out.read_text() == dcf_text(config, node)
    joint = config.protocol.nodes.index(node)
    sets = [f"protocol.dcf=[{out if joint == 0 else 'null'}, {out if joint == 1 else 'null'}]",
            "protocol.producer_heartbeat_ms=250"]
    assert commissioning(configs.load(None, sets)) == ((), ())   # every value the bridge's own
    od = canopen.import_od(str(out), node)
    wanted = bridge_objects(config, joint)
    got = {key: (od[key[0]] if isinstance(od[key[0]], canopen.objectdictionary.ODVariable)
                 else od[key[0]][key[1]]).value for key in wanted}
    assert got == {key: w.value for key, w in wanted.items()} and got[(0x1017, 0)] == 250
    assert all(check[1] == "ok" for check in check_eds(out.read_text(), str(out), config))


def test_dcfgen_refuses_a_node_not_configured(capsys) -> None:
    assert dcfgen(["--node", "9"]) == 2
    assert capsys.readouterr().err == "dcfgen: --node 9: not one of protocol.nodes [1, 2]\n"


def test_doctor_checks_a_dcfs_values_against_its_own_ranges_and_access(tmp_path: Path) -> None:
    text = dcf_text(configs.load(), 1).replace("[6071]\n", "[6071]\nParameterValue=99999\n", 1)
    text = text.replace("[1000]\n", "[1000]\nParameterValue=0x00020192\n", 1)
    rows = {name: (status, detail) for name, status, detail, _ in check_eds(text, "x.dcf", configs.load())}
    assert rows["0x6071:0"] == ("fail",
                                "DCF value: ParameterValue='99999': out of range -32768..32767 (INTEGER16)")
    assert rows["0x1000:0"] == ("fail", "DCF value: is read-only (AccessType=const in this file)")
    assert rows["0x1017:0"] == ("ok", "DCF value '0x0064': UNSIGNED16 rw, in range")


def test_doctor_on_the_emulator_prints_the_identity_read_by_segmented_sdo() -> None:
    r = subprocess.run([sys.executable, "-m", "hil.cli", "doctor", "--bus", "sr800sim:doctor"],
                       capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("OK   drive ")]
    assert lines == [f"OK   drive {n}       vendor 0x00000000, product 0x00000800, revision 0x00010000, "
                     f"serial 0x0000000{n}, device name 'SR-800 emulated servo amplifier', "
                     "software version 'sr800sim 1.0'" for n in (1, 2)]


keys = st.sampled_from(["ParameterValue", "DataType", "AccessType", "LowLimit", "HighLimit", "NodeID", "x"])
values = st.one_of(st.text(max_size=12), st.integers(-2**40, 2**40).map(str), st.integers(0, 2**32).map(hex))
sections = st.sampled_from(["DeviceInfo", "DeviceComissioning", "2001", "6071", "1017", "1A00sub2",
                            "1A00sub9", "1000", "2002", "6060", "zz", "6071sub0"])


@settings(max_examples=200)
@given(st.lists(st.tuples(sections, st.lists(st.tuples(keys, values), max_size=3)), max_size=6))
def test_any_dcf_is_commissioned_or_one_config_error(doc: list[tuple[str, list[tuple[str, str]]]]) -> None:
    text = "".join(f"[{name}]\n" + "".join(f"{k}={v}\n" for k, v in body) for name, body in doc)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "any.dcf"
        path.write_text(text, errors="surrogatepass")
        try:
            objects = commissioning(load(str(path), None))[0]
        except ConfigError as err:
            assert "\n" not in str(err) and str(err).startswith(f"config key protocol.dcf[0] ({path}): ")
            return
    assert all(isinstance(o, Commission) and o.value is not None for o in objects)
