"""hil/log/ring.py: the shared-memory ring: order, wraparound, full -> counted drops, never
corrupt data."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.log.channels import FRAME_DTYPE, FRAME_STRUCT
from hil.log.record import CYCLE_DTYPE, new_record
from hil.log.ring import Ring


def _rec(k: int) -> np.ndarray:
    r = new_record()
    r["k"] = k
    r["t"] = k * 1e-3
    r["q"] = (k, -k)
    return r


def test_push_pop_in_order_and_wraparound():
    ring = Ring.create(CYCLE_DTYPE, 8)
    try:
        got = []
        for k in range(100):
            assert ring.push(_rec(k))
            if k % 3 == 2:
                got.extend(ring.pop_all()["k"].tolist())
        got.extend(ring.pop_all()["k"].tolist())
        assert got == list(range(100))
        assert ring.dropped == 0
    finally:
        ring.close()


def test_full_ring_drops_and_counts_without_overwriting():
    ring = Ring.create(CYCLE_DTYPE, 4)
    try:
        results = [ring.push(_rec(k)) for k in range(10)]
        assert results == [True] * 4 + [False] * 6
        assert ring.dropped == 6
        out = ring.pop_all()
        assert out["k"].tolist() == [0, 1, 2, 3]
        assert out["q"][:, 1].tolist() == [0, -1, -2, -3]
        assert ring.push(_rec(99))
        assert ring.pop_all()["k"].tolist() == [99]
    finally:
        ring.close()


def test_try_push_on_a_full_ring_is_none_and_no_drop():
    """The blocking logger's push: a full ring says so (None) without counting a drop, and
    the item goes in once the consumer has made room."""
    ring = Ring.create(CYCLE_DTYPE, 4)
    try:
        results = [ring.try_push(_rec(k)) for k in range(6)]
        assert results == [True] * 4 + [None] * 2 and ring.dropped == 0
        assert ring.pop_all()["k"].tolist() == [0, 1, 2, 3]
        assert ring.try_push(_rec(7)) is True and ring.pop_all()["k"].tolist() == [7]
        ring.producing = False
        assert ring.try_push(_rec(8)) is False and ring.dropped == 0
    finally:
        ring.close()


def test_attach_sees_what_the_creator_pushed_and_shares_counters():
    ring = Ring.create(FRAME_DTYPE, 16)
    other = Ring.attach(os.dup(ring.fd), FRAME_DTYPE, 16)
    put = ring.packer(FRAME_STRUCT.pack_into, 6)
    try:
        for i in range(20):
            assert put(i, 0x180 + i, 2, 0, 0, b"\xab\xcd") == (i < 16)
        out = other.pop_all()
        assert out["t_ns"].tolist() == list(range(16))
        assert bytes(out["data"][3][:2]) == b"\xab\xcd" and out["dlc"][3] == 2
        assert other.dropped == 4
        assert put(99, 0x180, 0, 0, 0, b"")  # the consumer's tail
        # is visible to the producer
    finally:
        other.close()
        ring.close()


@settings(max_examples=60)
@given(capacity=st.integers(1, 9), ops=st.lists(st.integers(0, 12), min_size=1, max_size=40))
def test_any_interleaving_loses_only_counted_items(capacity, ops):
    """ops: alternately a burst of n pushes and a pop of at most n slots."""
    ring = Ring.create(CYCLE_DTYPE, capacity)
    try:
        accepted, popped, k = [], [], 0
        for i, n in enumerate(ops):
            if i % 2 == 0:
                for _ in range(n):
                    if ring.push(_rec(k)):
                        accepted.append(k)
                    k += 1
            else:
                out = ring.pop_all(limit=n)
                popped.extend(out["k"].tolist())
                assert np.array_equal(out["t"], out["k"] * 1e-3)
        popped.extend(ring.pop_all()["k"].tolist())
        assert popped == accepted
        assert ring.dropped == k - len(accepted)
    finally:
        ring.close()


def test_a_packer_refuses_without_counting_once_the_ring_stops_producing_or_closes():
    """The logger's frame hook is a packer the CANopen master holds: after a lost writer or
    the logger's close it must take nothing, and touch no unmapped memory."""
    ring = Ring.create(FRAME_DTYPE, 4)
    put = ring.packer(FRAME_STRUCT.pack_into, 6)
    assert put(1, 0x181, 2, 0, 0, b"\x01\x02") and ring.pending() == 1
    ring.producing = False
    assert put(2, 0x181, 2, 0, 0, b"\x01\x02") is False and ring.pending() == 1 and ring.dropped == 0
    ring.producing = True
    assert [put(3, 0x182, 0, 1, 0, b"") for _ in range(4)] == [True, True, True, False] and ring.dropped == 1
    ring.close()
    assert put(4, 0x183, 0, 1, 0, b"") is False
