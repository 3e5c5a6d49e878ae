"""Single-producer / single-consumer ring of fixed-size slots in POSIX shared memory.

Why a ring in shared memory: the control loop must hand every cycle's record to the MCAP
writer without blocking and without sharing a GIL with it (docs/design.md §6). A slot is one
numpy structured element, so a push is one memcpy into the shared segment plus an 8-byte
index store; the writer process maps the same segment and reads whole runs of slots at once.

Layout of the segment: a 192-byte header of three u64 counters, each on its own 64-byte
cache line (head = slots ever written, tail = slots ever read, dropped = pushes refused
because the ring was full), then `capacity` slots. Counters only grow; a slot index is the
counter modulo `capacity`. The producer writes the slot and then publishes it by storing
head; the consumer reads head, copies the slots, then stores tail. On x86-64 (total store
order) that is enough; aligned 8-byte stores are atomic there. The dropped counter lives in
the segment so the writer can report it even if the producer dies.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable
from multiprocessing import resource_tracker, shared_memory

import numpy as np

_HEADER = 192
_HEAD, _TAIL, _DROPPED = 0, 8, 16  # index of each u64 counter in the header


class Ring:
    """A fixed-capacity SPSC ring of `dtype` slots; `create` it in one process, `attach` in the other."""

    def __init__(self, shm: shared_memory.SharedMemory, dtype: np.dtype, capacity: int, owner: bool):
        self.shm = shm
        self.dtype = np.dtype(dtype)
        self.capacity = capacity
        self._owner = owner
        self._ctr = shm.buf[:_HEADER].cast("Q")  # memoryview stores cost less than numpy's
        self._buf = shm.buf
        self._itemsize = self.dtype.itemsize
        self.slots = np.ndarray((capacity,), dtype=self.dtype, buffer=shm.buf, offset=_HEADER)
        # Producer-side caches: the producer is the only writer of head, so it never has to
        # read it back, and it re-reads tail only when the cached value says "full".
        self._head = int(self._ctr[_HEAD])
        self._tail_seen = int(self._ctr[_TAIL])

    @classmethod
    def create(cls, dtype: np.dtype, capacity: int) -> Ring:
        if capacity < 1:
            raise ValueError("ring capacity must be >= 1")
        size = _HEADER + capacity * np.dtype(dtype).itemsize
        shm = shared_memory.SharedMemory(create=True, size=size)
        shm.buf[:_HEADER] = bytes(_HEADER)
        return cls(shm, dtype, capacity, owner=True)

    @classmethod
    def attach(cls, name: str, dtype: np.dtype, capacity: int) -> Ring:
        """Map a ring created by another, unrelated process (not a multiprocessing child).

        The creating process owns the segment's lifetime (its resource tracker unlinks it if it
        dies). Before 3.13 attaching registers the name with this process's own tracker, which
        would unlink the segment, and warn, when this process exits: undo that.
        """
        if sys.version_info >= (3, 13):
            shm = shared_memory.SharedMemory(name=name, track=False)
        else:
            shm = shared_memory.SharedMemory(name=name)
            resource_tracker.unregister(shm._name, "shared_memory")
        return cls(shm, dtype, capacity, owner=False)

    @property
    def name(self) -> str:
        return self.shm.name

    # -- producer side ------------------------------------------------------------------

    def push(self, item: np.ndarray) -> bool:
        """Copy one element into the next slot; False (and count a drop) if the ring is full."""
        return self.pack(self._put, item)

    def _put(self, _buf: memoryview, offset: int, item: np.ndarray) -> None:
        self.slots[(offset - _HEADER) // self._itemsize] = item

    def pack(self, pack_into: Callable[..., None], *values: object) -> bool:
        """Fill the next slot in place with `pack_into(buffer, offset, *values)` (a struct's:
        cheaper than building a numpy element for a CAN frame); False (and count a drop) if
        the ring is full."""
        head = self._head
        if head - self._tail_seen >= self.capacity:
            self._tail_seen = int(self._ctr[_TAIL])
            if head - self._tail_seen >= self.capacity:
                self._ctr[_DROPPED] += 1
                return False
        pack_into(self._buf, _HEADER + (head % self.capacity) * self._itemsize, *values)
        self._head = head + 1
        self._ctr[_HEAD] = head + 1
        return True

    def free(self) -> int:
        return self.capacity - (self._head - int(self._ctr[_TAIL]))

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

    def pending(self) -> int:
        return int(self._ctr[_HEAD]) - int(self._ctr[_TAIL])

    @property
    def dropped(self) -> int:
        return int(self._ctr[_DROPPED])

    @property
    def pushed(self) -> int:
        return int(self._ctr[_HEAD])

    # -- lifetime -------------------------------------------------------------------------

    def close(self) -> None:
        """Unmap; the creating process also unlinks the segment. Idempotent."""
        if self.shm is None:
            return
        # The numpy views hold exports of shm.buf; drop them before closing the mapping.
        self._ctr.release()
        self._ctr = None
        self._buf = None
        self.slots = None
        shm, self.shm = self.shm, None
        try:
            shm.close()
        except BufferError:
            return  # a caller still holds a view; the mapping goes away with the process
        if self._owner:
            with contextlib.suppress(FileNotFoundError):
                shm.unlink()
