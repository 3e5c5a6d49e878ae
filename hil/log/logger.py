"""The loop side of logging: `CycleLogger` copies each item into shared-memory rings that the
MCAP writer process (`hil.log.writer`) drains, and watches that writer.

Why a process and rings: an MCAP writer in the control process would share its GIL and
compress chunks (milliseconds) on a thread the loop waits for (docs/design.md §6-7). Here the
loop only copies fixed-size items into shared-memory rings (`hil.log.ring`), a few hundred ns
each, and never waits; what does not fit is counted. The writer process (a fresh
interpreter: no state or locks inherited from the real-time process) owns the MCAP file.

If the writer dies, fails (a full disk) or stalls, the loop side notices within CHECK_EVERY
records (`record` raises LogLost once, the loop makes it a safe stop) and says how many
records the file keeps at least (the writer's last flush, published in shared memory). If
the bridge dies instead, the writer finishes the file (`hil.log.writer`); if both die, the
file is unfinished and `hil recover` repairs it. `InlineCycleLogger` runs the same writer on
the loop's own thread, for sweeps.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from configs import Config, to_dict
from hil.log import arm3d, livefeed, logfile
from hil.log import channels as ch
from hil.log.boot import WriterBoot
from hil.log.interface import LogLost
from hil.log.logfile import LogFile
from hil.log.record import CYCLE_DTYPE
from hil.log.ring import Ring

if TYPE_CHECKING:  # the writer (and mcap's) is imported only where a run writes inline
    from hil.log.writer import RingWriter

CLOSE_TIMEOUT_S = 30.0  # close() waits at most this long for the writer to finish the file
CHECK_EVERY = 100      # records between two looks at the writer (0.1 s at 1 kHz): cheap and bounded
WRITER_STALL_S = 5.0   # a writer that takes nothing from a non-empty ring for this long is stuck
                       # (the default rings hold ~16 s, so nothing is dropped before it counts)


@dataclass(frozen=True)
class RingSizes:
    """Slots per ring. Defaults hold ~16 s of a 1 kHz loop, so a writer stall of seconds
    (disk, a chunk flush, a busy CPU) is absorbed without drops."""

    records: int = 16384
    frames: int = 131072
    weights: int = 4096
    events: int = 1024


class CycleLogger:
    """The `hil.log.interface.Logger` of a run: cheap, never blocking (unless asked to),
    counting what it drops.

    `blocking=True` makes `record()` wait for room instead of dropping: right for lockstep
    pacing, where there is no deadline and a complete log matters more than speed.
    """

    def __init__(self, rings: dict[str, Ring], proc: subprocess.Popen | None, raw_frames: bool,
                 blocking: bool):
        self._rings = rings
        self._rec = rings["records"]
        self._frm = rings["frames"]
        self._wts = rings.get("weights")
        self._evt = rings["events"]
        self._put_weights = (None if self._wts is None
                             else self._wts.packer(_weights_packer(self._wts.dtype.itemsize), 3))
        # What the CANopen master calls for each raw frame, in FRAME_STRUCT's order: one call
        self.frame_sink = self._frm.packer(ch.FRAME_STRUCT.pack_into, 6) if raw_frames else None
        self._proc = proc
        self._raw_frames = raw_frames
        self._blocking = blocking
        self._stats: dict[str, Any] | None = None
        self.waited_records = 0  # blocking mode: records that had to wait for room
        self.lost: str | None = None  # why the log ended early, and what it keeps (LogLost's message)
        self._until_check = CHECK_EVERY
        self._tail_seen = -1
        self._progress_at = time.monotonic()

    @classmethod
    def start(cls, path: Path, config: Config, metadata: dict, config_text: str, n_weights: int,
              *, rings: RingSizes | None = None, blocking: bool = False,
              boot: WriterBoot | None = None, log: LogFile | None = None) -> CycleLogger:
        """Create the rings and hand them and the log file to the writer (a process of its own:
        `boot`, booted earlier, or one booted now; or inline when `log.writer` says so);
        returns once the writer has the file. `log`: the file claimed for `path` earlier (a
        run claims it before the bus), else claimed now (`log.overwrite`).

        Raises OSError (one line) if the log file cannot be claimed or the writer cannot write
        it; a file made for it is then removed.
        """
        log = log or logfile.claim(path, config.log.overwrite)
        try:
            logger = cls._start(log.writer_fd(), path, config, metadata, config_text, n_weights,
                                rings or RingSizes(), blocking, boot)
        except BaseException:
            log.discard()
            raise
        log.close()
        return logger

    @classmethod
    def _start(cls, log_fd: int, path: Path, config: Config, metadata: dict, config_text: str,
               n_weights: int, sizes: RingSizes, blocking: bool, boot: WriterBoot | None) -> CycleLogger:
        made = {
            "records": Ring.create(CYCLE_DTYPE, sizes.records),
            "frames": Ring.create(ch.FRAME_DTYPE, sizes.frames),
            "events": Ring.create(ch.EVENT_DTYPE, sizes.events),
        }
        if n_weights > 0:
            made["weights"] = Ring.create(ch.weights_dtype(n_weights), sizes.weights)
        job = {
            "path": str(path),
            "log_fd": log_fd,
            "rings": {k: [r.fd, r.capacity, r.dtype.descr] for k, r in made.items()},
            "config": to_dict(config),
            "metadata": metadata,
            "config_text": config_text,
            "n_weights": n_weights,
            "compression": config.log.compression,
            "chunk_size": config.log.chunk_size,
            "joint_states_every": config.log.joint_states_every,
            "joint_names": [j.name for j in config.joints],
            "avoid_cpu": config.realtime.cpu if config.loop.pacing == "realtime" else None,
            "arm": arm3d.job(config),
            "live": livefeed.job(config),
            "parent_pid": os.getpid(),
        }
        if config.log.writer == "inline":
            if boot is not None:
                boot.cancel()
            return InlineCycleLogger.begin(made, job, config.log.raw_frames)
        boot = boot or WriterBoot()
        proc = boot.proc
        try:
            try:
                boot.hand_over([log_fd, *(r.fd for r in made.values())])
            finally:
                os.close(log_fd)  # the writer has its own now
            _send(proc, job)
            reply = _receive(proc, CLOSE_TIMEOUT_S) or {"error": "writer did not start"}
        except OSError as err:
            reply = {"error": f"writer did not start ({err.strerror})"}
        if "error" in reply:
            proc.kill()
            proc.wait()
            for r in made.values():
                r.close()
            raise OSError(f"log {path}: {reply['error']}")
        return cls(made, proc, config.log.raw_frames, blocking)

    # -- the loop's per-cycle calls --------------------------------------------------------

    def record(self, rec: np.ndarray) -> bool:
        """Hand one 0-d CYCLE_DTYPE record to the writer; False (counted) if the ring is full.

        Every CHECK_EVERY records it looks at the writer, and raises LogLost (once) if the writer
        died, failed or stalled; from then on every call returns False."""
        self._until_check -= 1
        if self._until_check <= 0:
            self._watch(rec)
        if not self._blocking:
            return self._rec.push(rec)
        pushed = self._rec.try_push(rec)
        if pushed is None:  # full: wait for room
            self.waited_records += 1
            while not self._rec.has_room():  # bounded: a writer that takes nothing is stalled
                self._watch(rec)
                time.sleep(0.0002)
            pushed = self._rec.push(rec)
        return pushed

    def frame(self, t_ns: int, can_id: int, data: bytes, direction: int, flags: int = 0) -> bool:
        """One raw classic CAN frame (t_ns on the clock of the record's mono_ns; data beyond 8 bytes
        is cut); False (counted) if the ring is full."""
        if not self._raw_frames:
            return True
        n = len(data)
        return self.frame_sink(t_ns, can_id, n if n <= 8 else 8, direction, flags, data)

    def weights(self, k: int, t: float, w: np.ndarray) -> bool:
        """Decimated NN weights (the caller decimates); False (counted) if full or no weights channel."""
        if self._put_weights is None:
            return False
        return self._put_weights(k, t, w)

    def event(self, t: float, kind: str, detail: str) -> None:
        """A rare event (state change, fault, overrun, safe stop); dropped (counted) if full."""
        self._evt.push(ch.event_slots([(t, kind, detail)])[0])

    @property
    def dropped_records(self) -> int:
        return self._rec.dropped if self._stats is None else self._stats["dropped_records"]

    @property
    def dropped_frames(self) -> int:
        return self._frm.dropped if self._stats is None else self._stats["dropped_frames"]

    @property
    def writer_pid(self) -> int | None:
        return self._proc.pid

    # -- the writer's health -------------------------------------------------------------------

    def _watch(self, rec: np.ndarray) -> None:
        """Raise LogLost (at `rec`'s cycle) if the writer is gone or has taken nothing for
        WRITER_STALL_S."""
        self._until_check = CHECK_EVERY
        code = self._proc.poll()
        if code is None:
            if not self._stalled():
                return
            self._proc.kill()
            self._proc.wait()
            cause = f"log writer stalled (took nothing for {WRITER_STALL_S:g} s), stopped with SIGKILL"
        else:
            cause = self._death_cause(code)
        self._lose(cause)
        raise LogLost(self.lost, int(rec["k"]))

    def _stalled(self) -> bool:
        """Whether the writer has left items in the rings untouched for WRITER_STALL_S."""
        taken = sum(r.popped for r in self._rings.values())
        now = time.monotonic()
        if taken != self._tail_seen or not any(r.pending() for r in self._rings.values()):
            self._tail_seen, self._progress_at = taken, now
            return False
        return now - self._progress_at >= WRITER_STALL_S

    def _death_cause(self, code: int) -> str:
        """The writer's own last word (a failure it reported), else how it ended."""
        reply = _receive(self._proc, 0.0) or {}
        if "failed" in reply:
            return f"log writer failed: {reply['failed']}"
        if code < 0:
            return f"log writer killed by {signal.Signals(-code).name}"
        return f"log writer exited with status {code}"

    def _lose(self, cause: str) -> None:
        """The writer is gone: say why and what the file keeps for sure (what its last flush
        reported; a flush cut short may have left one more readable chunk), and log nothing more."""
        records, t_ns = self._rec.durable
        self.lost = (f"{cause}; the log keeps at least the first {records} cycle records "
                     f"(robot time to {t_ns * 1e-9:.3f} s), unfinished: `hil recover` completes it")
        self.record = self.frame = self.weights = _refuse  # type: ignore[method-assign]
        self.event = _refuse  # type: ignore[method-assign]
        self._frm.producing = False  # and the CANopen master's frame_sink refuses too

    # -- shutdown ------------------------------------------------------------------------------

    def close(self, summary: dict | None = None) -> dict:
        """Let the writer drain the rings, write `summary` and finish the file; return its stats
        (with "error" if the log was lost: then `lost` says why and what it keeps).

        Idempotent and safe on a safe-stop path: it never raises, and a second call returns
        the first call's stats. It waits while the writer makes progress, at most
        CLOSE_TIMEOUT_S, and gives up on a writer stalled for WRITER_STALL_S.
        """
        if self._stats is not None:
            return self._stats
        stats: dict[str, Any] = {}
        if self.lost is None:
            try:
                _send(self._proc, {"summary": dict(summary or {})})
                stats = self._await_stats()
            except OSError:
                self._lose(self._death_cause(self._proc.wait()))
        if self.lost is not None:
            stats = {"error": self.lost}
        if self._proc.poll() is None:
            try:
                self._proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        for stream in (self._proc.stdin, self._proc.stdout):
            with contextlib.suppress(OSError):
                stream.close()
        return self._closed(stats)

    def _closed(self, stats: dict[str, Any]) -> dict[str, Any]:
        """close()'s end: the loop side's counters added, the rings let go, nothing logged any more."""
        stats.setdefault("dropped_records", self._rec.dropped)
        stats.setdefault("dropped_frames", self._frm.dropped)
        stats["waited_records"] = self.waited_records
        # Late calls (a frame callback during bus shutdown) must not touch unmapped rings.
        self.record = self.frame = self.weights = _refuse  # type: ignore[method-assign]
        self.event = _refuse  # type: ignore[method-assign]
        for ring in self._rings.values():
            ring.close()
        self._stats = stats
        return stats

    def _await_stats(self) -> dict:
        """The writer's answer to close(); on death, failure or a stall the log is lost."""
        deadline = time.monotonic() + CLOSE_TIMEOUT_S
        self._tail_seen = -1
        while True:
            reply = _receive(self._proc, 0.1)
            if reply is not None and "failed" not in reply:
                return reply
            if reply is not None or self._proc.poll() is not None:
                code = self._proc.wait()
                self._lose(f"log writer failed: {reply['failed']}" if reply else self._death_cause(code))
                return {}
            if self._stalled() or time.monotonic() > deadline:
                self._proc.kill()
                self._proc.wait()
                self._lose(f"log writer did not finish the file (no progress for {WRITER_STALL_S:g} s "
                           f"or {CLOSE_TIMEOUT_S:g} s in all), stopped with SIGKILL")
                return {}


class InlineCycleLogger(CycleLogger):
    """The writer inside the loop's process, on the loop's own thread: every CHECK_EVERY
    records (and whenever a ring is full) the loop drains the rings into the file itself.

    For lockstep runs on a machine whose every core runs a run (a sweep's workers): the loop
    has no deadline, and a writer process beside each run would take a third of a core, spawn
    an interpreter per run and compete with the other runs. The rings, the records and the
    writer's code are the same as with the writer process, so is the log's content; only its
    chunk boundaries differ. The config refuses it with realtime pacing."""

    def __init__(self, rings: dict[str, Ring], writer: RingWriter, raw_frames: bool):
        super().__init__(rings, None, raw_frames, blocking=True)
        self._writer = writer

    @classmethod
    def begin(cls, rings: dict[str, Ring], job: dict, raw_frames: bool) -> InlineCycleLogger:
        from hil.log.writer import RingWriter

        try:
            writer = RingWriter(job, rings)
        except Exception as err:  # the same one line as a writer process that cannot open the log
            for r in rings.values():
                r.close()
            raise OSError(f"log {job['path']}: {err.__class__.__name__}: {err}") from None
        return cls(rings, writer, raw_frames)

    @property
    def writer_pid(self) -> int | None:
        return os.getpid()

    def _watch(self, rec: np.ndarray) -> None:
        """Drain the rings into the file; a failure (a full disk) loses the log, as a dead
        writer process does."""
        self._until_check = CHECK_EVERY
        try:
            self._writer.drain()
        except Exception as err:
            self._fail(err)
            raise LogLost(self.lost, int(rec["k"])) from None

    def _fail(self, err: Exception) -> None:
        self._writer.abandon()
        self._lose(f"log writer failed: {err.__class__.__name__}: {err}")

    def close(self, summary: dict | None = None) -> dict:
        """Drain, write `summary` and finish the file; never raises (see CycleLogger.close)."""
        if self._stats is not None:
            return self._stats
        stats: dict[str, Any] = {}
        if self.lost is None:
            try:
                stats = self._writer.finish(dict(summary or {}), "close")
            except Exception as err:
                self._fail(err)
        return self._closed({"error": self.lost} if self.lost is not None else stats)


def _weights_packer(itemsize: int) -> Callable[..., None]:
    """pack_into for a weights slot of `itemsize` bytes: k and t packed, then the weights'
    bytes copied (the controller's own contiguous float64 buffer; one of another size does
    not fit the slot and raises): three numpy field stores cost five times as much."""
    head, w_at = ch.WEIGHTS_HEAD.pack_into, ch.WEIGHTS_HEAD.size

    def pack(buf: Any, offset: int, k: int, t: float, w: np.ndarray) -> None:
        head(buf, offset, k, t)
        buf[offset + w_at : offset + itemsize] = w

    return pack


def _refuse(*_args: Any, **_kwargs: Any) -> bool:
    """What the logging calls become after close(): nothing is logged any more."""
    return False


def _send(proc: subprocess.Popen, msg: dict) -> None:
    """One JSON line to the writer's stdin (the bridge's only channel to it)."""
    proc.stdin.write(json.dumps(msg, default=str).encode() + b"\n")
    proc.stdin.flush()


def _receive(proc: subprocess.Popen, timeout: float) -> dict | None:
    """One JSON line from the writer's stdout, or None on timeout / EOF."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    line = proc.stdout.readline() if ready else b""
    return json.loads(line) if line else None
