"""A drive's identity (drivers/identity.py): read by SDO at bring-up before anything is
written (the exact frames of it pinned), absent objects printed as such, any other abort an
error."""

from __future__ import annotations

from collections.abc import Iterator

import can
import pytest

import configs
from drivers import protocol
from drivers.canopen_master import DriveLink, SdoError
from drivers.canopen_startup import DriveParameters, configure_drives
from drivers.identity import describe, read_identity
from drivers.protocol import JointScaling, ProtocolIds
from drivers.sr800sim.objects import DEVICE_NAME, SOFTWARE_VERSION


@pytest.fixture
def emulated() -> Iterator[tuple[DriveLink, can.BusABC]]:
    bus = can.Bus(interface="sr800sim", channel="identity")
    yield DriveLink(bus, ProtocolIds()), bus
    bus.shutdown()


def test_the_emulated_drives_identity(emulated) -> None:
    link, _ = emulated
    assert read_identity(link, 1) == {"node": 2, "vendor_id": 0, "product_code": 0x800, "revision": 0x10000,
                                      "serial_number": 2, "device_name": DEVICE_NAME.decode(),
                                      "software_version": SOFTWARE_VERSION.decode()}


def _answer_upload_of(bus: can.BusABC, index: int, code: int) -> None:
    """Drive 1 aborts every upload of `index` with `code`."""
    server = bus.emulator.drives[0].sdo
    serve = server.on_request

    def on_request(data: bytes) -> bool:
        ok = serve(data)
        if data[0] == 0x40 and data[1:3] == index.to_bytes(2, "little"):
            node, cob, _ = server.tx[-1]
            server.tx[-1] = (node, cob, protocol.encode_sdo_abort(index, data[3], code))
        return ok

    server.on_request = on_request


def test_objects_the_drive_lacks_are_absent(emulated) -> None:
    link, bus = emulated
    _answer_upload_of(bus, 0x100A, protocol.SDO_ABORT_NO_OBJECT)
    identity = read_identity(link, 0)
    assert identity["software_version"] is None and identity["device_name"] == DEVICE_NAME.decode()
    assert describe(identity).endswith("device name 'SR-800 emulated servo amplifier', "
                                       "software version absent")


def test_another_abort_is_an_error_naming_it(emulated) -> None:
    link, bus = emulated
    _answer_upload_of(bus, 0x1018, protocol.SDO_ABORT_GENERAL)
    with pytest.raises(SdoError, match=r"^node 1: SDO 0x1018:1 aborted, code 0x08000000 \(general error\)$"):
        read_identity(link, 0)


def test_bring_up_reads_the_identity_first_and_these_are_its_frames(emulated) -> None:
    link, _ = emulated
    sent: list[tuple[int, bytes]] = []
    link.on_frame = lambda t, can_id, n, direction, flags, data: sent.append((can_id, bytes(data))) \
        if can_id in (0x601, 0x581) else None
    config = configs.load()
    joints = [JointScaling.from_config(j) for j in config.joints]
    configure_drives(link, joints, DriveParameters.from_config(config), 2.0)
    assert link.drives[0].identity == read_identity(link, 0)
    up = protocol.encode_sdo_upload
    segment = protocol.encode_sdo_segment_request
    requests = [data for can_id, data in sent if can_id == 0x601]
    # 0x1018:1-4 expedited, 0x1008 (31 bytes: 5 segments) and 0x100A (12 bytes: 2) segmented
    name = [up(0x1008, 0), *(segment(protocol.SDO_TOGGLE * (k % 2)) for k in range(5))]
    # first the probe (first_answer: is the drive's SDO server up yet?), then the identity
    assert requests[:1 + 4 + 6 + 3] == [up(0x1018, 1), up(0x1018, 1), up(0x1018, 2), up(0x1018, 3),
                                        up(0x1018, 4), *name, up(0x100A, 0), segment(0),
                                        segment(protocol.SDO_TOGGLE)]
    assert requests[14] == protocol.encode_sdo_download(0x6060, 0, b"\x0a")   # then the bridge's writes
    answers = [data for can_id, data in sent if can_id == 0x581][1:14]
    assert answers[4] == protocol.encode_sdo_initiate_upload_response(0x1008, 0, len(DEVICE_NAME))
    assert b"".join(protocol.decode_sdo_segment(a)[1] for a in answers[5:10]) == DEVICE_NAME
