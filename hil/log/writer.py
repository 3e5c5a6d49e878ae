"""The log writer process: drains the loop's shared-memory rings in batches into the MCAP file
it owns (`hil.log.boot` starts it, `hil.log.logger.CycleLogger` feeds and watches it).

Crash safety: the writer closes a chunk (a flush) whenever it reaches log.chunk_size
(≤ 256 KiB, by its own count of what it added) or FLUSH_S of wall time has passed, so a
crash loses at most about FLUSH_S plus one poll. Between flushes nothing reaches the file
(the mcap library's own chunk limit is set above the writer's), so after each flush it can
publish in shared memory how many records the file holds (a flush cut short may leave
one more readable chunk).
If the bridge dies (even by SIGKILL) the writer sees its pipe reach EOF or its parent
change, drains what is left in the rings, and finishes the file with exit reason
"bridge process died".
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import socket
import sys
import time
from typing import Any

import numpy as np

from hil.log import arm3d, livefeed, mcapio
from hil.log import channels as ch
from hil.log.boot import MAX_FDS
from hil.log.ring import Ring

FLUSH_S = 0.5          # wall time between forced chunk flushes in the writer
POLL_S = 0.005         # writer sleep between drains: batches of ~5 ms of data, and the CPU
                       # (often the loop's SMT sibling) left alone in between
CATCH_UP_ITEMS = 4096  # a drain this big means the writer is behind: drain again at once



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


class RingWriter:
    """Drains the rings into a LogWriter. One instance per log: in the writer process, or on the
    loop's own thread (InlineCycleLogger)."""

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
            self.out.write(ch.EVENTS, evt, self.out.time_origin_ns)
            self.chunk_bytes += len(evt) * _JSON_MESSAGE_BOUND
        n += len(evt)
        recs = self.rings["records"].pop_all(self.batch)
        while len(recs):
            self.out.write(ch.CYCLE, recs)
            self.chunk_bytes += len(recs) * (recs.dtype.itemsize + _MESSAGE_OVERHEAD)
            if self.js_every:
                sel = recs[recs["k"] % self.js_every == 0]
                if len(sel):
                    self.out.write(ch.JOINT_STATES, sel, self.job["joint_names"], self.out.time_origin_ns)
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
        w = RingWriter(job)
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


def _write_until_closed(w: RingWriter, stdin: Any, parent_pid: int) -> dict:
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

