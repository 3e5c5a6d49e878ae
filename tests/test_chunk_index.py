"""The log reader's chunk index from the message indexes (hil/log/mcapio.py `_indexed`): the
same offsets the record-by-record walk finds, or None and the walk, never anything else."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.log import mcapio
from hil.offline.summary import summarize_log
from tests.synthetic_logs import records, write_log


def _chunks(path) -> list[tuple[bytes, list[tuple[int, bytes]]]]:
    """(decompressed data, message indexes) of every chunk of the log, as the reader saw them."""
    seen = []
    index_chunk = mcapio._index_chunk

    def grab(data, res, indexes=None):
        seen.append((bytes(data), indexes or []))
        return index_chunk(data, res, indexes)

    mcapio._index_chunk = grab
    try:
        mcapio.read_log(path)
    finally:
        mcapio._index_chunk = index_chunk
    return seen


def _walked(data: bytes) -> dict[int, list[int]]:
    return mcapio._index_chunk(data, mcapio.WalkResult()).messages


def _log(tmp_path, n=3000):
    recs = records(n, approach=500)
    events = [(0.0, "control_start", "{}"), (2.5, "safe_stop", "done")]
    return write_log(tmp_path / "a.mcap", recs, events=events, summary={"exit_reason": "done"},
                     flush_every=700)


def test_the_indexes_give_the_walks_offsets_chunk_for_chunk(tmp_path) -> None:
    chunks = _chunks(_log(tmp_path))
    fast = [mcapio._indexed(data, idx) for data, idx in chunks]
    # The first chunk holds the schema and channel records: walked. Every other one is indexed.
    assert fast[0] is None and all(f is not None for f in fast[1:]) and len(chunks) >= 4
    for (data, _), f in zip(chunks[1:], fast[1:], strict=True):
        assert f == _walked(data) and list(f) == list(_walked(data))  # channels in the same order


def test_read_log_and_the_summary_are_the_same_either_way(tmp_path) -> None:
    path = _log(tmp_path)
    fast = mcapio.read_log(path)
    indexed = mcapio._indexed
    mcapio._indexed = lambda data, indexes: None
    try:
        walked = mcapio.read_log(path)
    finally:
        mcapio._indexed = indexed
    for field in ("records", "frames", "events"):
        assert np.array_equal(getattr(fast, field), getattr(walked, field))
    assert fast.message_counts == walked.message_counts and len(fast.records) == 3000
    assert json.dumps(summarize_log(fast), default=str) == json.dumps(summarize_log(walked), default=str)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_damaged_index_is_the_walks_or_nothing(tmp_path_factory, data) -> None:
    """Whatever bytes of the message indexes change, the index is the walk's offsets or None."""
    chunks = _chunks(_log(tmp_path_factory.mktemp("log"), 1500))
    chunk, indexes = chunks[data.draw(st.integers(1, len(chunks) - 1))]
    j = data.draw(st.integers(0, len(indexes) - 1))
    cid, entries = indexes[j]
    raw = bytearray(entries)
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    cid = data.draw(st.sampled_from([cid, cid ^ 1]))
    damaged = [*indexes[:j], (cid, bytes(raw)), *indexes[j + 1:]]
    got = mcapio._indexed(chunk, damaged)
    assert got is None or got == _walked(chunk)
