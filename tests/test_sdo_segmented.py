"""Segmented SDO (CiA 301 §7.2.4.3): the segment codecs, the master (DriveLink) against the
emulated drive for values of 0..300 bytes, a drive that toggles wrong, aborts or goes silent in
the middle of a transfer, an upload too big to take, and the master against the `canopen`
package's SDO server (a stack nobody here wrote)."""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator

import can
import canopen
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import protocol
from drivers.canopen_master import SDO_MAX_UPLOAD, SDO_RETRIES, DriveLink, SdoError
from drivers.protocol import ProtocolIds
from drivers.sr800sim.eds import SHIPPED
from drivers.sr800sim.objects import DEVICE_NAME, SOFTWARE_VERSION

RECORD = 0x2001   # the emulated drive's commissioning record: OCTET_STRING, rw


@given(st.sampled_from([0, protocol.SDO_TOGGLE]), st.binary(max_size=7), st.booleans())
def test_a_segment_round_trips(toggle: int, chunk: bytes, last: bool) -> None:
    frame = protocol.encode_sdo_segment(toggle, chunk, last)
    assert len(frame) == 8 and frame[0] >> 5 == 0
    assert (frame[0] >> 1) & 7 == 7 - len(chunk)          # n: the bytes that carry nothing
    assert protocol.decode_sdo_segment(frame) == (toggle, chunk, last)


@given(st.binary(max_size=300))
def test_a_value_is_its_segments_in_turn(value: bytes) -> None:
    segments = [protocol.decode_sdo_segment(f) for f in protocol.sdo_segments(value)]
    assert b"".join(chunk for _, chunk, _ in segments) == value
    assert [t for t, _, _ in segments] == [protocol.SDO_TOGGLE * (k % 2) for k in range(len(segments))]
    assert [last for _, _, last in segments] == [False] * (len(segments) - 1) + [True]
    assert len(segments) == max(1, -(-len(value) // 7))


@given(st.integers(0, 0xFFFF), st.integers(0, 0xFF), st.integers(0, 0xFFFFFFFF))
def test_initiate_frames_carry_the_size(index: int, sub: int, size: int) -> None:
    assert protocol.decode_sdo(protocol.encode_sdo_initiate_download(index, sub, size)) == \
        (0x21, index, sub, struct.pack("<I", size))
    assert protocol.decode_sdo(protocol.encode_sdo_initiate_upload_response(index, sub, size)) == \
        (0x41, index, sub, struct.pack("<I", size))


@given(st.binary())
def test_any_bytes_decode_to_a_segment_or_none(data: bytes) -> None:
    segment = protocol.decode_sdo_segment(data)
    assert segment is None or (len(data) == 8 and data[0] >> 5 == 0 and len(segment[1]) <= 7)


def test_the_request_and_ack_frames() -> None:
    assert protocol.encode_sdo_segment_request(protocol.SDO_TOGGLE) == bytes((0x70,)) + bytes(7)
    assert protocol.encode_sdo_segment_ack(0) == bytes((0x20,)) + bytes(7)
    assert protocol.abort_text(0x06020000) == \
        "code 0x06020000 (object does not exist in the object dictionary)"
    assert protocol.abort_text(0x12345678) == "code 0x12345678"


@pytest.fixture(scope="module")
def emulated() -> Iterator[tuple[DriveLink, can.BusABC]]:
    bus = can.Bus(interface="sr800sim", channel="sdo-segmented")
    link = DriveLink(bus, ProtocolIds())
    yield link, bus
    bus.shutdown()


@settings(max_examples=40)
@given(st.binary(max_size=300))
def test_values_of_0_to_300_bytes_round_trip_through_the_emulated_drive(emulated, value: bytes) -> None:
    link, bus = emulated
    sent: list[bytes] = []
    link.on_frame = lambda t, can_id, n, direction, flags, data: sent.append(bytes(data)) \
        if can_id in (0x601, 0x581) else None
    link.sdo_download(0, RECORD, 0, value)
    assert bus.emulator.drives[0].commissioning_record == value
    assert link.sdo_upload(0, RECORD, 0) == value
    expedited = 1 <= len(value) <= 4
    # download: initiate + segments, each answered; upload: the same again
    per_way = 2 if expedited else 2 * (1 + max(1, -(-len(value) // 7)))
    assert len(sent) == 2 * per_way
    link.on_frame = None


def test_identity_strings_come_by_segmented_upload(emulated) -> None:
    link, _ = emulated
    assert link.sdo_upload(1, 0x1008, 0) == DEVICE_NAME and len(DEVICE_NAME) > 4
    assert link.sdo_upload(1, 0x100A, 0) == SOFTWARE_VERSION


Edit = Callable[[bytes, bytes], bytes | None]   # (request, response) -> response sent (None: none)


@pytest.fixture
def tampered() -> Iterator[tuple[DriveLink, Callable[[Edit], None], list[bytes]]]:
    """Drive 1's SDO answers passed through an edit; every request the master sent, in order."""
    bus = can.Bus(interface="sr800sim", channel="sdo-tampered")
    requests: list[bytes] = []
    link = DriveLink(bus, ProtocolIds(),
                     on_frame=lambda t, can_id, n, d, f, data: requests.append(bytes(data))
                     if can_id == 0x601 else None)
    server = bus.emulator.drives[0].sdo
    serve = server.on_request

    def use(edit: Edit) -> None:
        def on_request(data: bytes) -> bool:
            before = len(server.tx)
            ok = serve(data)
            if len(server.tx) > before:
                node, cob, response = server.tx.pop()
                edited = edit(bytes(data), response)
                if edited is not None:
                    server.tx.append((node, cob, edited))
            return ok
        server.on_request = on_request

    yield link, use, requests
    bus.shutdown()


def _is_segment_request(request: bytes) -> bool:
    return request[0] >> 5 == 3


def test_a_drive_that_toggles_wrong_is_aborted_by_name(tampered) -> None:
    link, use, requests = tampered
    use(lambda request, response: bytes((response[0] ^ protocol.SDO_TOGGLE,)) + response[1:]
        if _is_segment_request(request) else response)
    with pytest.raises(SdoError, match=r"^node 1: SDO 0x1008:0 segment out of turn: aborted by the master, "
                                       r"code 0x05030000 \(toggle bit not alternated\)$"):
        link.sdo_upload(0, 0x1008, 0)
    assert requests[-1] == protocol.encode_sdo_abort(0x1008, 0, protocol.SDO_ABORT_TOGGLE)


def test_a_drive_that_aborts_mid_transfer_is_named_and_not_retried(tampered) -> None:
    link, use, requests = tampered
    use(lambda request, response: protocol.encode_sdo_abort(0x2001, 0, 0x08000020)
        if request[0] >> 5 == 0 else response)   # the first download segment
    with pytest.raises(SdoError, match=r"^node 1: SDO 0x2001:0 aborted, code 0x08000020 \(data "
                                       r"cannot be transferred or stored to the application\)$") as err:
        link.sdo_download(0, RECORD, 0, b"0123456789")
    assert err.value.code == 0x08000020 and err.value.node == 1
    assert len(requests) == 2   # the initiate, one segment: no retry, no abort of our own


def test_a_drive_silent_mid_transfer_restarts_from_the_initiate_then_gives_up(tampered) -> None:
    link, use, requests = tampered
    use(lambda request, response: None if _is_segment_request(request) else response)
    tries = SDO_RETRIES + 1
    with pytest.raises(SdoError, match=rf"^node 1: no SDO response to 0x1008:0 \({tries} tries\)$") as err:
        link.sdo_upload(0, 0x1008, 0, timeout_s=0.02)
    assert err.value.code is None
    initiate, segment = protocol.encode_sdo_upload(0x1008, 0), protocol.encode_sdo_segment_request(0)
    abort = protocol.encode_sdo_abort(0x1008, 0, protocol.SDO_ABORT_TIMEOUT)
    assert requests == [initiate, segment] * (SDO_RETRIES + 1) + [abort]


def test_an_upload_bigger_than_the_bound_is_refused_before_a_segment(tampered) -> None:
    link, use, requests = tampered
    use(lambda request, response: protocol.encode_sdo_initiate_upload_response(0x1008, 0, SDO_MAX_UPLOAD + 1))
    with pytest.raises(SdoError, match=rf"announces {SDO_MAX_UPLOAD + 1} bytes, more than {SDO_MAX_UPLOAD}: "
                                       r"aborted by the master, code 0x05040005 \(out of memory\)$"):
        link.sdo_upload(0, 0x1008, 0)
    assert requests == [protocol.encode_sdo_upload(0x1008, 0),
                        protocol.encode_sdo_abort(0x1008, 0, protocol.SDO_ABORT_MEMORY)]


def test_an_answer_to_another_request_is_passed_over(tampered) -> None:
    """A late answer (a slow drive answering an earlier try) is not taken for this transfer's:
    a drive that answers an upload of 0x6064 with a download response for 0x6071 has not
    answered it."""
    link, use, requests = tampered
    stale = protocol.encode_sdo_download_response(0x6071, 0)
    use(lambda request, response: stale if request == protocol.encode_sdo_upload(0x6064, 0) else response)
    with pytest.raises(SdoError, match=r"^node 1: no SDO response to 0x6064:0 \(3 tries\)$"):
        link.sdo_upload(0, 0x6064, 0, timeout_s=0.02)
    assert link.sdo_upload(0, 0x6041, 0) is not None


def test_an_abort_of_another_object_is_passed_over(tampered) -> None:
    """A late abort (of an earlier transfer's object) does not end this one: an upload of 0x6064
    answered by an abort of 0x2001 has had no answer; one answered by an abort naming 0x6064,
    or 0000:0 as some drives do mid-transfer, is refused with its code."""
    link, use, _ = tampered
    late = protocol.encode_sdo_abort(0x2001, 0, 0x06010002)
    use(lambda request, response: late if request == protocol.encode_sdo_upload(0x6064, 0) else response)
    with pytest.raises(SdoError, match=r"^node 1: no SDO response to 0x6064:0 \(3 tries\)$"):
        link.sdo_upload(0, 0x6064, 0, timeout_s=0.02)
    for index in (0x6064, 0):
        abort = protocol.encode_sdo_abort(index, 0, 0x06010002)
        use(lambda request, response, abort=abort: abort if request == protocol.encode_sdo_upload(0x6064, 0)
            else response)
        with pytest.raises(SdoError, match=r"^node 1: SDO 0x6064:0 aborted, code 0x06010002") as err:
            link.sdo_upload(0, 0x6064, 0, timeout_s=0.02)
        assert err.value.code == 0x06010002


@pytest.fixture
def canopen_drive() -> Iterator[tuple[DriveLink, canopen.LocalNode]]:
    """A drive on the `canopen` package's responder side (its SDO server), loaded from the
    shipped EDS, on python-can's `virtual` bus; the master on another end of the channel."""
    net = canopen.Network()
    net.connect(interface="virtual", channel="sdo-canopen", receive_own_messages=False)
    node = canopen.LocalNode(1, str(SHIPPED))
    net.add_node(node)
    bus = can.Bus(interface="virtual", channel="sdo-canopen")
    link = DriveLink(bus, ProtocolIds(nodes=(1, 2)))
    yield link, node
    bus.shutdown()
    net.disconnect()


def test_the_master_against_the_canopen_packages_sdo_server(canopen_drive) -> None:
    link, node = canopen_drive
    assert link.sdo_upload(0, 0x1008, 0) == DEVICE_NAME            # segmented, from the EDS default
    assert link.sdo_upload(0, 0x1018, 2) == struct.pack("<I", 0x800)  # expedited
    # (no empty value: canopen's server answers the upload of one with 0x08000024, no data)
    for value in (b"abc", b"x" * 5, bytes(range(256)) + b"tail"):
        link.sdo_download(0, RECORD, 0, value)
        assert node.sdo[RECORD].raw == value                      # what the server stored
        assert link.sdo_upload(0, RECORD, 0) == value
    with pytest.raises(SdoError, match=r"^node 1: SDO 0x2002:0 aborted, code 0x06020000 "
                                       r"\(object does not exist in the object dictionary\)$"):
        link.sdo_upload(0, 0x2002, 0)


class ScriptedDrive(can.BusABC):
    """A drive that answers each SDO request of node 1 with the next of `answers` (then
    nothing): the master meets whatever a drive may send."""

    def __init__(self, answers: list[bytes]) -> None:
        super().__init__(channel="scripted")
        self.answers = list(answers)
        self.queue: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == 0x601 and msg.data[0] != protocol.SDO_ABORT and self.answers:
            self.queue.append(can.Message(arbitration_id=0x581, data=self.answers.pop(0),
                                          is_extended_id=False))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop(0) if self.queue else None), False


answer = st.one_of(st.binary(min_size=8, max_size=8),
                   st.builds(lambda t, chunk, last: protocol.encode_sdo_segment(t, chunk, last),
                             st.sampled_from([0, 0x10]), st.binary(max_size=7), st.booleans()),
                   st.builds(lambda size: protocol.encode_sdo_initiate_upload_response(0x1008, 0, size),
                             st.integers(0, 0xFFFFFFFF)))


@settings(max_examples=150)
@given(st.lists(answer, max_size=12), st.booleans())
def test_any_answers_end_in_a_value_or_a_named_error(answers: list[bytes], upload: bool) -> None:
    bus = ScriptedDrive(answers)
    link = DriveLink(bus, ProtocolIds())
    try:
        if upload:
            value = link.sdo_upload(0, 0x1008, 0, timeout_s=0.001)
            assert len(value) <= SDO_MAX_UPLOAD
        else:
            link.sdo_download(0, RECORD, 0, bytes(20), timeout_s=0.001)
    except SdoError as err:
        assert str(err).startswith("node 1: ") and "\n" not in str(err)
    finally:
        bus.shutdown()
