"""controller/arena.py: a controller's arrays as views of one buffer, which its compiled step
takes as its one array and cuts the same views out of (`part`, `part2`)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controller import governor
from controller.arena import Arena, part, part2
from controller.governor import RecoveryGovernor, governed

SHAPES = st.lists(st.one_of(st.tuples(st.integers(1, 9)), st.tuples(st.integers(1, 5), st.integers(1, 6))),
                  min_size=1, max_size=8)


def _address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


@given(SHAPES)
def test_the_parts_tile_the_buffer_after_its_layout_and_the_kernel_cuts_the_same_views(shapes) -> None:
    arena = Arena(shapes)
    head = 3 * len(shapes)
    assert arena.buffer.size == head + sum(int(np.prod(s)) for s in shapes)
    offset = head
    for i, (shape, view) in enumerate(zip(shapes, arena.parts, strict=True)):
        assert view.shape == shape and view.flags.c_contiguous and not view.any()
        assert _address(view) == _address(arena.buffer) + 8 * offset
        cut = part(arena.buffer, i) if len(shape) == 1 else part2(arena.buffer, i)
        assert cut.shape == shape and _address(cut) == _address(view)
        offset += int(np.prod(shape))
    for i, view in enumerate(arena.parts):   # a write through one part lands in it alone
        view[...] = i + 1
    assert [float(v.flat[0]) for v in arena.parts] == [i + 1.0 for i in range(len(shapes))]


def test_a_governor_held_in_an_arena_part_governs_the_same_bits_as_its_own() -> None:
    """The compiled step's `governed` over the part, against RecoveryGovernor.references of a
    governor with its own buffer: the same references, cycle by cycle, a jolt included."""
    arena = Arena([(3,), (governor.SIZE,)])
    held = RecoveryGovernor((3e-4, 3e-4), (5e-3, 5e-3), 20.0, 1e-3, arena.parts[1])
    own = RecoveryGovernor((3e-4, 3e-4), (5e-3, 5e-3), 20.0, 1e-3)
    age = np.zeros(2, dtype=np.int64)
    for k in range(60):
        r = np.array([1e-5 * k, -2e-5 * k])
        rn = r + np.array([1e-5, -2e-5])
        q = r + (np.array([2e-3, -1e-3]) if 10 <= k < 20 else 0.0)   # a jolt beyond the band
        want_r, want_rn = own.references(q, r, rn, age)
        got_r, got_rn = governed(part(arena.buffer, 1), q, r, rn, age)
        assert got_r.tolist() == want_r.tolist() and got_rn.tolist() == want_rn.tolist()
    assert held.interventions == own.interventions > 0


def test_off_the_arena_governor_hands_the_law_exact_copies_of_the_reference() -> None:
    arena = Arena([(governor.SIZE,)])
    off = RecoveryGovernor((np.inf, np.inf), (5e-3, 5e-3), 20.0, 1e-3, arena.parts[0])
    r, rn = np.array([0.1 + 1e-17, -0.3]), np.array([0.1000001, -0.2999999])
    got_r, got_rn = governed(part(arena.buffer, 0), np.array([5.0, 5.0]), r, rn, np.zeros(2, dtype=np.int64))
    assert got_r.tolist() == r.tolist() and got_rn.tolist() == rn.tolist()
    assert off.interventions == 0 and not off.offset.any()
