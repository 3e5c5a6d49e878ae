"""hil/offline/ and hil/log/mcapio.py: damaged and foreign logs through every offline tool (issue
14): a real log from `hil run`, damaged byte by byte; MCAP files written by the mcap library as
another program would; a FIFO and a pipe as LOG; outputs that are the input by another name.
Each case ends in a clear result: exit 2 with one line, or the salvaged part with a warning
naming what was skipped (exit 1). Never a traceback, a hang or a silent exit 0."""

from __future__ import annotations

import json
import os
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
from damaged_logs import chunked_log, damage, damaged, hil, one_line_error
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from hil.log.channels import CYCLE, METADATA_NAME, SUMMARY_NAME, LogShape
from hil.log.mcapio import LogError, LogWriter, PartialLogWarning, read_log
from hil.log.record import CYCLE_DTYPE
from hil.offline.compare import compare_logs
from hil.offline.export import export_log
from hil.offline.plot import _title as plot_title
from hil.offline.plot import plot_log
from hil.offline.recover import recover_log
from hil.offline.replay import replay_log
from hil.offline.summary import inspect_log, summarize_log


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A real 1 s lockstep log in small chunks (so damage can hit one in the middle)."""
    return chunked_log(tmp_path_factory.mktemp("good") / "g.mcap", 1, 32768)


@pytest.fixture(scope="module")
def plain(tmp_path_factory) -> Path:
    """The same kind of log with uncompressed chunks (log.compression=none)."""
    path = tmp_path_factory.mktemp("plain") / "p.mcap"
    r = hil("run", "--no-progress", "--duration", "1", "--set", "log.chunk_size=32768",
            "--set", "log.compression=none", "--log", str(path))
    assert r.returncode == 0, r.stderr
    return path


def chunk_offsets(path: Path) -> list[int]:
    with open(path, "rb") as f:
        return [c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes]


def cycle_chunk(path: Path) -> tuple[int, int]:
    """Index (in chunk_offsets) of a chunk in the middle holding /cycle messages, and the
    offset of its middle: the writer's chunks follow its wall clock, so which chunks hold
    what differs from run to run."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    cid = next(c.id for c in summary.channels.values() if c.topic == CYCLE.topic)
    chunks = summary.chunk_indexes
    i = next(i for i in range(2, len(chunks) - 2) if cid in chunks[i].message_index_offsets)
    return i, chunks[i].chunk_start_offset + chunks[i].chunk_length // 2


def flipped(src: Path, dst: Path, at: int, n: int = 8) -> Path:
    b = bytearray(src.read_bytes())
    b[at:at + n] = bytes(x ^ 0xFF for x in b[at:at + n])
    dst.write_bytes(bytes(b))
    return dst


# --- a damaged chunk ------------------------------------------------------------------------


def test_issue_repro_damaged_chunk_is_named_and_everything_around_it_recovered(good, tmp_path):
    offsets = chunk_offsets(good)
    i, middle = cycle_chunk(good)
    bad = flipped(good, tmp_path / "c.mcap", middle)  # inside that chunk's zstd data
    orig = read_log(good).records
    r = hil("recover", str(bad), "--out", str(tmp_path / "r.mcap"), "--json")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"chunk record at byte {offsets[i]} is damaged" in r.stderr and "partial result: kept" in r.stderr
    rep = json.loads(r.stdout)
    with pytest.warns(PartialLogWarning) as said:  # the copy keeps the summary it falls short of
        got = read_log(tmp_path / "r.mcap").records
    short = f"short of its writer's summary: {len(got)} of {len(orig)} records, "
    assert short in str(said[0].message) and not read_log(good).skipped
    assert rep["chunks"] == len(offsets) - 1 and len(rep["skipped"]) == 2
    assert rep["skipped"][1].startswith(short)
    # every cycle before the damaged chunk and after it, bit for bit; only that chunk's are gone
    gap = np.flatnonzero(np.diff(got["k"]) != 1)
    assert len(gap) == 1
    a = gap[0] + 1
    k0 = int(np.searchsorted(orig["k"], got["k"][a]))
    assert np.array_equal(got[:a], orig[:a]) and np.array_equal(got[a:], orig[k0:])
    assert 0 < k0 - a < len(orig) // 2
    for cmd in (["inspect"], ["export", "--format", "csv", "--out", str(tmp_path / "c.csv")],
                ["export", "--format", "candump", "--out", str(tmp_path / "c.log")],
                ["plot", "--out", str(tmp_path / "fig")], ["replay"]):
        r = hil(cmd[0], str(bad), *cmd[1:])
        assert r.returncode == 1 and "Traceback" not in r.stderr, (cmd, r.stderr)
        assert f"chunk record at byte {offsets[i]} is damaged" in r.stderr, cmd
    with open(tmp_path / "c.csv") as f:
        assert sum(1 for _ in f) == 1 + len(got)
    with pytest.warns(PartialLogWarning) as said:
        d = inspect_log(bad)
    n_events = len(d["events"])
    kept = f"kept {len(offsets) - 1} chunks: {len(got)} cycles, {d['frames']} frames, {n_events} events"
    assert [str(w.message).split(": ", 1)[1] for w in said] == [*d["skipped"], f"partial result: {kept}"]
    assert d["missing_records"] == k0 - a and f"byte {offsets[i]}" in d["skipped"][0]


def attachment_at(path: Path) -> tuple[int, int]:
    """Offset and length of the log's config attachment record."""
    with open(path, "rb") as f:
        a = make_reader(f).get_summary().attachment_indexes[0]
    return a.offset, a.length


@pytest.mark.parametrize("where", ["data", "crc"])
def test_an_attachment_failing_its_crc_is_named_and_skipped(good, tmp_path, where):
    at, length = attachment_at(good)
    b = bytearray(good.read_bytes())
    b[at + length - 4 - 100 if where == "data" else at + length - 1] ^= 0x01
    bad = tmp_path / "a.mcap"
    bad.write_bytes(bytes(b))
    said = f"attachment 'config.yaml' at byte {at} fails its CRC; skipped"
    with pytest.warns(PartialLogWarning):
        d = read_log(bad)
    assert d.skipped == [said] and d.attachments == []
    assert np.array_equal(d.records, read_log(good).records)
    r = hil("recover", str(bad), "--out", str(tmp_path / "r.mcap"), "--json")
    assert r.returncode == 1 and f"warning: {bad}: {said}" in r.stderr
    assert json.loads(r.stdout)["attachments"] == 0 and read_log(tmp_path / "r.mcap").attachments == []
    assert read_log(good).attachments[0].name == "config.yaml"


@pytest.mark.parametrize("compressed", [True, False])
def test_a_damaged_chunk_is_skipped_compressed_or_not(request, tmp_path, compressed):
    good = request.getfixturevalue("good" if compressed else "plain")
    offsets = chunk_offsets(good)
    i, middle = cycle_chunk(good)
    with pytest.warns(PartialLogWarning):
        got = read_log(flipped(good, tmp_path / "c.mcap", middle, 1))
    n = len(read_log(good).records)
    assert len(got.skipped) == 2 and f"chunk record at byte {offsets[i]} is damaged" in got.skipped[0]
    assert got.skipped[1].startswith(f"short of its writer's summary: {len(got.records)} of {n} records")
    assert not got.complete and len(np.flatnonzero(np.diff(got.records["k"]) != 1)) == 1


@pytest.mark.parametrize("compressed", [True, False])
@pytest.mark.parametrize("torn", [False, True])
@pytest.mark.parametrize("field", ["length", "opcode"])
def test_damage_hiding_the_next_record_is_skipped_up_to_the_next_intact_chunk(request, tmp_path, field, torn,
                                                                               compressed):
    good = request.getfixturevalue("good" if compressed else "plain")
    offsets = chunk_offsets(good)
    b = bytearray(good.read_bytes())
    i, _ = cycle_chunk(good)
    at = offsets[i]
    if field == "length":
        b[at + 1:at + 9] = (1 << 40).to_bytes(8, "little")
    else:
        b[at] = 0x20  # a reserved opcode
    bad = tmp_path / "h.mcap"
    bad.write_bytes(bytes(b[:offsets[-1] + 100]) if torn else bytes(b))
    with pytest.warns(PartialLogWarning) as said:
        got = read_log(bad)
    # a torn file ends before the summary; a whole one's summary counts the chunk that was lost
    assert len(said) == 3 - torn and got.skipped == [str(w.message).split(": ", 1)[1] for w in said[:-1]]
    assert f"byte {at}" in got.skipped[0] and f": bytes {at}-{offsets[i + 1]} skipped" in got.skipped[0]
    assert torn or got.skipped[1].startswith("short of its writer's summary: ")
    whole = read_log(good).records
    assert not got.complete and got.records["k"][0] == 0
    gap = np.flatnonzero(np.diff(got.records["k"]) != 1)
    assert len(gap) == 1  # only the chunk at offsets[i] is missing
    after = got.records[gap[0] + 1:]
    start = int(np.searchsorted(whole["k"], after["k"][0]))
    assert np.array_equal(after, whole[start:start + len(after)])


@pytest.mark.parametrize("compressed", [True, False])
def test_a_chunk_like_pattern_just_before_the_next_chunk_does_not_hide_it(request, tmp_path, compressed):
    """CI's failure at stop 24: bytes before the next chunk (its predecessor's message index:
    timestamps, then zeros) looked like a chunk start whose 45 bytes overlap the real one,
    and the search went on past it. Here that decoy is made on purpose: a chunk opcode 9
    bytes before the next chunk puts the zero high bytes of that chunk's uncompressed size
    where a decoy's compression name would be."""
    good = request.getfixturevalue("good" if compressed else "plain")
    offsets = chunk_offsets(good)
    b = bytearray(good.read_bytes())
    i, _ = cycle_chunk(good)
    at, resume = offsets[i], offsets[i + 1]
    b[at + 1:at + 9] = (1 << 40).to_bytes(8, "little")
    b[resume - 9] = 0x06
    bad = tmp_path / "d.mcap"
    bad.write_bytes(bytes(b))
    with pytest.warns(PartialLogWarning):
        got = read_log(bad)
    assert got.skipped[0].endswith(f": bytes {at}-{resume} skipped, up to the next intact chunk")
    assert len(np.flatnonzero(np.diff(got.records["k"]) != 1)) == 1


def test_every_8_byte_flip_gives_a_result_or_a_log_error(good, tmp_path):
    """The issue's sweep (53 flips spread over the file) through each tool, in process."""
    size = good.stat().st_size
    for at in range(8, size - 8, size // 53):
        bad = flipped(good, tmp_path / "f.mcap", at)
        for tool in TOOLS:
            run_tool(tool, bad, tmp_path)


# --- random damage (property) -------------------------------------------------------------------


def _run(fn):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PartialLogWarning)
        try:
            return fn()
        except LogError as err:
            assert "\n" not in str(err)
            return None


TOOLS = {
    "inspect": lambda p, _d: inspect_log(p),
    "compare": lambda p, _d: compare_logs(p, p),
    "replay": lambda p, _d: replay_log(p),
    "csv": lambda p, d: export_log(p, "csv", d / "x.csv"),
    "candump": lambda p, d: export_log(p, "candump", d / "x.log"),
    "recover": lambda p, d: recover_log(p, d / "x-r.mcap") and read_log(d / "x-r.mcap"),
}


def run_tool(tool: str, path: Path, out_dir: Path) -> None:
    _run(lambda: TOOLS[tool](path, out_dir))


@pytest.fixture(scope="module")
def flat(good, tmp_path_factory) -> Path:
    """The same log without chunks: no CRC guards its messages."""
    return rewrite(good, tmp_path_factory.mktemp("flat") / "flat.mcap", chunked=False)


@settings(max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(damage=damage, layout=st.sampled_from(["zstd", "uncompressed", "unchunked"]))
def test_random_damage_never_escapes_any_offline_tool(good, plain, flat, tmp_path, damage, layout):
    src = {"zstd": good, "uncompressed": plain, "unchunked": flat}[layout]
    bad = damaged(src, damage, tmp_path / "d.mcap")
    for tool in TOOLS:
        run_tool(tool, bad, tmp_path)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path]:
    """A 50-cycle log in 4 KiB chunks, and the same without chunks: plot's figures cost the
    same whatever the log's length, so plot's damage test takes a small log and fewer cases."""
    where = tmp_path_factory.mktemp("tiny")
    r = hil("run", "--no-progress", "--duration", "0.05", "--set", "log.chunk_size=4096",
            "--log", str(where / "t.mcap"))
    assert r.returncode == 0, r.stderr
    return where / "t.mcap", rewrite(where / "t.mcap", where / "t-flat.mcap", chunked=False)


@settings(max_examples=20, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(damage=damage, chunked=st.booleans())
def test_random_damage_never_escapes_plot(tiny, tmp_path, damage, chunked):
    bad = damaged(tiny[0] if chunked else tiny[1], damage, tmp_path / "d.mcap")
    _run(lambda: plot_log(bad, tmp_path / "figures"))


# --- files from other programs -----------------------------------------------------------------


def rewrite(src: Path, dst: Path, *, chunked: bool = True, schema=None, message=None, metadata=None) -> Path:
    """`src` rewritten by the mcap library as another program would: schema(topic, name, encoding,
    data) and message(topic, data) may replace a channel's schema or payloads, metadata(name, values)
    the metadata records (None: dropped)."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metas = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        with open(dst, "wb") as out:
            w = Writer(out, use_chunking=chunked, compression=CompressionType.ZSTD)
            w.start()
            for name, values in metas:
                kept = metadata(name, values) if metadata else values
                if kept is not None:
                    w.add_metadata(name, kept)
            ids = {}
            for cid, ch in summary.channels.items():
                s = summary.schemas[ch.schema_id]
                found = (s.name, s.encoding, s.data)
                name, enc, data = schema(ch.topic, *found) if schema else found
                sid = w.register_schema(name, enc, data)
                ids[cid] = w.register_channel(ch.topic, ch.message_encoding, sid)
            for _, ch, m in reader.iter_messages(log_time_order=False):
                data = message(ch.topic, m.data) if message else m.data
                w.add_message(ids[ch.id], m.log_time, data, m.publish_time, m.sequence)
            w.finish()
    return dst


def test_unchunked_file_reads_the_same_as_the_chunked_one(good, tmp_path):
    flat = rewrite(good, tmp_path / "flat.mcap", chunked=False)
    a, b = read_log(good), read_log(flat)
    assert len(a.records) > 900 and np.array_equal(a.records, b.records)
    assert np.array_equal(a.frames, b.frames) and a.events == b.events
    assert np.array_equal(a.weights, b.weights)
    assert b.complete and b.skipped == []


def test_non_finite_values_in_a_file_without_crcs_give_a_result_or_one_line(good, tmp_path):
    """Nothing guards an unchunked file's messages: inf and NaN in every float field of two records."""
    count = [0]

    def message(topic, data):
        if topic != CYCLE.topic:
            return data
        count[0] += 1
        rec = np.frombuffer(data[4:], CYCLE_DTYPE).copy()
        for name in CYCLE_DTYPE.names:
            if rec[name].dtype.kind == "f" and count[0] in (5, 7):
                rec[name] = np.inf if count[0] == 5 else np.nan
        return data[:4] + rec.tobytes()

    bad = rewrite(good, tmp_path / "nan.mcap", chunked=False, message=message)
    for cmd in (["inspect", "--json"], ["plot", "--out", str(tmp_path / "fig")],
                ["export", "--format", "csv", "--out", str(tmp_path / "n.csv")]):
        r = hil(cmd[0], str(bad), *cmd[1:])
        assert r.returncode == 0 and "Traceback" not in r.stderr, (cmd, r.stderr)  # numpy may warn of NaN
    assert "2 records have no finite robot time" in one_line_error(hil("replay", str(bad)))


def test_cycle_of_another_shape_is_a_one_line_error(good, tmp_path):
    foreign = rewrite(good, tmp_path / "s.mcap", metadata=lambda _n, _v: None,
                      schema=lambda t, n, e, d: ("std_msgs/String", e, b"string data\n") if t == CYCLE.topic
                      else (n, e, d))
    err = one_line_error(hil("inspect", str(foreign)))
    assert "not an sr800_hil log (/cycle: schema 'std_msgs/String'" in err


def test_messages_of_another_shape_are_skipped_and_said(good, tmp_path):
    seen = {"/cycle": 0}

    def message(topic, data):
        if topic == "/cycle":
            seen[topic] += 1
            return b"\x00\x00\x00\x00" + data[4:] if seen[topic] % 2 else data  # every other one big-endian
        if topic == "/events":
            return b'["not", "a", "log"]'
        return data[:-8] if topic == "/weights" else data

    foreign = rewrite(good, tmp_path / "e.mcap", message=message)
    r = hil("inspect", "--json", str(foreign))
    assert r.returncode == 1 and "Traceback" not in r.stderr
    d = json.loads(r.stdout)
    n_ev, n_w = (read_log(good).message_counts[t] for t in ("/events", "/weights"))
    assert d["events"] == [] and d["weights_samples"] == 0
    n_cyc = read_log(good).message_counts["/cycle"]
    assert f"/cycle: {(n_cyc + 1) // 2} of {n_cyc} messages not of its layout, skipped" in r.stderr
    with pytest.warns(PartialLogWarning) as said:
        kept = read_log(foreign).records
    layout = {str(w.message).split(": ", 1)[1] for w in said} - {str(said[-1].message).split(": ", 1)[1]}
    assert layout == {f"/cycle: {(n_cyc + 1) // 2} of {n_cyc} messages not of its layout, skipped",
                      f"/events: {n_ev} of {n_ev} messages not of its layout, skipped",
                      f"/weights: {n_w} of {n_w} messages not of its layout, skipped"}
    assert np.array_equal(kept, read_log(good).records[1::2])
    assert f"/events: {n_ev} of {n_ev} messages not of its layout, skipped" in r.stderr
    assert f"/weights: {n_w} of {n_w} messages not of its layout, skipped" in r.stderr
    huge = rewrite(good, tmp_path / "w.mcap", schema=lambda t, n, e, d: (
        n, e, b"int64 k\nfloat64 t\nfloat64[99999999999] w\n" if t == "/weights" else d))
    r = hil("inspect", str(huge))
    assert r.returncode == 1 and "/weights: channel not read (99999999999 weights)" in r.stderr


def test_bad_metadata_is_ignored_key_by_key_and_said(good, tmp_path):
    def metadata(name, values):
        if name == METADATA_NAME:
            cfg = json.loads(values["config"])
            cfg["loop"]["period_s"] = "fast"
            cfg["trajectory"] = [1, 2]
            return {**values, "config": json.dumps(cfg)}
        return {**values, "dropped_records": "lots"} if name == SUMMARY_NAME else values

    bad = rewrite(good, tmp_path / "m.mcap", metadata=metadata)
    r = hil("inspect", "--json", str(bad))
    assert r.returncode == 1 and "Traceback" not in r.stderr
    d = json.loads(r.stdout)
    assert d["period_s"] == pytest.approx(0.001) and d["trajectory"] == "unknown"
    assert d["dropped_records"] == 0
    for said in ('config: loop.period_s = "fast" ignored', 'summary: dropped_records = "lots" ignored',
                 "config: trajectory = [1, 2] ignored (not an object)"):
        assert said in r.stderr
    plain = rewrite(good, tmp_path / "p.mcap", metadata=lambda n, v: {**v, "config": "[1, 2]"}
                    if n == METADATA_NAME else v)
    assert "no config in the log's metadata" in one_line_error(hil("replay", str(plain)))


config_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.sampled_from(
        ["loop", "period_s", "pacing", "trajectory", "kind", "controller", "log", "compression", "x"]),
        inner, max_size=4),
    max_leaves=12)


CONFIG_KEYS = ["loop", "trajectory", "controller", "log", "joints", "safety"]
SUMMARY_KEYS = ["exit_reason", "dropped_records", "frames_ignored", "glitches"]


@settings(max_examples=150)
@given(config=st.dictionaries(st.sampled_from(CONFIG_KEYS), config_values, max_size=5),
       summary=st.dictionaries(st.sampled_from(SUMMARY_KEYS), config_values, max_size=4))
def test_any_metadata_gives_a_result_or_a_log_error(config, summary, tmp_path_factory):
    """Metadata has no CRC: whatever JSON it holds, inspect, plot's titles and replay cope."""
    path = tmp_path_factory.mktemp("meta") / "m.mcap"
    out = LogWriter(path, "zstd", 65536)
    out.add_standard_channels(LogShape(0, False))
    out.metadata(METADATA_NAME, {"config": config})
    r = np.zeros(20, CYCLE_DTYPE)
    r["k"] = np.arange(20)
    r["t"] = r["k"] * 1e-3
    out.write(CYCLE, r)
    out.finish(summary)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PartialLogWarning)
        log = read_log(path)
        d = summarize_log(log)
        assert d["cycles"] == 20 and d["period_s"] > 0
        plot_title(log)
        with pytest.raises(LogError):
            replay_log(path)  # no control-start event: never a traceback on the way there


# --- what LOG is ---------------------------------------------------------------------------------


def test_fifo_and_pipe_are_refused_without_blocking(good, tmp_path):
    fifo = tmp_path / "log.fifo"
    os.mkfifo(fifo)
    err = one_line_error(hil("inspect", str(fifo)))
    assert f"{fifo}: not a regular file" in err
    with open(good, "rb") as f:
        assert hil("inspect", "/dev/stdin", stdin=f).returncode == 0  # a redirected file is a file
    pipe = subprocess.Popen(["cat", str(good)], stdout=subprocess.PIPE)
    try:
        err = one_line_error(hil("inspect", "/dev/stdin", stdin=pipe.stdout))
        assert "/dev/stdin: not a regular file" in err
    finally:
        pipe.stdout.close()
        pipe.wait()


# --- outputs over the input ----------------------------------------------------------------------


def test_no_tool_writes_over_its_input_by_any_name(good, tmp_path):
    log = tmp_path / "L.mcap"
    log.write_bytes(good.read_bytes())
    before = log.read_bytes()
    os.link(log, tmp_path / "L2.mcap")
    (tmp_path / "sym.csv").symlink_to(log)
    figs = tmp_path / "figs"
    figs.mkdir()
    os.link(log, figs / "timing.png")
    os.link(log, figs / "compare_error.png")
    for cmd in (["export", str(log), "--format", "csv", "--out", str(log)],
                ["export", str(log), "--format", "candump", "--out", str(tmp_path / "sym.csv")],
                ["recover", str(log), "--out", str(tmp_path / "L2.mcap")],
                ["recover", str(tmp_path / "sym.csv"), "--out", str(log)],
                ["plot", str(log), "--out", str(figs)],
                ["compare", str(good), str(log), "--out", str(figs)]):
        err = one_line_error(hil(*cmd))
        assert "must differ from the input log" in err, cmd
        assert log.read_bytes() == before, cmd


@pytest.mark.parametrize("kind", ["fifo", "device", "directory"])
def test_no_tool_writes_into_a_fifo_device_or_directory(good, tmp_path, kind):
    """A FIFO as output would block the tool forever; a device or directory is no file either:
    each tool says so by name (exit 2) before it reads the log."""
    place = tmp_path / "place"
    place.mkdir()
    what = {"fifo": "a FIFO", "device": "a device", "directory": "a directory"}[kind]
    names = ("x.csv", "x.log", "x.mcap", "timing.png", "compare_xy.png")
    for name in names:
        target = place / name
        if kind == "fifo":
            os.mkfifo(target)
        elif kind == "device":
            target.symlink_to("/dev/null")
        else:
            target.mkdir()
    for cmd, out, target in ((["export", "--format", "csv"], "x.csv", "x.csv"),
                             (["export", "--format", "candump"], "x.log", "x.log"),
                             (["recover"], "x.mcap", "x.mcap"), (["plot"], "", "timing.png"),
                             (["compare", str(good)], "", "compare_xy.png")):
        err = one_line_error(hil(cmd[0], str(good), *cmd[1:], "--out", str(place / out)))
        assert f"--out {place / target}: is {what}, not a regular file" in err, (cmd, err)
    figures = tmp_path / "figures"
    os.mkfifo(figures)  # the figures' folder itself
    err = one_line_error(hil("plot", str(good), "--out", str(figures)))
    assert f"--out {figures}: is a FIFO, not a directory" in err
