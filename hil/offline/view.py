"""`hil view LOG [--port PORT]`: a recorded log over the Foxglove WebSocket protocol, with
play, pause, seek and speed from the app's playback bar (foxglove-sdk's PlaybackControl).

For a user without the Foxglove desktop app: the browser version opens `ws://127.0.0.1:PORT`
and shows the log as the live view shows a run. The log is read as the offline tools read
it (`mcapio.walk`: unfinished and damaged files too) and its messages are replayed in log
time order at the requested speed; the raw CAN frames are left out (bulky, and Foxglove's
panels have no use for them: `hil export` gives them to can tools).

Playback waits for the first client: nothing plays until a client subscribes, so one who
opens Foxglove a minute later still sees the log from its start. The latched channels
(LATCHED: the robot model `/robot`, sent once at the log's start) are sent again to whoever
subscribes to them later, so every client has the arm. The SDK's server accepts only the
subprotocol `foxglove.sdk.v1`; it listens on a loopback port of its own behind
`hil.live.front`, which serves the user's address under both names of the protocol.
"""

from __future__ import annotations

import bisect
import sys
import threading
import time
from pathlib import Path
from typing import Any

from hil.live.front import SubprotocolFront
from hil.log.mcapio import LogError, WalkResult, walk

SKIPPED_TOPICS = {"/can/frames"}
LATCHED = {"/robot"}  # static data sent once: sent again to each client that subscribes later
TICK_S = 0.02  # the player's step: messages due within it go out together


def load_messages(path: Path) -> tuple[WalkResult, list[tuple[int, int, bytes]]]:
    """(log time, channel id, payload) of every message but the raw frames, in log-time order."""
    res = WalkResult()
    out: list[tuple[int, int, bytes]] = []
    skip: set[int] = set()
    for chunk in walk(path, res):
        for cid, offsets in chunk.messages.items():
            channel = res.channels.get(cid)
            if channel is None or channel.topic in SKIPPED_TOPICS or cid in skip:
                skip.add(cid)
                continue
            for off in offsets:
                log_time = chunk.header(off)[2]
                out.append((log_time, cid, bytes(chunk.data[off:chunk.data_end(off)])))
    if not out:
        raise LogError(f"{path}: no messages to show")
    out.sort(key=lambda m: m[0])
    return res, out


class Player:
    """Where playback is and how fast it goes; the SDK's listener thread and the playing loop
    share it under a lock."""

    def __init__(self, times: list[int]):
        self.times, self.lock = times, threading.Lock()
        self.start, self.end = times[0], times[-1]
        self.position = 0  # index of the next message
        self.now = self.start
        self.speed, self.playing, self.seeked = 1.0, True, False
        self.started = False  # set by the first subscription: until then the clock stands still
        self.resend: set[str] = set()  # latched topics a client subscribed to since the last step

    def control(self, request: Any) -> Any:
        from foxglove.websocket import PlaybackCommand

        with self.lock:
            self.speed = max(0.01, float(request.playback_speed))
            self.playing = request.playback_command == PlaybackCommand.Play
            if request.seek_time is not None:
                self.now = min(max(int(request.seek_time), self.start), self.end)
                self.position = bisect.bisect_left(self.times, self.now)
                self.seeked = True
            return self.state(request.request_id)

    def state(self, request_id: str | None = None) -> Any:
        from foxglove.websocket import PlaybackState, PlaybackStatus

        status = PlaybackStatus.Ended if self.position >= len(self.times) else \
            PlaybackStatus.Playing if self.playing else PlaybackStatus.Paused
        seeked, self.seeked = self.seeked, False
        return PlaybackState(status=status, current_time=self.now, playback_speed=self.speed, did_seek=seeked,
                             request_id=request_id)

    def subscribed(self, topic: str) -> None:
        with self.lock:
            self.started = True
            if topic in LATCHED:
                self.resend.add(topic)

    def take_resend(self) -> set[str]:
        with self.lock:
            topics, self.resend = self.resend, set()
            return topics

    def step(self, dt_s: float) -> tuple[int, int]:
        """Advance by dt_s of wall time; the range of message indices now due."""
        with self.lock:
            first = self.position
            if self.playing and self.started:
                self.now = min(self.end, self.now + round(dt_s * self.speed * 1e9))
                self.position = bisect.bisect_right(self.times, self.now)
            return first, self.position


def view_log(path: Path, port: int, host: str = "127.0.0.1", stop: threading.Event | None = None) -> int:
    """Serve the log until `stop` is set (or SIGINT, which the CLI turns into KeyboardInterrupt)."""
    import foxglove
    from foxglove.websocket import Capability, ServerListener

    res, messages = load_messages(path)
    times = [m[0] for m in messages]
    player = Player(times)

    class Listener(ServerListener):
        def on_playback_control_request(self, request: Any) -> Any:
            return player.control(request)

        def on_subscribe(self, client: Any, channel: Any) -> None:
            player.subscribed(channel.topic)

    context = foxglove.Context()
    channels: dict[int, Any] = {}
    for cid in {m[1] for m in messages}:
        ch = res.channels[cid]
        sch = res.schemas.get(ch.schema_id)
        schema = None if sch is None else foxglove.Schema(name=sch.name, encoding=sch.encoding, data=sch.data)
        channels[cid] = foxglove.Channel(ch.topic, schema=schema, message_encoding=ch.message_encoding,
                                         context=context)
    latched = {cid: [(t, m) for t, c, m in messages if c == cid]
               for cid in channels if res.channels[cid].topic in LATCHED}
    server = foxglove.start_server(name=f"hil view {path.name}", host="127.0.0.1", port=0, context=context,
                                   capabilities=[Capability.Time], server_listener=Listener(),
                                   playback_time_range=(player.start, player.end))
    front = SubprotocolFront(host, port, server.port)
    try:
        host, bound = front.start()
    except OSError as err:  # the CLI says it in one line, as it does the SDK's
        server.stop()
        raise RuntimeError(f"{host}:{port}: {err.strerror or err}") from None
    print(f"view: ws://{host}:{bound} ({path.name}: {len(messages)} messages, "
          f"{(player.end - player.start) * 1e-9:.1f} s; Foxglove: open connection, Foxglove WebSocket)",
          file=sys.stderr, flush=True)
    stop = stop or threading.Event()
    try:
        last = time.monotonic()
        while not stop.is_set():
            time.sleep(TICK_S)
            now = time.monotonic()
            first, due = player.step(now - last)
            last = now
            for topic in player.take_resend():
                for cid in (c for c in latched if res.channels[c].topic == topic):
                    for log_time, payload in latched[cid]:
                        channels[cid].log(payload, log_time=log_time)
            for log_time, cid, payload in messages[first:due]:
                channels[cid].log(payload, log_time=log_time)
            server.broadcast_time(player.now)
            if first != due and due >= len(times):
                server.broadcast_playback_state(player.state())
    finally:
        front.stop()
        server.stop()
    return 0
