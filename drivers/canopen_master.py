"""The master's side of the two CiA 402 drives on one python-can bus.

`DriveLink` owns the cyclic I/O (SYNC, encoder frames, torque frames, master heartbeat)
and the acyclic services the start-up needs (NMT, SDO: expedited and segmented). Frames are built once and
their payload rewritten in place each cycle; every frame in or out is handed to the logger;
malformed, unknown and late frames are counted and ignored, never raised. Logged frames
are stamped on the loop's monotonic clock when the loop handled them, the same clock as the
cycle record's `mono_ns` (python-can's own stamps are user-space too, docs/design.md §11).
"""

from __future__ import annotations

import errno
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from drivers import protocol
from drivers.bustiming import FRAME_BITS
from drivers.frames import DIR_RX, DIR_TX, FLAG_ERROR_FRAME, FrameHook

# Wire bits by data length, for the bus-load count: a CAN FD frame (up to 64 bytes) that
# reaches us counts as a classic 8-byte one (the bridge runs classic CAN; it is only counted).
_BITS_BY_LENGTH = FRAME_BITS + (FRAME_BITS[8],) * (64 - 8)
_KIND_TPDO, _KIND_EMCY, _KIND_HEARTBEAT, _KIND_SDO = range(4)
CAN_ERR_BUSOFF = 0x40


class SdoError(RuntimeError):
    """An SDO transfer was aborted (by the drive or the master) or got no answer: `node`, and
    the abort `code` (None: no answer)."""

    def __init__(self, message: str, node: int = 0, code: int | None = None) -> None:
        super().__init__(message)
        self.node = node
        self.code = code


class SdoTimeout(SdoError):
    """No answer at all (not an abort): the drive may not serve SDO yet."""


class WaitInterrupted(RuntimeError):
    """A stop was asked for (a signal) while the master waited: the wait gave up early."""


class BusDown(RuntimeError):
    """The bus went away during the start-up (DriveLink.bus_down says how)."""


# errnos after which nothing more can be sent or received: the interface is down or gone, or
# the socket closed. Any other send error (ENOBUFS: a full transmit queue) is the bus's only
# once it has lasted a whole period (DriveLink.send_grace_s).
BUS_GONE_ERRNOS = frozenset({errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.EBADF})


def describe_error(err: can.CanError) -> str:
    """python-can's message with the errno's name, e.g. 'Failed to transmit: Network is down
    (ENETDOWN)'."""
    code = getattr(err, "error_code", None)
    name = errno.errorcode.get(code) if isinstance(code, int) else None
    text = str(err).split(" [Error Code", 1)[0]  # python-can appends the code to the message
    return f"{text} ({name})" if name else text


SDO_RETRIES = 2         # an SDO transfer that got no answer is tried again this often at most
SDO_MAX_UPLOAD = 4096   # bytes: a drive's upload announcing more is aborted (memory stays bounded)
STOP_CHECK_S = 0.05  # the longest a wait goes without asking whether a stop was requested


@dataclass
class Counters:
    """Frames the loop ignored, by reason (reported in the log and by `hil inspect`)."""

    malformed: int = 0
    unknown: int = 0
    late: int = 0
    error_frames: int = 0
    emcy: int = 0
    send_errors: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class DriveState:
    """What the master last heard from one drive."""

    node: int
    statusword: int = 0
    position: int = 0
    torque: int = 0
    fresh: bool = False
    late: bool = False  # the encoder frame of the previous SYNC came after its cycle's window
    heartbeat_state: int | None = None
    heartbeat_t: float = 0.0
    heartbeat_mono: float = 0.0  # the same moment on the monotonic clock (DriveLink.handle)
    # Heartbeat frames (boot-ups among them) heard so far: the start-up asks what came after its
    # NMT reset. A state alone cannot say: a drive's first heartbeat may follow its boot-up
    # within a millisecond, before the other drive's boot-up is in (canopen's LocalNode does).
    heartbeats: int = 0
    bootups: int = 0
    emcy: list[tuple[int, int]] = field(default_factory=list)
    identity: dict | None = None  # read at bring-up (drivers/identity.py); None: not read


class DriveLink:
    """Cyclic and acyclic CANopen master I/O for the joint drives."""

    def __init__(
        self,
        bus: can.BusABC,
        ids: protocol.ProtocolIds,
        sync_counter: bool = True,
        on_frame: FrameHook | None = None,
        clock: Callable[[], float] = time.monotonic,
        codec: protocol.PdoCodec | None = None,
        send_grace_s: float = 0.001,
    ) -> None:
        """`send_grace_s`: how long (monotonic) send errors other than a gone interface may
        last before the bus counts as down (a full transmit queue that drains is no loss of
        the bus; one that does not drain within a period is)."""
        self.bus = bus
        self._robot_timed = bool(getattr(bus, "robot_timed", False))  # sr800sim: its waits are robot time
        self.ids = ids
        self.sync_counter_on = sync_counter
        self.on_frame = on_frame
        self.clock = clock  # time base of heartbeat ages: robot time in lockstep, monotonic otherwise
        self.drives = [DriveState(node) for node in self.ids.nodes]
        self.counters = Counters()
        self.sync_counter = 0
        self.syncs_sent = 0  # the emulated plant's clock: one period per SYNC
        self.sync_msg = can.Message(
            arbitration_id=self.ids.sync_id, data=b"\x01" if self.sync_counter_on else b"",
            is_extended_id=False,
        )
        self.use_codec(codec if codec is not None else protocol.PdoCodec.of())
        self.heartbeat_msg = can.Message(
            arbitration_id=self.ids.heartbeat(self.ids.master_node_id),
            data=protocol.encode_heartbeat(protocol.HB_OPERATIONAL), is_extended_id=False,
        )
        self.route: dict[int, tuple[int, int]] = {}
        for i, d in enumerate(self.drives):
            self.route[self.ids.tpdo1(d.node)] = (_KIND_TPDO, i)
            self.route[self.ids.emcy(d.node)] = (_KIND_EMCY, i)
            self.route[self.ids.heartbeat(d.node)] = (_KIND_HEARTBEAT, i)
            self.route[self.ids.sdo_response(d.node)] = (_KIND_SDO, i)
        self.sdo_reply: list[bytes | None] = [None, None]  # each drive's last SDO answer
        self.bus_off = False
        self.bus_down: str | None = None  # why nothing can be sent or received any more
        self.send_grace_s = send_grace_s
        self._failing_since: float | None = None  # monotonic time of the first of a run of send errors
        self.cycle_bits = 0  # bits on the wire since the last SYNC (bus load)
        self.new_emcy: list[tuple[int, int, int]] = []  # (node, code, register) since last look
        # Set while the drives come up: true once a stop is requested, and every wait then
        # raises WaitInterrupted within STOP_CHECK_S (None: waits run to their timeout).
        self.stop_requested: Callable[[], bool] | None = None
        # Set while the drives are configured: every SDO transfer waits until this monotonic
        # time at most instead of its own timeout (the configuration has one bound in seconds).
        self.sdo_deadline: float | None = None

    def use_codec(self, codec: protocol.PdoCodec) -> None:
        """Decode TPDO1 and encode RPDO1 with this mapping's codec from now on (chosen once
        the drives are mapped; per frame it is one struct call)."""
        self.tpdo_length = codec.tpdo_length
        self.tpdo_unpack = codec.unpack
        self.pack_rpdo_into = codec.pack_rpdo_into
        self.rpdo_msgs = [
            can.Message(arbitration_id=self.ids.rpdo1(d.node), data=bytes(codec.rpdo_length),
                        is_extended_id=False)
            for d in self.drives
        ]

    # --- sending -------------------------------------------------------------------------

    def _send(self, msg: can.Message) -> bool:
        try:
            self.bus.send(msg)
        except can.CanError as err:
            self.counters.send_errors += 1
            self._send_failed(err)
            return False
        if self._failing_since is not None:
            self._failing_since = None
        data = msg.data
        n = len(data)
        self.cycle_bits += _BITS_BY_LENGTH[n]
        if self.on_frame is not None:
            self.on_frame(time.monotonic_ns(), msg.arbitration_id, n if n <= 8 else 8, DIR_TX, 0, data)
        return True

    def send_sync(self) -> bool:
        """Start one cycle. Frames already queued are drained first (late ones are counted
        and flag their drive as late for this cycle)."""
        for d in self.drives:  # a late frame drain() finds leaves its drive late, not fresh
            d.late = d.fresh = False
        self.drain()
        self.cycle_bits = 0
        if self.sync_counter_on:  # protocol.next_sync_counter, inline: 1..240, then 1 again
            counter = self.sync_counter
            self.sync_counter = counter = 1 if counter >= 240 else counter + 1
            self.sync_msg.data[0] = counter
        self.syncs_sent += 1
        return self._send(self.sync_msg)

    def send_torques(self, controlword: int, units0: int, units1: int) -> None:
        pack, (msg0, msg1) = self.pack_rpdo_into, self.rpdo_msgs
        pack(msg0.data, 0, controlword, units0)
        pack(msg1.data, 0, controlword, units1)
        self._send(msg0)
        self._send(msg1)

    def send_heartbeat(self) -> None:
        self._send(self.heartbeat_msg)

    def send_nmt(self, command: int, node: int = 0) -> None:
        self._send(can.Message(arbitration_id=self.ids.nmt_id, data=protocol.encode_nmt(command, node),
                               is_extended_id=False))

    def _send_failed(self, err: can.CanError) -> None:
        """A gone interface is the bus lost at once; another error only once it persists."""
        now = time.monotonic()
        if getattr(err, "error_code", None) in BUS_GONE_ERRNOS:
            self._lose_bus("cannot send", err)
        elif self._failing_since is None:
            self._failing_since = now
        elif now - self._failing_since >= self.send_grace_s:
            self._lose_bus(f"send failing for {(now - self._failing_since) * 1e3:.1f} ms", err)

    def _lose_bus(self, what: str, err: can.CanError) -> None:
        if self.bus_down is None:
            self.bus_down = f"{what}: {describe_error(err)}"

    # --- receiving -----------------------------------------------------------------------

    def handle(self, msg: can.Message) -> int:
        """Book one received frame; returns the drive-index bit if it was a fresh TPDO1."""
        data = msg.data
        n = len(data)
        if self.on_frame is not None:
            self.on_frame(time.monotonic_ns(), msg.arbitration_id, n if n <= 8 else 8, DIR_RX,
                          FLAG_ERROR_FRAME if msg.is_error_frame else 0, data)
        if msg.is_error_frame:
            self.counters.error_frames += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self.bus_off = True
            return 0
        self.cycle_bits += _BITS_BY_LENGTH[n]
        route = self.route.get(msg.arbitration_id)
        if route is None or msg.is_extended_id or msg.is_remote_frame:
            self.counters.unknown += 1
            return 0
        kind, i = route
        drive = self.drives[i]
        if kind == _KIND_TPDO:
            if n != self.tpdo_length:
                self.counters.malformed += 1
                return 0
            drive.statusword, drive.position, drive.torque = self.tpdo_unpack(data)
            drive.fresh = True
            return 1 << i
        if kind == _KIND_HEARTBEAT:
            state = protocol.decode_heartbeat(data)
            if state is None:
                self.counters.malformed += 1
                return 0
            drive.heartbeat_state = state
            drive.heartbeat_t = self.clock()
            drive.heartbeat_mono = time.monotonic()
            drive.heartbeats += 1
            drive.bootups += state == protocol.HB_BOOTUP
        elif kind == _KIND_EMCY:
            emcy = protocol.decode_emcy(data)
            if emcy is None:
                self.counters.malformed += 1
                return 0
            self.counters.emcy += 1
            drive.emcy.append((emcy[0], emcy[1]))
            self.new_emcy.append((drive.node, emcy[0], emcy[1]))
        else:
            sdo = protocol.decode_sdo(data)
            if sdo is None:
                self.counters.malformed += 1
                return 0
            self.sdo_reply[i] = bytes(data)
        return 0

    def drain(self) -> None:
        """Handle everything already queued; a TPDO1 here belongs to a past cycle: late."""
        recv = self.bus.recv
        while True:
            try:
                msg = recv(0.0)
            except can.CanError as err:
                self._lose_bus("cannot receive", err)
                return
            if msg is None:
                return
            got = self.handle(msg)
            if got:
                self.counters.late += 1
                drive = self.drives[got >> 1]   # handle() returned the bit 1 << i of drive i
                drive.fresh = False
                drive.late = True

    def collect(self, timeout_s: float) -> int:
        """Wait (bounded) for this cycle's encoder frames; returns the bitmask received."""
        got = 0
        if self.bus_down is not None:  # nothing can come: the cycle does not wait for it
            return got
        recv = self.bus.recv
        deadline = time.perf_counter() + timeout_s
        remaining = timeout_s  # the clock is read again only while frames are still due
        while True:
            try:
                msg = recv(remaining)
            except can.CanError as err:
                self._lose_bus("cannot receive", err)
                break
            if msg is None:
                break
            got |= self.handle(msg)
            if got == 3:
                break
            if self._robot_timed:  # the window is the bus's robot time: the same on any host
                continue
            remaining = deadline - time.perf_counter()
            if remaining < 0.0:
                remaining = 0.0
        return got

    def check_stop(self) -> None:
        """While the drives come up (stop_requested set): WaitInterrupted if a stop was
        requested, BusDown if the bus went away (no start-up step can succeed then)."""
        if self.stop_requested is None:
            return
        if self.stop_requested():
            raise WaitInterrupted("stop requested")
        if self.bus_down is not None:
            raise BusDown(self.bus_down)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Handle frames until predicate() holds or the wall-clock timeout passes (False at
        once once the bus is down); asks check_stop at least every STOP_CHECK_S."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            self.check_stop()
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self.bus_down is not None:
                return False
            try:
                msg = self.bus.recv(min(remaining, STOP_CHECK_S))
            except can.CanError as err:
                self._lose_bus("cannot receive", err)
                continue
            if msg is not None:
                self.handle(msg)
        return True

    # --- SDO -----------------------------------------------------------------------------
    # CiA 301 §7.2.4.3: up to 4 bytes expedited, longer values in 7-byte segments with a
    # toggle bit. What is retried: an initiate that got no answer (the drive may have been
    # busy, or the frame lost), and a segmented transfer whose segment got none, which starts
    # again from its initiate; SDO_RETRIES times at most. An abort is the drive's answer and
    # is never retried; a wrong toggle, an unexpected answer or an oversized upload make the
    # master abort the transfer itself. Every wait is `timeout_s` at most and ends at
    # `sdo_deadline` when one is set.

    def _ask(self, i: int, index: int, sub: int, request: bytes, accept: Callable[[bytes], bool],
             timeout_s: float) -> bytes | None:
        """Send one SDO request of the transfer of object index:sub and wait for an answer
        `accept` takes or an abort of that transfer; None if none came. Answers neither (a late
        one to an earlier request, an abort of another object's) are passed over."""
        node = self.drives[i].node
        self.sdo_reply[i] = None
        self._send(can.Message(arbitration_id=self.ids.sdo_request(node), data=request,
                               is_extended_id=False))
        if self.sdo_deadline is not None:
            timeout_s = min(timeout_s, self.sdo_deadline - time.monotonic())

        def answered() -> bool:
            reply = self.sdo_reply[i]
            if reply is not None and not (_aborts(reply, index, sub) if reply[0] == protocol.SDO_ABORT
                                          else accept(reply)):
                self.sdo_reply[i] = None
            return self.sdo_reply[i] is not None

        if not self.wait_for(answered, timeout_s):
            return None
        reply = self.sdo_reply[i]
        if reply is not None and reply[0] == protocol.SDO_ABORT:
            code = struct.unpack_from("<I", reply, 4)[0]
            raise SdoError(f"node {node}: SDO 0x{index:04X}:{sub} aborted, {protocol.abort_text(code)}",
                           node, code)
        return reply

    def _send_abort(self, i: int, index: int, sub: int, code: int) -> None:
        """Abort the transfer on the wire: the drive forgets it."""
        self._send(can.Message(arbitration_id=self.ids.sdo_request(self.drives[i].node),
                               data=protocol.encode_sdo_abort(index, sub, code), is_extended_id=False))

    def _abort(self, i: int, index: int, sub: int, code: int, what: str) -> SdoError:
        """Abort the transfer on the wire and say why."""
        node = self.drives[i].node
        self._send_abort(i, index, sub, code)
        return SdoError(f"node {node}: SDO 0x{index:04X}:{sub} {what}: aborted by the master, "
                        f"{protocol.abort_text(code)}", node, code)

    def _transfer(self, i: int, index: int, sub: int, once: Callable[[], bytes | None]) -> bytes:
        """`once()` (one whole transfer, None when an answer did not come) with its retries."""
        tries = 0
        while True:
            tries += 1
            result = once()
            if result is not None:
                return result
            out_of_time = self.sdo_deadline is not None and time.monotonic() >= self.sdo_deadline
            if tries > SDO_RETRIES or out_of_time:
                break
        self._send_abort(i, index, sub, protocol.SDO_ABORT_TIMEOUT)
        node = self.drives[i].node
        raise SdoTimeout(f"node {node}: no SDO response to 0x{index:04X}:{sub} "
                       f"({tries} {'try' if tries == 1 else 'tries'})", node, None)

    def sdo_download(self, i: int, index: int, sub: int, value: bytes, timeout_s: float = 0.5) -> None:
        """Write `value` to the drive's object: expedited for 1 to 4 bytes, else segmented."""
        if 1 <= len(value) <= protocol.SDO_EXPEDITED_MAX:
            request = protocol.encode_sdo_download(index, sub, value)
            self._transfer(i, index, sub, lambda: self._ask(i, index, sub, request, _initiated(0x60, request),
                                                               timeout_s))
            return
        self._transfer(i, index, sub, lambda: self._download_segments(i, index, sub, value, timeout_s))

    def _download_segments(self, i: int, index: int, sub: int, value: bytes,
                           timeout_s: float) -> bytes | None:
        request = protocol.encode_sdo_initiate_download(index, sub, len(value))
        if self._ask(i, index, sub, request, _initiated(0x60, request), timeout_s) is None:
            return None
        for segment in protocol.sdo_segments(value):
            toggle = segment[0] & protocol.SDO_TOGGLE
            ack = self._ask(i, index, sub, segment, lambda r: r[0] & 0xE0 == 0x20, timeout_s)
            if ack is None:
                return None
            if ack[0] & protocol.SDO_TOGGLE != toggle:
                raise self._abort(i, index, sub, protocol.SDO_ABORT_TOGGLE, "segment answered out of turn")
        return b""

    def sdo_upload(self, i: int, index: int, sub: int, timeout_s: float = 0.5) -> bytes:
        """Read the drive's object: expedited or segmented, as the drive answers; an upload
        that announces (or sends) more than SDO_MAX_UPLOAD bytes is aborted."""
        return self._transfer(i, index, sub, lambda: self._upload(i, index, sub, timeout_s))

    def _upload(self, i: int, index: int, sub: int, timeout_s: float) -> bytes | None:
        request = protocol.encode_sdo_upload(index, sub)
        reply = self._ask(i, index, sub, request, _initiated(0x40, request), timeout_s)
        if reply is None:
            return None
        command, _, _, data4 = protocol.decode_sdo(reply)  # type: ignore[misc]
        if command & 0x02:
            return protocol.sdo_expedited_payload(command, data4)
        size = struct.unpack("<I", data4)[0] if command & 0x01 else None
        if size is not None and size > SDO_MAX_UPLOAD:
            raise self._abort(i, index, sub, protocol.SDO_ABORT_MEMORY,
                              f"announces {size} bytes, more than {SDO_MAX_UPLOAD}")
        value = bytearray()
        toggle = 0
        while True:
            segment = self._ask(i, index, sub, protocol.encode_sdo_segment_request(toggle),
                                lambda r: protocol.decode_sdo_segment(r) is not None, timeout_s)
            if segment is None:
                return None
            got, chunk, last = protocol.decode_sdo_segment(segment)  # type: ignore[misc]
            if got != toggle:
                raise self._abort(i, index, sub, protocol.SDO_ABORT_TOGGLE, "segment out of turn")
            value += chunk
            if len(value) > (SDO_MAX_UPLOAD if size is None else size):
                raise self._abort(i, index, sub, protocol.SDO_ABORT_LENGTH,
                                  f"sent more than {size if size is not None else SDO_MAX_UPLOAD} bytes")
            if last:
                break
            toggle ^= protocol.SDO_TOGGLE
        if size is not None and len(value) != size:
            raise self._abort(i, index, sub, protocol.SDO_ABORT_LENGTH,
                              f"sent {len(value)} bytes, announced {size}")
        return bytes(value)


def _aborts(reply: bytes, index: int, sub: int) -> bool:
    """Whether an abort frame ends the transfer of index:sub: its multiplexer names it, or is
    0000:0 (what some drives send once a segmented transfer is under way)."""
    got = reply[1:4]
    return got == struct.pack("<HB", index, sub) or got == b"\x00\x00\x00"


def _initiated(scs: int, request: bytes) -> Callable[[bytes], bool]:
    """Whether an answer is the initiate response `scs` (top 3 bits) to `request`'s object."""
    return lambda reply: reply[0] & 0xE0 == scs and reply[1:4] == request[1:4]
