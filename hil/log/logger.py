"""Logging off the loop's path: the loop-side `CycleLogger` and the MCAP writer process.

Why a process and rings: an MCAP writer in the control process would share its GIL and
compress chunks (milliseconds) on a thread the loop waits for (docs/design.md §6-7). Here the
loop only copies fixed-size items into shared-memory rings (`hil.log.ring`), a few hundred ns
each, and never waits; what does not fit is counted. A writer process (a fresh interpreter:
no state or locks inherited from the real-time process) drains the rings in batches and
owns the MCAP file.

Crash safety: the writer closes a chunk (a flush) whenever it reaches log.chunk_size
(≤ 256 KiB, by its own count of what it added) or FLUSH_S of wall time has passed, so a
crash loses at most about FLUSH_S plus one poll. Between flushes nothing reaches the file
(the mcap library's own chunk limit is set above the writer's), so after each flush it can
publish in shared memory how many records the file holds (a flush cut short may leave
one more readable chunk).
If the bridge dies (even by SIGKILL) the writer sees its pipe reach EOF or its parent
change, drains what is left in the rings, and finishes the file with exit reason
"bridge process died". If the writer dies, fails (a full disk) or stalls, the loop side
notices within CHECK_EVERY records (`record` raises LogLost once, the loop makes it a safe
stop) and says how many records the file keeps at least (its last flush). If both
die, the file is unfinished and `hil recover` repairs it.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from configs import Config, to_dict
from hil.log import arm3d, livefeed, logfile, mcapio
from hil.log import channels as ch
from hil.log.boot import MAX_FDS, WriterBoot
from hil.log.logfile import LogFile
from hil.log.record import CYCLE_DTYPE
from hil.log.ring import Ring

FLUSH_S = 0.5          # wall time between forced chunk flushes in the writer
POLL_S = 0.005         # writer sleep between drains: batches of ~5 ms of data, and the CPU
                       # (often the loop's SMT sibling) left alone in between
CATCH_UP_ITEMS = 4096  # a drain this big means the writer is behind: drain again at once
CLOSE_TIMEOUT_S = 30.0  # close() waits at most this long for the writer to finish the file
CHECK_EVERY = 100      # records between two looks at the writer (0.1 s at 1 kHz): cheap and bounded
WRITER_STALL_S = 5.0   # a writer that takes nothing from a non-empty ring for this long is stuck
                       # (the default rings hold ~16 s, so nothing is dropped before it counts)


class LogLost(Exception):
    """The writer died, failed or stalled during the run: the log ends early; the message names
    the cause and says how much of the run the log keeps. `k`: the cycle whose record found it."""

    def __init__(self, message: str, k: int) -> None:
        super().__init__(message)
        self.k = k


@dataclass(frozen=True)
class RingSizes:
    """Slots per ring. Defaults hold ~16 s of a 1 kHz loop, so a writer stall of seconds
    (disk, a chunk flush, a busy CPU) is absorbed without drops."""

    records: int = 16384
    frames: int = 131072
    weights: int = 4096
    events: int = 1024


class CycleLogger:
    """What the loop calls: cheap, never blocking (unless asked to), counting what it drops.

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
        if self._blocking and not self._rec.has_room():
            self.waited_records += 1
            while not self._rec.has_room():  # bounded: a writer that takes nothing is stalled
                self._watch(rec)
                time.sleep(0.0002)
        return self._rec.push(rec)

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

    def __init__(self, rings: dict[str, Ring], writer: _Writer, raw_frames: bool):
        super().__init__(rings, None, raw_frames, blocking=True)
        self._writer = writer

    @classmethod
    def begin(cls, rings: dict[str, Ring], job: dict, raw_frames: bool) -> InlineCycleLogger:
        try:
            writer = _Writer(job, rings)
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


# ---------------------------------------------------------------------------------------------
# The writer process


def _detach_from_loop(avoid_cpu: int | None) -> None:
    """Never compete with the loop: ignore the terminal's signals (blocked since the spawn; the
    bridge decides when the log ends), drop any inherited real-time policy, and leave the
    loop's CPU alone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        cpus = os.sched_getaffinity(0)
        if avoid_cpu is not None and len(cpus) > 1 and avoid_cpu in cpus:
            os.sched_setaffinity(0, cpus - {avoid_cpu})
    except (OSError, AttributeError):
        pass


# The writer's count of a chunk's bytes, from above: an MCAP message record's opcode, length,
# channel id, sequence, two times and a CDR header (or a batch's prefix) per message; a JSON
# message (an event, a joint state) at most this many bytes.
_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8 + 8
_JSON_MESSAGE_BOUND = 512


class _Writer:
    """Drains the rings into a LogWriter. One instance per log, inside the writer process."""

    def __init__(self, job: dict, rings: dict[str, Ring] | None = None):
        """`rings`: the loop's own (an inline writer); else attached from the job's descriptors.
        The log's descriptor is the LogWriter's first, so a failure after it closes it too."""
        self.job = job
        self.chunk_limit = job["chunk_size"]  # the writer closes its chunks; mcap's limit is a backstop
        self.out = mcapio.LogWriter(job["log_fd"], job["compression"], 2 * self.chunk_limit,
                                    job["arm"]["time_origin_ns"])
        self.own_rings = rings is None  # closed by finish() or abandon(), else by their owner
        self.rings = rings or {k: Ring.attach(fd, _dtype(descr), cap)
                               for k, (fd, cap, descr) in job["rings"].items()}
        self.live = livefeed.LiveFeed(job["live"], job["arm"]) if job["live"] else None
        self.js_every = max(0, job["joint_states_every"])
        self.out.add_standard_channels(ch.LogShape(job["n_weights"], self.js_every > 0))
        meta = dict(job["metadata"])
        meta["format"] = ch.LOG_FORMAT
        meta["config"] = job["config"]
        meta["n_weights"] = job["n_weights"]
        meta["time_origin_ns"] = job["arm"]["time_origin_ns"]
        self.out.metadata(ch.METADATA_NAME, meta)
        self.arm = arm3d.ArmLog(self.out, job["arm"])
        self.out.attachment(*ch.CONFIG_ATTACHMENT, job["config_text"].encode())
        # Robot time of the last record written, and its monotonic time: frame batches are
        # stamped with the robot time their first frame corresponds to (see docs/logs.md).
        self.anchor_t_ns = 0
        self.anchor_mono = None
        self.last_flush = time.monotonic()
        self.unflushed = 0
        self.chunk_bytes = 0  # what the open chunk holds, counted from above (_MESSAGE_OVERHEAD)
        # records a chunk's worth holds (each with its joint state and scene share at most twice)
        self.batch = max(1, self.chunk_limit // (2 * (self.rings["records"].slots.dtype.itemsize
                                                     + _MESSAGE_OVERHEAD)))
        self.frames_batch = max(1, self.chunk_limit // (2 * self.rings["frames"].slots.dtype.itemsize))
        self.frames_written = 0
        self.flush()

    def _close_full_chunk(self) -> None:
        """Close the open chunk once it holds chunk_size: a writer far behind (its ring full)
        writes many chunks, never one that holds the whole ring (a reader bounds a chunk)."""
        if self.chunk_bytes >= self.chunk_limit:
            self.flush()

    def flush(self) -> None:
        """Everything written so far to the OS, then say so in shared memory: how many records
        the file holds and the robot time of the last one (what survives this process)."""
        self.out.flush()
        self.chunk_bytes = 0
        self.rings["records"].set_durable(self.out.counts.get(ch.CYCLE.topic, 0), self.anchor_t_ns)

    def drain(self) -> int:
        """Write whatever the rings hold; returns how many items were written."""
        n = 0
        evt = self.rings["events"].pop_all()
        if len(evt):
            self.out.write(ch.EVENTS, evt)
            self.chunk_bytes += len(evt) * _JSON_MESSAGE_BOUND
        n += len(evt)
        recs = self.rings["records"].pop_all(self.batch)
        while len(recs):
            self.out.write(ch.CYCLE, recs)
            self.chunk_bytes += len(recs) * (recs.dtype.itemsize + _MESSAGE_OVERHEAD)
            if self.js_every:
                sel = recs[recs["k"] % self.js_every == 0]
                if len(sel):
                    self.out.write(ch.JOINT_STATES, sel, self.job["joint_names"])
                    self.chunk_bytes += len(sel) * _JSON_MESSAGE_BOUND
            self.chunk_bytes += self.arm.write(recs)
            last = recs[-1]
            self.anchor_t_ns = ch.robot_ns(float(last["t"]))
            self.anchor_mono = int(last["mono_ns"])
            n += len(recs)
            if self.live is not None:
                self.live.feed(recs, evt)
                evt = evt[:0]
            self._close_full_chunk()
            recs = self.rings["records"].pop_all(self.batch)
        frames = self.rings["frames"].pop_all(self.frames_batch)
        while len(frames):
            first = int(frames["t_ns"][0])
            log_time = 0 if self.anchor_mono is None else max(0, self.anchor_t_ns + first - self.anchor_mono)
            self.out.write(ch.FRAMES, frames, log_time)
            self.chunk_bytes += (len(frames) * frames.dtype.itemsize
                                 + -(-len(frames) // ch.FRAMES_PER_MESSAGE) * _MESSAGE_OVERHEAD)
            self.frames_written += len(frames)
            n += len(frames)
            self._close_full_chunk()
            frames = self.rings["frames"].pop_all(self.frames_batch)
        if "weights" in self.rings:
            w = self.rings["weights"].pop_all()
            if len(w):
                self.out.write(ch.WEIGHTS, w)
                self.chunk_bytes += len(w) * (w.dtype.itemsize + _MESSAGE_OVERHEAD)
                n += len(w)
        if self.live is not None and len(evt):
            self.live.feed(recs, evt)
        self.unflushed += n
        now = time.monotonic()
        if self.unflushed and (now - self.last_flush >= FLUSH_S or self.chunk_bytes >= self.chunk_limit):
            self.flush()
            self.unflushed = 0
            self.last_flush = now
        return n

    def abandon(self) -> None:
        """After a failed write: nothing more reaches the file, and the rings are let go."""
        self.out.abandon()
        self._release_rings()

    def _release_rings(self) -> None:
        if self.own_rings:
            for r in self.rings.values():
                r.close()

    def finish(self, summary: dict, finished_by: str) -> dict:
        while self.drain():
            pass
        self.arm.finish()
        stats = {
            "records": self.out.counts.get(ch.CYCLE.topic, 0),
            "frames": self.frames_written,
            "events": self.out.counts.get(ch.EVENTS.topic, 0),
            "weights": self.out.counts.get(ch.WEIGHTS.topic, 0),
            "joint_states": self.out.counts.get(ch.JOINT_STATES.topic, 0),
            "dropped_records": self.rings["records"].dropped,
            "dropped_frames": self.rings["frames"].dropped,
            "dropped_events": self.rings["events"].dropped,
            "dropped_weights": self.rings["weights"].dropped if "weights" in self.rings else 0,
            "finished_by": finished_by,
            **(self.live.close() if self.live is not None else {}),
        }
        full = dict(summary)
        for key, value in stats.items():
            full.setdefault(key, value)
        stats["path"] = self.job["path"]
        stats["bytes"] = self.out.finish(full)
        self._release_rings()
        return stats


def _dtype(descr: list) -> np.dtype:
    """numpy dtype from its JSON-transported `descr` (lists back to tuples)."""
    return np.dtype([(f[0], f[1], tuple(f[2])) if len(f) > 2 else (f[0], f[1]) for f in descr])


def _parent_gone(parent: int) -> bool:
    return os.getppid() != parent


def _say(stdout: Any, msg: dict) -> None:
    """One JSON line to the bridge (it may be gone: then nobody is listening)."""
    with contextlib.suppress(OSError):
        stdout.write(json.dumps(msg, default=str).encode() + b"\n")
        stdout.flush()


def writer_main(sock_fd: int) -> int:
    """Entry point of the writer process (`WriterBoot`): the rings' descriptors on the socket
    `sock_fd`, the job on stdin, stats on stdout.

    A failure while writing (a full disk, an I/O error) goes to the bridge as one line
    {"failed": ...}, and the process ends at once, without writing anything more."""
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    with socket.socket(fileno=sock_fd) as sock:
        try:
            _, fds, _, _ = socket.recv_fds(sock, 1, MAX_FDS)
        except OSError:
            fds = []
    if not fds:
        return 1  # cancelled before the hand-over (WriterBoot.cancel): there is no job
    line = stdin.readline()
    if not line:
        return 1
    job = json.loads(line)
    job["log_fd"] = fds[0]  # the descriptors' numbers in this process: the log's, then the rings'
    for slot, fd in zip(job["rings"].values(), fds[1:], strict=True):
        slot[0] = fd  # the descriptor's number in this process
    _detach_from_loop(job["avoid_cpu"])
    try:
        w = _Writer(job)
    except Exception as err:  # any failure to open the log goes back to start() as one line
        _say(stdout, {"error": f"{err.__class__.__name__}: {err}"})
        return 1
    _say(stdout, {"ok": os.getpid()})
    try:
        stats = _write_until_closed(w, stdin, job["parent_pid"])
    except Exception as err:
        _say(stdout, {"failed": f"{err.__class__.__name__}: {err}"})
        os._exit(1)  # no buffered bytes may reach the file after the failure
    _say(stdout, stats)
    return 0


def _write_until_closed(w: _Writer, stdin: Any, parent_pid: int) -> dict:
    """Drain until close() or the bridge's death, then finish the file; returns the stats."""
    died = {"exit_reason": "bridge process died"}
    while True:
        busy = w.drain()
        # select() on stdin is both the idle sleep and the wait for close(); EOF there (or a
        # new parent) means the bridge died and the writer finishes the file on its own.
        ready, _, _ = select.select([stdin], [], [], 0 if busy >= CATCH_UP_ITEMS else POLL_S)
        if ready:
            line = stdin.readline()
            summary, finished_by = (json.loads(line)["summary"], "close") if line else (died, "parent_died")
            break
        if _parent_gone(parent_pid):
            summary, finished_by = died, "parent_died"
            break
    return w.finish(summary, finished_by)

