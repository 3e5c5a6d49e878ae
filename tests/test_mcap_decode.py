"""hil/log/channels.py's encodings: third-party decoding: every message of every channel decodes
with the mcap library and mcap-ros2-support (cdr) or json, and the decoded values are the ones
written."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from configs import load as load_config
from configs import to_dict
from hil.log.channels import CDR_HEADER, FRAMES_MSGDEF, METADATA_NAME, robot_ns
from hil.log.logger import CycleLogger
from hil.log.record import CYCLE_SCHEMA_NAME, cycle_msgdef, new_record

N = 500
NW = 5


@pytest.fixture(scope="module")
def logfile(tmp_path_factory):
    path = tmp_path_factory.mktemp("decode") / "run.mcap"
    cfg = load_config()
    log = CycleLogger.start(path, cfg, {"host": "bench"}, "a: 1\n", n_weights=NW)
    rec = new_record()
    for k in range(N):
        rec["k"] = k
        rec["t"] = k * 1e-3
        rec["q"] = (0.1 * k, -0.2 * k)
        rec["tau_act"] = (k, 2 * k)
        rec["internals"] = np.arange(8) + k
        rec["compute_us"] = 12.5
        rec["statusword"] = (0x27, 0x1237)
        rec["flags"] = k % 3
        rec["mono_ns"] = 5_000 + k
        log.record(rec)
        log.frame(5_000 + k, 0x181, bytes([k & 0xFF] * 8), 0)
        log.frame(5_001 + k, 0x201, b"\x0f\x00\x10\x00", 1)
        if k % 10 == 0:
            log.weights(k, k * 1e-3, np.full(NW, k / 10))
    log.event(0.25, "fault", "EMCY node 2: 0x8130")
    log.close({"exit_reason": "done"})
    return path


def _decoded(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "cdr":
                dec = DecoderFactory().decoder_for("cdr", schema)
                value = dec(message.data)
            else:
                assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
                json.loads(schema.data)
                value = json.loads(message.data)
            out.setdefault(channel.topic, []).append((schema.name, message, value))
    return out


def test_every_channel_decodes_and_matches(logfile):
    got = _decoded(logfile)
    assert set(got) == {"/cycle", "/can/frames", "/events", "/weights", "/joint_states",
                        "/robot", "/tf", "/paths"}
    with open(logfile, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}[METADATA_NAME]
    origin = int(meta["time_origin_ns"])  # the wall-clock start: log time = origin + robot time
    assert origin > 1.7e18
    cycles = got["/cycle"]
    assert len(cycles) == N and {s for s, _, _ in cycles} == {CYCLE_SCHEMA_NAME}
    for k, (_, msg, c) in enumerate(cycles):
        assert (c.k, c.t, list(c.q), list(c.tau_act), c.flags) == (k, k * 1e-3, [0.1 * k, -0.2 * k],
                                                                    [k, 2 * k], k % 3)
        assert list(c.internals) == list(np.arange(8.0) + k) and c.compute_us == 12.5
        assert list(c.statusword) == [0x27, 0x1237]
        assert msg.log_time == origin + robot_ns(k * 1e-3) and msg.publish_time == 5_000 + k

    frames = [f for _, _, m in got["/can/frames"] for f in m.frames]
    assert len(frames) == 2 * N
    assert [(f.can_id, f.direction, f.dlc) for f in frames[:2]] == [(0x181, 0, 8), (0x201, 1, 4)]
    assert frames[2 * 7].data == bytes([7] * 8) and frames[1].data[:4] == b"\x0f\x00\x10\x00"
    assert [f.t_ns for f in frames[::2]] == [5_000 + k for k in range(N)]

    (name, _, ev), = got["/events"]
    assert name == "foxglove.Log"
    at = origin + robot_ns(0.25)   # every channel's own timestamp is the log time; robot time beside it
    assert ev == {"timestamp": {"sec": at // 10**9, "nsec": at % 10**9},
                  "robot_time": {"sec": 0, "nsec": 250_000_000}, "level": 4,
                  "message": "EMCY node 2: 0x8130", "name": "fault", "file": "", "line": 0}

    weights = got["/weights"]
    assert [w.k for _, _, w in weights] == list(range(0, N, 10))
    assert list(weights[3][2].w) == [3.0] * NW

    js = got["/joint_states"]
    assert {s for s, _, _ in js} == {"foxglove.JointStates"}
    first = js[1][2]
    at = origin + robot_ns(10e-3)
    assert first["timestamp"] == {"sec": at // 10**9, "nsec": at % 10**9}
    assert first["robot_time"] == {"sec": 0, "nsec": 10_000_000}
    assert [j["name"] for j in first["joints"]] == ["j1", "j2"]
    assert first["joints"][0]["position"] == pytest.approx(1.0)  # k = 10
    assert first["joints"][1]["effort"] == 20.0


def test_hand_packed_cycle_is_byte_identical_to_the_ros2_encoder(logfile):
    encode = serialize_dynamic(CYCLE_SCHEMA_NAME, cycle_msgdef())[CYCLE_SCHEMA_NAME]
    with open(logfile, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, msg, dec in reader.iter_decoded_messages(topics=["/cycle"]):
            assert msg.data[:4] == CDR_HEADER
            assert encode(dec) == msg.data
            break


def test_frame_batch_is_byte_identical_to_the_ros2_encoder(logfile):
    encode = serialize_dynamic("sr800_hil/msg/CanFrames", FRAMES_MSGDEF)["sr800_hil/msg/CanFrames"]
    with open(logfile, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, msg, dec in reader.iter_decoded_messages(topics=["/can/frames"]):
            assert encode(dec) == msg.data
            break


def test_summary_metadata_attachment_for_standard_readers(logfile):
    with open(logfile, "rb") as f:
        reader = make_reader(f)
        stats = reader.get_summary().statistics
        with open(logfile, "rb") as g:
            assert stats.message_count == sum(1 for _ in NonSeekingReader(g).iter_messages())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(meta["sr800_hil"]["config"]) == to_dict(load_config())
        assert meta["sr800_hil"]["host"] == "bench"
        assert meta["sr800_hil.summary"]["exit_reason"] == "done"
        (att,) = list(reader.iter_attachments())
        assert (att.name, att.media_type, att.data) == ("config.yaml", "application/yaml", b"a: 1\n")
