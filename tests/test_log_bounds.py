"""hil/log/mcapio.py, `hil inspect` and `hil recover`: what a log claims is checked against what a
bridge log can hold (issue 27): a zstd bomb is refused before it is decompressed, in bounded
memory; a log is complete only when it holds every record its writer's summary counts; `hil
recover` writes only what `hil inspect` then accepts, and refuses (one line, exit 2, nothing
left behind) an input with nothing to recover."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from damaged_logs import chunked_log, damage, damaged, hil, one_line_error
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from configs import ConfigError
from configs import load as load_config
from configs.schema import MAX_CHUNK_SIZE
from hil.log.channels import CYCLE, SUMMARY_NAME, LogShape
from hil.log.mcapio import MAX_CHUNK_BYTES, LogError, LogWriter, PartialLogWarning, read_log
from hil.log.record import new_record
from hil.offline.recover import recover_log
from hil.offline.summary import inspect_log

GIB = 1 << 30


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A real 50-cycle log from `hil run`, in 4 KiB chunks."""
    return chunked_log(tmp_path_factory.mktemp("tiny") / "t.mcap", 0.05, 4096)


def chunk_ends(path: Path) -> list[int]:
    with open(path, "rb") as f:
        return [c.chunk_start_offset + c.chunk_length for c in make_reader(f).get_summary().chunk_indexes]


# --- a zstd bomb ----------------------------------------------------------------------------------


def rle_frame(size: int, declared: int | None) -> bytes:
    """A zstd frame of `size` zero bytes in RLE blocks of 128 KiB, 4 bytes each (a 30 KB frame
    is a gigabyte), with `declared` as its content size in the header (None: none)."""
    block = 1 << 17
    fcs = b"\x00\x38" if declared is None else b"\x80\x38" + struct.pack("<I", declared)
    head = b"\x28\xb5\x2f\xfd" + fcs
    n = size // block
    return head + b"".join(struct.pack("<I", (block << 3) | 2 | (i == n - 1))[:3] + b"\0" for i in range(n))


def chunk_record(claimed: int, data: bytes) -> bytes:
    """An MCAP chunk record: opcode, length, start and end time, uncompressed size, CRC (0:
    none), compression, the compressed records."""
    body = struct.pack("<QQQI", 0, 0, claimed, 0) + struct.pack("<I", 4) + b"zstd"
    body += struct.pack("<Q", len(data)) + data
    return struct.pack("<BQ", 0x06, len(body)) + body


BOMBS = {  # (what the chunk claims, the frame): each frame expands to 1 GiB
    "chunk claims 1 GiB": (GIB, rle_frame(GIB, GIB)),
    "frame claims 1 GiB": (100_000, rle_frame(GIB, GIB)),
    "frame expands to 1 GiB": (100_000, rle_frame(GIB, None)),
}

_MEASURE = """
import json, resource, sys, warnings
from hil.offline.summary import inspect_log
from hil.log.mcapio import PartialLogWarning
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
with warnings.catch_warnings(record=True) as said:
    warnings.simplefilter("always", PartialLogWarning)
    d = inspect_log(sys.argv[1])
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"grew_kib": after - before, "cycles": d["cycles"], "skipped": d["skipped"]}))
"""


@pytest.mark.parametrize("bomb", list(BOMBS))
def test_a_zstd_bomb_is_refused_before_it_is_decompressed(tiny, tmp_path, bomb):
    claimed, frame = BOMBS[bomb]
    assert len(frame) < 40_000
    cut = chunk_ends(tiny)[-1]  # an unfinished log whose last chunk is the bomb
    bad = tmp_path / "bomb.mcap"
    bad.write_bytes(tiny.read_bytes()[:cut] + chunk_record(claimed, frame))
    r = subprocess.run([sys.executable, "-c", _MEASURE, str(bad)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["grew_kib"] < 64 * 1024  # the bomb is 1 GiB; a refused one costs nothing like it
    assert len(got["skipped"]) == 1 and f"chunk record at byte {cut} is damaged" in got["skipped"][0]
    r = hil("inspect", str(bad))
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"chunk record at byte {cut} is damaged" in r.stderr


def test_a_chunk_is_refused_past_what_the_writer_can_make(tiny, tmp_path):
    """The bound follows the config's: the writer's chunks are at most MAX_CHUNK_SIZE, the
    library's backstop twice that, plus one message."""
    assert MAX_CHUNK_BYTES >= 2 * MAX_CHUNK_SIZE
    with pytest.raises(ConfigError, match="log.chunk_size"):
        load_config(None, [f"log.chunk_size={MAX_CHUNK_SIZE + 1}"])
    bad = tmp_path / "big.mcap"
    bad.write_bytes(tiny.read_bytes()[:chunk_ends(tiny)[-1]] + chunk_record(MAX_CHUNK_BYTES + 1, bytes(16)))
    with pytest.warns(PartialLogWarning) as said:
        read_log(bad)
    assert f"more than a chunk of a bridge log holds ({MAX_CHUNK_BYTES})" in str(said[0].message)


# --- complete means every record the summary counts -------------------------------------------


def test_the_summary_is_written_after_the_last_chunk(tiny):
    with open(tiny, "rb") as f:
        summary = make_reader(f).get_summary()
    at = next(m.offset for m in summary.metadata_indexes if m.name == SUMMARY_NAME)
    assert at > max(c.chunk_start_offset for c in summary.chunk_indexes)


def old_layout_log(path: Path, n: int) -> int:
    """A log written as the writer did before: the summary record before the last chunk (the
    library writes metadata at once and the open chunk at finish). Returns the summary's end."""
    out = LogWriter(path, "zstd", 4096)
    out.add_standard_channels(LogShape(0, False))
    out.metadata("sr800_hil", {"format": "sr800_hil-log/1"})
    rec = new_record()
    for k in range(n):
        rec["k"], rec["t"] = k, k * 1e-3
        out.write(CYCLE, rec.reshape(1))
    out.metadata(SUMMARY_NAME, {"records": n, "exit_reason": "done"})
    out.finish()
    with open(path, "rb") as f:
        mi = next(m for m in make_reader(f).get_summary().metadata_indexes if m.name == SUMMARY_NAME)
    return mi.offset + mi.length


def test_a_log_cut_after_its_summary_is_not_complete_and_recover_says_so(tmp_path):
    whole = tmp_path / "old.mcap"
    end = old_layout_log(whole, 400)
    assert read_log(whole).complete
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[:end + 40])  # the summary whole, the last chunk torn
    with pytest.warns(PartialLogWarning):
        log = read_log(cut)
    held = len(log.records)
    assert 0 < held < 400 and not log.complete
    assert log.skipped == [f"short of its writer's summary: {held} of 400 records"]
    r = hil("recover", str(cut), "--out", str(tmp_path / "r.mcap"), "--json")
    assert r.returncode == 1 and "short of its writer's summary" in r.stderr
    assert json.loads(r.stdout)["cycles"] == held
    d = json.loads(hil("inspect", str(tmp_path / "r.mcap"), "--json").stdout)
    assert (d["complete"], d["cycles"]) == (False, held)
    assert d["incomplete_reason"] == f"short of its writer's summary: {held} of 400 records"


def test_a_log_holding_what_its_summary_counts_is_complete(tiny):
    log = read_log(tiny)
    assert log.complete and log.skipped == [] and log.summary["records"] == len(log.records)
    assert log.summary["frames"] == log.frame_count


# --- recover writes only what inspect accepts ---------------------------------------------------


@pytest.mark.parametrize("size", [8, 100, 1000])
def test_recover_of_a_prefix_holding_nothing_is_one_line_and_leaves_nothing(tiny, tmp_path, size):
    src = tmp_path / "in" / "p.mcap"
    src.parent.mkdir()
    src.write_bytes(tiny.read_bytes()[:size])
    out = tmp_path / "out"
    out.mkdir()
    err = one_line_error(hil("recover", str(src), "--out", str(out / "r.mcap")))
    assert err.startswith(f"hil recover: {src}: nothing to recover in its {size} bytes: ")
    assert list(out.iterdir()) == []


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0, 1), harm=st.one_of(st.none(), damage))
def test_recover_refuses_in_one_line_or_writes_what_inspect_reads(tiny, tmp_path_factory, cut, harm):
    """Any prefix of a real log, with or without random damage: a LogError of one line and no
    file, or a file inspect reads with the cycles recover says it copied. Never a traceback."""
    where = tmp_path_factory.mktemp("r")
    data = tiny.read_bytes()
    src = where / "in.mcap"
    src.write_bytes(data[:int(cut * len(data))])
    if harm is not None:
        damaged(src, harm, src)
    out = where / "out" / "r.mcap"
    out.parent.mkdir()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PartialLogWarning)
        try:
            result = recover_log(src, out)
        except LogError as err:
            assert "\n" not in str(err)
            assert list(out.parent.iterdir()) == []
            return
        assert list(out.parent.iterdir()) == [out]
        assert inspect_log(out)["cycles"] >= 0 and len(read_log(out).records) == result["cycles"]


def test_bytes_after_the_footer_are_named_and_recover_keeps_the_log_before_them(tiny, tmp_path):
    bad = tmp_path / "two.mcap"
    data = tiny.read_bytes()
    bad.write_bytes(data + bytes(1000) + data[:5000])
    r = hil("inspect", str(bad), "--json")
    assert r.returncode == 1 and "6000 bytes after the footer" in r.stderr
    d = json.loads(r.stdout)
    assert (d["complete"], d["bytes_after_footer"]) == (False, 6000)
    assert d["incomplete_reason"] == f"6000 bytes after the footer (bytes {len(data)}-{len(data) + 6000})"
    assert json.loads(hil("inspect", str(tiny), "--json").stdout)["bytes_after_footer"] == 0
    r = hil("recover", str(bad), "--out", str(tmp_path / "r.mcap"), "--json")
    assert r.returncode == 1 and json.loads(r.stdout)["bytes_dropped"] == 6000
    fixed = read_log(tmp_path / "r.mcap")
    assert fixed.complete and len(fixed.records) == len(read_log(tiny).records)

