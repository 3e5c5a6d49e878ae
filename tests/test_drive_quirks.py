"""Drive quirks users meet (docs/robot.md, "Drive quirks"), each a behaviour of the emulator
selected by `emulator.*`, met by `hil run` end to end: a fixed PDO mapping, no boot-up frame,
SDO unanswered for a while after the reset. And the boot-up wait of the master on its own."""

from __future__ import annotations

from pathlib import Path

import can
from hil_runs import hil, last_line

from drivers import protocol
from drivers.canopen_master import DriveLink
from drivers.canopen_startup import await_bootup
from drivers.frames import DIR_RX, DIR_TX
from hil.log.mcapio import read_log

IDS = protocol.ProtocolIds()
FACTORY_MAPPING = ("protocol.pdo_mapping=check protocol.tpdo1_map=[0x60410010,0x60770010,0x60640020] "
                   "protocol.rpdo1_map=[0x60710010,0x60400010]")


def _run(log: Path, *sets: str) -> tuple[int, str]:
    args = [a for s in sets for a in ("--set", s)]
    out = hil("run", "--no-progress", "--duration", "0.5", "--log", str(log), *args)
    return out.returncode, last_line(out.stderr) if out.stderr.strip() else ""


def _frames(log: Path, can_id: int, direction: int) -> list[bytes]:
    frames = read_log(log).frames
    mine = frames[(frames["can_id"] == can_id) & (frames["direction"] == direction)]
    return [bytes(d[:n]) for d, n in zip(mine["data"], mine["dlc"], strict=True)]


def test_a_fixed_mapping_stops_write_naming_the_settings_that_take_it_which_then_run(tmp_path: Path) -> None:
    rc, line = _run(tmp_path / "write.mcap", "emulator.fixed_pdo_mapping=true")
    assert rc == 1
    assert line == ("stopped: startup_failed: node 1: SDO 0x1600:0 aborted, code 0x06010002 (attempt to "
                    "write a read-only object): the drive's PDO mapping cannot be written: to use it as it "
                    "is, set " + FACTORY_MAPPING)
    rc, line = _run(tmp_path / "check.mcap", "emulator.fixed_pdo_mapping=true", *FACTORY_MAPPING.split())
    assert rc == 0, line
    assert read_log(tmp_path / "check.mcap").summary["exit_reason"] == "done"


def test_drives_without_boot_up_frames_are_taken_by_their_heartbeat(tmp_path: Path) -> None:
    log = tmp_path / "nobootup.mcap"
    rc, line = _run(log, "emulator.bootup_frame=false")
    assert rc == 0, line
    data = read_log(log)
    assert data.summary["exit_reason"] == "done"
    warnings = [e["detail"] for e in data.events if e["kind"] == "warning"]
    assert warnings == [f"node {n}: sent no boot-up after NMT reset communication; its heartbeat was "
                        "taken instead" for n in IDS.nodes]
    for node in IDS.nodes:  # what the bridge heard of the node's NMT state: never a boot-up frame
        heard = _frames(log, IDS.heartbeat(node), DIR_RX)
        assert b"\x00" not in heard and heard[0] == bytes([protocol.HB_PRE_OPERATIONAL])


def test_a_drive_slow_to_serve_sdo_after_the_reset_is_asked_again(tmp_path: Path) -> None:
    log = tmp_path / "slow.mcap"
    rc, line = _run(log, "emulator.sdo_ignored_after_reset=3")
    assert rc == 0, line
    probe = protocol.encode_sdo_upload(0x1018, 1)
    timed_out = protocol.encode_sdo_abort(0x1018, 1, protocol.SDO_ABORT_TIMEOUT)
    for node in IDS.nodes:  # the first request three times unanswered, aborted, answered the fourth
        requests = _frames(log, IDS.sdo_request(node), DIR_TX)
        assert requests[:5] == [probe] * 3 + [timed_out, probe]
        first = _frames(log, IDS.sdo_response(node), DIR_RX)[0]
        assert first[:4] == bytes([0x43, 0x18, 0x10, 0x01])  # 0x1018:1, 4 bytes, expedited


def test_a_drive_that_never_serves_sdo_is_named_within_the_bound(tmp_path: Path) -> None:
    rc, line = _run(tmp_path / "mute.mcap", "emulator.sdo_ignored_after_reset=100000",
                    "loop.startup_timeout_s=0.3")
    assert rc == 1
    assert line == ("stopped: startup_failed: node 1: no SDO response within 0.3 s of NMT reset "
                    "communication (asked every 0.1 s)")


# --- the master's boot-up wait, on a scripted bus (one piece, in memory) ----------------------------

class Answers(can.BusABC):
    """Drives that answer NMT reset communication with `frames` (id, data), then nothing."""

    def __init__(self, frames: list[tuple[int, bytes]]) -> None:
        super().__init__(channel="scripted")
        self.frames = frames
        self.queue: list[can.Message] = []
        self.sent: list[tuple[int, bytes]] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((msg.arbitration_id, bytes(msg.data)))
        if (msg.arbitration_id, bytes(msg.data)) == (IDS.nmt_id, b"\x82\x00"):
            self.queue += [can.Message(arbitration_id=i, data=d, is_extended_id=False)
                           for i, d in self.frames]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop(0) if self.queue else None), False


def test_a_boot_up_followed_at_once_by_a_heartbeat_still_counts() -> None:
    """canopen's LocalNode: boot-up, then its first heartbeat, before the other node's boot-up.
    The master used to wait for both nodes in boot-up at one moment, which never came."""
    bus = Answers([(0x701, b"\x00"), (0x701, b"\x7f"), (0x702, b"\x00"), (0x702, b"\x7f")])
    link = DriveLink(bus, IDS)
    await_bootup(link, 0.5)
    # node 1's heartbeat came after its boot-up, and the wait ended with node 2's boot-up
    assert [(d.bootups, d.heartbeats) for d in link.drives] == [(1, 2), (1, 1)]
    assert bus.sent == [(IDS.nmt_id, b"\x82\x00")]


def test_a_drive_that_ignored_the_reset_and_is_operational_is_sent_to_pre_operational() -> None:
    bus = Answers([(0x701, b"\x00"), (0x702, b"\x05")])
    link = DriveLink(bus, IDS)
    await_bootup(link, 0.5)
    assert bus.sent == [(IDS.nmt_id, b"\x82\x00"), (IDS.nmt_id, bytes((protocol.NMT_PRE_OPERATIONAL, 2)))]
    assert [d.bootups for d in link.drives] == [1, 0]



class AnswersTwice(can.BusABC):
    """A drive whose answer to the master's previous request (one the master asked again after
    its timeout) comes after all, just before its answer to the present one."""

    def __init__(self) -> None:
        super().__init__(channel="twice")
        self.queue: list[can.Message] = []
        self.previous: tuple[int, int] | None = None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        index, sub = int.from_bytes(msg.data[1:3], "little"), msg.data[3]
        if self.previous is not None:
            self.queue.append(self._response(*self.previous, 0xEE))
        self.queue.append(self._response(index, sub, sub))
        self.previous = (index, sub)

    @staticmethod
    def _response(index: int, sub: int, value: int) -> can.Message:
        return can.Message(arbitration_id=IDS.sdo_response(1), is_extended_id=False,
                           data=protocol.encode_sdo_upload_response(index, sub, bytes([value])))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop(0) if self.queue else None), False


def test_a_late_answer_to_an_earlier_request_is_not_taken_for_the_next_one() -> None:
    """The master used to take whatever SDO response came next: once a request had been asked
    again, the late answer to its first asking was taken for the next transfer, and every
    transfer after it for its predecessor's (in User-Mode Linux: 0x1400:1 read as 0)."""
    bus = AnswersTwice()
    link = DriveLink(bus, IDS)
    assert [link.sdo_upload(0, 0x1A00, sub) for sub in (1, 2, 3)] == [b"\x01", b"\x02", b"\x03"]
    bus.shutdown()
