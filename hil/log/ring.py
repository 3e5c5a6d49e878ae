"""Single-producer / single-consumer ring of fixed-size slots in shared memory.

Why a ring in shared memory: the control loop must hand every cycle's record to the MCAP
writer without blocking and without sharing a GIL with it (docs/design.md §6). A slot is one
numpy structured element, so a push is one memcpy into the shared segment plus an 8-byte
index store; the writer process maps the same segment and reads whole runs of slots at once.

Why memfd: the segment is an anonymous memory file (`os.memfd_create`), never a name in
/dev/shm. The writer maps it through the file descriptor it inherits, so nothing outlives the
last process that maps it: `kill -9` of the whole process group leaks no memory, and no
resource tracker process is needed.

Layout of the segment: a 192-byte header of u64 counters on three 64-byte cache lines: the
producer's (head = slots ever written, dropped = pushes refused because the ring was full),
the consumer's (tail = slots ever read, and what it has made durable: `set_durable`), and
one more. Counters only grow; a slot index is the counter modulo `capacity`. The producer
writes the slot and then publishes it by storing head; the consumer reads head, copies the
slots, then stores tail. On x86-64 (total store order) that is enough; aligned 8-byte stores
are atomic there. The dropped counter lives in the segment so the writer can report it even
if the producer dies, and the durable marks so the producer can say what the writer kept
even if the writer dies.
"""

from __future__ import annotations

import contextlib
import mmap
import os
from collections.abc import Callable
from typing import Any

import numpy as np

_HEADER = 192
_HEAD, _DROPPED = 0, 1            # u64 indices: the producer's cache line (bytes 0-63)
_TAIL, _DURABLE = 8, 9            # the consumer's line (bytes 64-127): tail, then 2 durable marks


# Ring.packer's put, written out for its arity ({values} = v0, v1, …), how it fills the slot
# at `offset` ({store}: a struct's pack_into, or push's copy of an item's bytes) and what a
# full ring makes of it ({full}: a drop, counted, or try_push's None).
_DROP = "ring._ctr[_DROPPED] += 1\n        return False"
_PUT = """
def put({values}):
    if not ring.producing:
        return False
    head = ring._head
    if head - ring._tail_seen >= capacity and not ring.has_room():  # looks only when full
        {full}
    offset = _HEADER + (head % capacity) * itemsize
    {store}
    ring._head = head + 1
    ring._ctr[_HEAD] = head + 1
    return True
"""


class Ring:
    """A fixed-capacity SPSC ring of `dtype` slots; `create` it in one process, `attach` its
    file descriptor (`fd`, inherited) in the other."""

    def __init__(self, mem: mmap.mmap, fd: int, dtype: np.dtype, capacity: int) -> None:
        self._mem = mem
        self.fd = fd
        self.dtype = np.dtype(dtype)
        self.capacity = capacity
        self._ctr = memoryview(mem)[:_HEADER].cast("Q")  # memoryview stores cost less than numpy's
        self._buf = mem
        self._itemsize = self.dtype.itemsize
        self.slots = np.ndarray((capacity,), dtype=self.dtype, buffer=mem, offset=_HEADER)
        # Producer-side caches: the producer is the only writer of head, so it never has to
        # read it back, and it re-reads tail only when the cached value says "full".
        self._head = int(self._ctr[_HEAD])
        self._tail_seen = int(self._ctr[_TAIL])
        self.producing = True  # False: every push is refused, uncounted (the consumer is gone)
        # push(item): one element of the ring's dtype (a 0-d array or a scalar of it) copied
        # into the next slot as bytes (a memcpy: a third of numpy's element copy); False (and
        # a drop counted) if the ring is full. A put of its own, not a method around one: the
        # loop pushes a record every cycle.
        copy = "ring._buf[offset : offset + itemsize] = v0"
        self.push: Callable[[np.ndarray], bool] = self._put_maker("v0", copy, None)
        # try_push(item): push, but a full ring is None and no drop (a blocking producer waits
        # for room, then pushes): the room is looked at by the push itself, not once more before.
        self.try_push: Callable[[np.ndarray], bool | None] = self._put_maker("v0", copy, None, "return None")

    @classmethod
    def create(cls, dtype: np.dtype, capacity: int) -> Ring:
        """A new ring in an anonymous memory file; its `fd` is inheritable (pass it to the
        other process with Popen's pass_fds)."""
        if capacity < 1:
            raise ValueError("ring capacity must be >= 1")
        size = _HEADER + capacity * np.dtype(dtype).itemsize
        fd = os.memfd_create("hil-ring", os.MFD_CLOEXEC)
        try:
            os.ftruncate(fd, size)  # a fresh memory file reads as zeros: the counters start at 0
            mem = _map(fd, size)
        except OSError:
            os.close(fd)
            raise
        return cls(mem, fd, dtype, capacity)

    @classmethod
    def attach(cls, fd: int, dtype: np.dtype, capacity: int) -> Ring:
        """Map a ring another process created, through its file descriptor."""
        return cls(_map(fd, _HEADER + capacity * np.dtype(dtype).itemsize), fd, dtype, capacity)

    # -- producer side ------------------------------------------------------------------

    def packer(self, pack_into: Callable[..., None], arity: int) -> Callable[..., bool]:
        """`put(v0, …)` of `arity` values: fills the next slot with `pack_into(buffer, offset,
        v0, …)` (a struct's: cheaper than building a numpy element for a CAN frame) and
        publishes it; False if the ring is full (a drop, counted), closed or no longer
        producing. One call a slot: the loop logs five frames a cycle through one. Made for its
        arity (`_PUT`): a star-call would build a tuple and miss the vectorcall, ~110 ns a slot."""
        values = ", ".join(f"v{i}" for i in range(arity))
        return self._put_maker(values, f"pack_into(ring._buf, offset, {values})", pack_into)

    def _put_maker(self, values: str, store: str, pack_into: Callable[..., None] | None,
                   full: str = _DROP) -> Callable[..., Any]:
        env = {"ring": self, "capacity": self.capacity, "itemsize": self._itemsize,
               "pack_into": pack_into, "_HEADER": _HEADER, "_HEAD": _HEAD, "_DROPPED": _DROPPED}
        exec(_PUT.format(values=values, store=store, full=full), env)
        return env["put"]

    def has_room(self) -> bool:
        """Whether a push now finds a free slot (the consumer's tail is read only when the
        cached one says full)."""
        if self._head - self._tail_seen < self.capacity:
            return True
        self._tail_seen = int(self._ctr[_TAIL])
        return self._head - self._tail_seen < self.capacity

    # -- consumer side ------------------------------------------------------------------

    def pop_all(self, limit: int | None = None) -> np.ndarray:
        """Copy out every published slot (at most `limit`) in order and release them."""
        tail = int(self._ctr[_TAIL])
        n = int(self._ctr[_HEAD]) - tail
        if limit is not None:
            n = min(n, limit)
        if n <= 0:
            return self.slots[:0].copy()
        start = tail % self.capacity
        end = start + n
        if end <= self.capacity:
            out = self.slots[start:end].copy()
        else:
            out = np.concatenate((self.slots[start:], self.slots[: end - self.capacity]))
        self._ctr[_TAIL] = tail + n
        return out

    def set_durable(self, items: int, t_ns: int) -> None:
        """The consumer says what it has made durable: how many items, and the time stamp of
        the last one."""
        self._ctr[_DURABLE], self._ctr[_DURABLE + 1] = items, t_ns

    @property
    def durable(self) -> tuple[int, int]:
        """The consumer's last `set_durable` (zeros before it)."""
        return int(self._ctr[_DURABLE]), int(self._ctr[_DURABLE + 1])

    def pending(self) -> int:
        return int(self._ctr[_HEAD]) - int(self._ctr[_TAIL])

    @property
    def dropped(self) -> int:
        return int(self._ctr[_DROPPED])

    @property
    def pushed(self) -> int:
        return int(self._ctr[_HEAD])

    @property
    def popped(self) -> int:
        return int(self._ctr[_TAIL])

    # -- lifetime -------------------------------------------------------------------------

    def close(self) -> None:
        """Unmap and close the descriptor; the memory goes when no process maps it. Idempotent."""
        if self._mem is None:
            return
        self.producing = False
        # The numpy views hold exports of the mapping; drop them before closing it.
        self._ctr.release()
        self._ctr = None
        self._buf = None
        self.slots = None
        mem, self._mem = self._mem, None
        with contextlib.suppress(BufferError):  # a caller still holds a view: the mapping goes
            mem.close()                          # away with it, or with the process
        os.close(self.fd)


def _map(fd: int, size: int) -> mmap.mmap:
    """The segment mapped with its pages allocated and in the page table from the start
    (MAP_POPULATE): otherwise the producer takes a page fault on the first write to each
    of the rings' ~3,000 pages, inside the loop (a lockstep run's first pass through them
    showed as 2-3x more cycles over 1.5x the median cycle)."""
    return mmap.mmap(fd, size, flags=mmap.MAP_SHARED | mmap.MAP_POPULATE)
