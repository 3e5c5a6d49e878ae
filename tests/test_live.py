"""`hil run --live` and the arm in 3D (issue 16), with real processes, sockets and files: a
WebSocket client in the test (the `websockets` package) speaks the Foxglove protocol to a run's
server; every log's 3D channels are read back with the mcap library."""

from __future__ import annotations

import json
import math
import re
import struct
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

import configs
from configs import ConfigError
from hil.cli import main
from hil.live.server import LiveServer, ServedChannel
from hil.log.mcapio import read_log

ROOT = Path(__file__).resolve().parents[1]
SUBPROTOCOL = "foxglove.websocket.v1"
L1, L2 = 0.45, 0.35  # configs/default.yaml robot.l1_m, l2_m


def _start(tmp_path: Path, *extra: str, duration: float = 3.0,
           rest: list[str] | None = None) -> tuple[subprocess.Popen, str]:
    """A realtime `hil run --live 0`; returns the process and the ws:// address it announced.
    The rest of its stderr goes into `rest` if given."""
    cmd = [sys.executable, "-m", "hil.cli", "run", "--no-progress", "--pacing", "realtime", "--duration",
           str(duration), "--live", "0", "--log", str(tmp_path / "live.mcap"), *extra]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:
        found = re.search(r"live: (ws://127\.0\.0\.1:\d+) .*local only", line)
        if found:
            sink = proc.stderr.read if rest is None else lambda: rest.append(proc.stderr.read())
            threading.Thread(target=sink, daemon=True).start()  # keep the pipe flowing
            return proc, found[1]
    raise AssertionError(f"no live line; exit {proc.wait()}")


def _subscribe(ws, topics: list[str]) -> dict[int, str]:
    """serverInfo, advertise, then subscribe to `topics`; returns subscription id -> topic."""
    assert json.loads(ws.recv())["op"] == "serverInfo"
    adverts = json.loads(ws.recv())
    assert adverts["op"] == "advertise"
    by_topic = {c["topic"]: c for c in adverts["channels"]}
    subs = {i: t for i, t in enumerate(topics)}
    ws.send(json.dumps({"op": "subscribe",
                        "subscriptions": [{"id": i, "channelId": by_topic[t]["id"]}
                                          for i, t in subs.items()]}))
    return subs


def _tool_xy(transforms: list[dict]) -> tuple[float, float]:
    """Compose base -> link1 -> link2 -> tool (rotations about z) into the tool's position."""
    x = y = angle = 0.0
    for tf in transforms:
        x += tf["translation"]["x"] * math.cos(angle)
        y += tf["translation"]["x"] * math.sin(angle)
        angle += 2 * math.atan2(tf["rotation"]["z"], tf["rotation"]["w"])
    return x, y


def test_a_live_client_gets_joint_states_and_transforms_of_the_actual_pose(tmp_path: Path) -> None:
    proc, url = _start(tmp_path)
    got: dict[str, list[tuple[int, dict]]] = {"/joint_states": [], "/tf": []}
    with connect(url, subprotocols=[SUBPROTOCOL]) as ws:
        subs = _subscribe(ws, list(got))
        try:
            for frame in ws:
                op, sub, log_time = struct.unpack_from("<BIQ", frame)
                assert op == 1
                got[subs[sub]].append((log_time, json.loads(frame[13:])))
        except Exception:  # the server closes the connection when the run ends
            pass
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    log = read_log(tmp_path / "live.mcap")
    seconds = len(log.records) * 1e-3
    assert len(got["/joint_states"]) >= 20 * seconds and len(got["/tf"]) >= 20 * seconds
    origin = log.metadata["time_origin_ns"]
    by_t = {round(t * 1e9): r for t, r in zip(log.records["t"].tolist(), log.records, strict=True)}
    for log_time, msg in got["/tf"]:
        rec = by_t[log_time - origin]
        assert [tf["child_frame_id"] for tf in msg["transforms"]] == ["link1", "link2", "tool"]
        assert _tool_xy(msg["transforms"]) == pytest.approx(tuple(rec["xy"]), abs=1e-12)
    for log_time, msg in got["/joint_states"]:
        rec = by_t[log_time - origin]
        assert [j["position"] for j in msg["joints"]] == rec["q"].tolist()
    assert "live view               1 clients" in out


def test_a_client_that_never_reads_loses_its_messages_not_the_log(tmp_path: Path) -> None:
    """Rate 1 kHz and the smallest queue: the stalled client's queue overflows; the log keeps
    every record, and `hil inspect` says 0 dropped (drops counted only in the live line)."""
    proc, url = _start(tmp_path, "--set", "live.rate_hz=1000", "--set", "live.queue_messages=16")
    with connect(url, subprotocols=[SUBPROTOCOL], max_queue=1) as ws:
        _subscribe(ws, ["/cycle", "/joint_states", "/tf", "/paths", "/robot", "/events"])
        out, _ = proc.communicate(timeout=60)  # the client reads nothing more
    assert proc.returncode == 0, out
    log = read_log(tmp_path / "live.mcap")
    k = log.records["k"]
    assert log.summary["dropped_records"] == 0 and np.array_equal(k, np.arange(k[0], k[0] + len(k)))
    assert log.summary["records"] == len(log.records) and log.summary["live_clients"] == 1
    assert log.summary["live_dropped"] > 0
    assert re.search(r"dropped +0 records, 0 frames", out)


def test_every_log_has_the_3d_channels(tmp_path: Path) -> None:
    """A lockstep log, read with the mcap library alone: the robot model once, FrameTransforms
    every log.transforms_every cycles of the measured pose, path segments that join up."""
    path = tmp_path / "run.mcap"
    assert main(["run", "--no-progress", "--duration", "1", "--log", str(path)]) == 0
    log = read_log(path)
    origin = log.metadata["time_origin_ns"]
    by_t = {round(t * 1e9): r for t, r in zip(log.records["t"].tolist(), log.records, strict=True)}
    msgs: dict[str, list] = {"/robot": [], "/tf": [], "/paths": [], "/cycle": []}
    with open(path, "rb") as f:
        for schema, channel, m in make_reader(f).iter_messages(topics=list(msgs)):
            msgs[channel.topic].append((schema.name, m.log_time, m.data))
    assert [s for s, _, _ in msgs["/robot"]] == ["foxglove.SceneUpdate"]
    robot = json.loads(msgs["/robot"][0][2])
    assert [e["frame_id"] for e in robot["entities"]] == ["base", "link1", "link2", "tool"]
    lengths = [e["cubes"][0]["size"]["x"] for e in robot["entities"][1:3]]
    assert lengths == [L1, L2]
    every = log.config["log"]["transforms_every"]
    assert len(msgs["/tf"]) == np.count_nonzero(log.records["k"] % every == 0)
    for schema, log_time, data in msgs["/tf"]:
        m = json.loads(data)
        assert schema == "foxglove.FrameTransforms"
        assert m["transforms"][0]["timestamp"] == {"sec": log_time // 10**9, "nsec": log_time % 10**9}
        assert _tool_xy(m["transforms"]) == pytest.approx(tuple(by_t[log_time - origin]["xy"]), abs=1e-12)
    points = [json.loads(d)["entities"][1]["lines"][0]["points"] for _, _, d in msgs["/paths"]]
    assert all(a[-1] == b[0] for a, b in zip(points, points[1:], strict=False))  # the strips join
    # Log time: the wall-clock start plus robot time; the records keep robot time.
    assert origin > 1_500_000_000 * 10**9
    assert [lt for _, lt, _ in msgs["/cycle"]] == [origin + round(t * 1e9) for t in log.records["t"].tolist()]


def _stamp_ns(ts: dict) -> int:
    return ts["sec"] * 10**9 + ts["nsec"]


def test_every_channels_timestamps_are_on_the_log_time_base(tmp_path: Path) -> None:
    """One time base inside every message: each `timestamp` field of /joint_states, /events,
    /tf, /robot and /paths is the message's own log time (wall-clock origin + robot time);
    robot time is in `robot_time` (and the reader still gives events on robot time)."""
    path = tmp_path / "run.mcap"
    assert main(["run", "--no-progress", "--duration", "0.5", "--log", str(path)]) == 0
    log = read_log(path)
    origin = log.metadata["time_origin_ns"]
    assert origin > 1_500_000_000 * 10**9
    seen: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, channel, m in make_reader(f).iter_messages(
                topics=["/joint_states", "/events", "/tf", "/robot", "/paths"]):
            msg = json.loads(m.data)
            stamps = [msg["timestamp"]] if "timestamp" in msg else \
                [x["timestamp"] for x in msg.get("transforms", msg.get("entities", []))]
            assert stamps and all(_stamp_ns(ts) == m.log_time for ts in stamps), channel.topic
            if "robot_time" in msg:
                assert _stamp_ns(msg["robot_time"]) == m.log_time - origin
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
    assert set(seen) == {"/joint_states", "/events", "/tf", "/robot", "/paths"}
    assert log.events and all(0 <= e["t"] < 1 for e in log.events)  # robot time, not the wall clock


def test_robot_time_as_log_time_on_request(tmp_path: Path) -> None:
    path = tmp_path / "zero.mcap"
    assert main(["run", "--no-progress", "--duration", "0.2", "--set", "log.time_origin=zero",
                 "--log", str(path)]) == 0
    log = read_log(path)
    with open(path, "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(topics=["/cycle"])]
    assert log.metadata["time_origin_ns"] == 0
    assert times == [round(t * 1e9) for t in log.records["t"].tolist()]


@settings(max_examples=60)
@given(st.text(max_size=12))
def test_live_flag_takes_host_port_or_says_why_in_one_line(spec: str) -> None:
    from hil.cli import BadInput, _live_sets

    try:
        sets = _live_sets(spec)
    except BadInput as err:
        assert "\n" not in str(err) and str(err).startswith("--live")
        return
    port = int(spec.rpartition(":")[2])
    assert 0 <= port <= 65535 and sets[0] == f"live.port={port}"


CHANNELS = [ServedChannel(1, "/a", "json", "x", "jsonschema", "{}"),
            ServedChannel(2, "/b", "json", "y", "jsonschema", "{}", latched=1)]


@settings(max_examples=40)
@given(st.one_of(st.text(max_size=40), st.binary(max_size=40),
                 st.integers(1, 30_000).map(lambda n: "[" * n + "]" * n),
                 st.integers(1, 30_000).map(lambda n: '{"op":' * n + "1" + "}" * n),
                 st.recursive(st.none() | st.booleans() | st.integers() | st.text(max_size=5),
                              lambda c: st.lists(c, max_size=3)
                              | st.dictionaries(st.text(max_size=8), c, max_size=3),
                              max_leaves=10).map(json.dumps)))
def test_any_client_request_is_taken_or_ignored(text) -> None:
    """What a client sends is outside input: a request the server does not understand changes
    nothing and raises nothing."""
    server = LiveServer("127.0.0.1", 0, CHANNELS, 16, 16)
    from hil.live.server import _Client

    client = _Client(connection=None, limit=16)  # type: ignore[arg-type]
    server._request(client, text)
    assert set(client.subscriptions) <= {1, 2}


def test_a_new_subscriber_gets_the_latched_messages_and_slow_ones_count_their_drops() -> None:
    server = LiveServer("127.0.0.1", 0, CHANNELS, 16, 16)
    server.start()
    try:
        host, port = server._server.sockets[0].getsockname()[:2]
        server.publish([(2, 5, b'{"robot": 1}')])
        with connect(f"ws://{host}:{port}", subprotocols=[SUBPROTOCOL]) as ws:
            subs = _subscribe(ws, ["/b"])
            frame = ws.recv(timeout=10)
            assert struct.unpack_from("<BIQ", frame) == (1, 0, 5) and frame[13:] == b'{"robot": 1}'
            assert subs == {0: "/b"}
    finally:
        counts = server.close()
    assert counts == {"live_clients": 1, "live_sent": 1, "live_dropped": 0}


def test_a_busy_port_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    server = LiveServer("127.0.0.1", 0, CHANNELS, 16, 16)
    _, port = server.start()
    try:
        code = main(["run", "--no-progress", "--duration", "0.1", "--live", str(port),
                     "--log", str(tmp_path / "x.mcap")])
    finally:
        server.close()
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and f"--live 127.0.0.1:{port}: cannot serve" in err


def _view_adverts(ws) -> dict[str, dict]:
    info = json.loads(ws.recv(timeout=10))
    assert info["op"] == "serverInfo" and "playbackControl" in info["capabilities"]
    adverts: list[dict] = []
    while not {"/tf", "/robot"} <= {c["topic"] for c in adverts}:  # one advertise per channel, or all in one
        msg = json.loads(ws.recv(timeout=10))
        adverts += msg.get("channels", []) if msg["op"] == "advertise" else []
    return {c["topic"]: c for c in adverts}


def _first_data(ws, subs: set[int]) -> dict[int, bytes]:
    """The first message-data frame of each subscription id in `subs`."""
    got: dict[int, bytes] = {}
    while set(got) != subs:
        frame = ws.recv(timeout=10)
        if isinstance(frame, bytes) and frame[0] == 1:
            got.setdefault(struct.unpack_from("<I", frame, 1)[0], frame)
    return got


@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_hil_view_waits_for_its_first_client_and_latches_the_robot(tmp_path: Path, subprotocol: str) -> None:
    """`hil view` (foxglove-sdk's server, with playback control, behind a front that takes both
    names of the protocol): a client that offers either name and connects after the whole log
    would have played gets `/robot` and the log's first FrameTransforms, at their log times;
    a second client that subscribes to `/robot` once playback has ended gets it too."""
    import signal
    import time

    path = tmp_path / "run.mcap"
    assert main(["run", "--no-progress", "--duration", "0.5", "--log", str(path)]) == 0
    with open(path, "rb") as f:
        firsts, last_tf = {}, 0
        for _, channel, m in make_reader(f).iter_messages(topics=["/tf", "/robot"]):
            firsts.setdefault(channel.topic, m)
            last_tf = m.log_time if channel.topic == "/tf" else last_tf
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "view", str(path), "--port", "0"], cwd=ROOT,
                            stderr=subprocess.PIPE, text=True)
    url = re.search(r"view: (ws://127\.0\.0\.1:\d+)", proc.stderr.readline())[1]
    time.sleep(1.5)  # three times the log's length: a player that started with the server has ended
    try:
        with connect(url, subprotocols=[subprotocol]) as ws:
            assert ws.subprotocol == subprotocol
            adverts = _view_adverts(ws)
            assert "/can/frames" not in adverts
            tf, robot = adverts["/tf"], adverts["/robot"]
            assert (tf["schemaName"], tf["encoding"]) == ("foxglove.FrameTransforms", "json")
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": tf["id"]},
                                                                     {"id": 8, "channelId": robot["id"]}]}))
            got = _first_data(ws, {7, 8})
            # playback to the log's last transform, then a second client subscribes to the robot alone
            frame = got[7]
            while not (isinstance(frame, bytes) and frame[0] == 1
                       and struct.unpack_from("<BIQ", frame)[1:] == (7, last_tf)):
                frame = ws.recv(timeout=10)
            with connect(url, subprotocols=[subprotocol]) as late:
                robot2 = _view_adverts(late)["/robot"]
                late.send(json.dumps({"op": "subscribe",
                                      "subscriptions": [{"id": 3, "channelId": robot2["id"]}]}))
                again = _first_data(late, {3})[3]
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0
    for sub, topic in ((7, "/tf"), (8, "/robot")):
        _op, _sub, log_time = struct.unpack_from("<BIQ", got[sub])
        assert (log_time, got[sub][13:]) == (firsts[topic].log_time, firsts[topic].data)
    assert struct.unpack_from("<Q", again, 5)[0] == firsts["/robot"].log_time
    assert again[13:] == firsts["/robot"].data


@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_the_live_server_takes_either_name_of_the_protocol(subprotocol: str) -> None:
    server = LiveServer("127.0.0.1", 0, CHANNELS, 16, 2)
    _host, port = server.start()
    try:
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[subprotocol]) as ws:
            assert ws.subprotocol == subprotocol
            assert json.loads(ws.recv(timeout=10))["op"] == "serverInfo"
            assert json.loads(ws.recv(timeout=10))["op"] == "advertise"
    finally:
        server.close()


def test_the_shipped_layout_is_the_one_built_and_names_the_logs_topics() -> None:
    from hil.live.layout import SHIPPED, layout_json
    from hil.log.channels import BY_TOPIC

    text = SHIPPED.read_text()
    assert json.loads(text) == json.loads(layout_json())
    topics = set(re.findall(r'"(/[a-z_/]+)[.\[]?', text))
    assert topics and topics <= set(BY_TOPIC)


def test_live_is_refused_with_an_inline_writer(tmp_path: Path, capsys) -> None:
    """log.writer inline drains in the loop's process: the server would be on the loop's path."""
    code = main(["run", "--no-progress", "--duration", "0.1", "--live", "0", "--set", "log.writer=inline",
                 "--log", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "log.writer inline" in err


def test_a_deep_or_huge_message_is_ignored_or_refused_and_the_runs_stderr_stays_clean(tmp_path: Path) -> None:
    """A 30,000-deep array (60 KB: the JSON parser's recursion limit) is ignored, the client
    stays and gets its messages; a 200,000-deep one (400 KB, past MAX_MESSAGE) closes its
    connection with 1009. The run ends 0 and its stderr has no traceback."""
    proc, url = _start(tmp_path, duration=4.0, rest=(rest := []))
    with connect(url, subprotocols=[SUBPROTOCOL]) as ws:
        ws.send("[" * 30_000 + "]" * 30_000)
        subs = _subscribe(ws, ["/joint_states"])
        op, sub, _ = struct.unpack_from("<BIQ", ws.recv(timeout=30))
        assert (op, subs[sub]) == (1, "/joint_states")
    with connect(url, subprotocols=[SUBPROTOCOL]) as ws:
        ws.send("[" * 200_000 + "]" * 200_000)
        with pytest.raises(ConnectionClosed):
            while True:
                ws.recv(timeout=30)
        assert ws.protocol.close_rcvd.code == 1009
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    err = "".join(rest)
    assert "Traceback" not in err and "Error" not in err, err
    assert "live view               2 clients" in out


def test_one_client_past_max_clients_is_told_why_and_closed() -> None:
    server = LiveServer("127.0.0.1", 0, CHANNELS, 16, 2)
    host, port = server.start()
    url = f"ws://{host}:{port}"
    try:
        with connect(url, subprotocols=[SUBPROTOCOL]) as a, connect(url, subprotocols=[SUBPROTOCOL]) as b:
            _subscribe(a, ["/a"])
            _subscribe(b, ["/b"])
            with connect(url, subprotocols=[SUBPROTOCOL]) as third:
                with pytest.raises(ConnectionClosed):
                    third.recv(timeout=30)
                close = third.protocol.close_rcvd
                assert (close.code, close.reason) == (1013, "too many clients: live.max_clients=2")
        with connect(url, subprotocols=[SUBPROTOCOL]) as later:  # the two left: room again
            assert json.loads(later.recv(timeout=30))["op"] == "serverInfo"
    finally:
        counts = server.close()
    assert counts["live_clients"] == 3


@pytest.mark.parametrize("value", ["0", "1025", "1.5"])
def test_max_clients_is_checked(value: str) -> None:
    with pytest.raises(ConfigError, match="live.max_clients"):
        configs.load(None, [f"live.max_clients={value}"])
