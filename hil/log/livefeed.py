"""`hil run --live`: the log writer feeds a Foxglove WebSocket server (hil.live.server).

Why in the writer process: it already receives every cycle through the shared-memory rings,
so the loop's process does nothing more per cycle, with or without a client. Per drain the
writer hands over what it wrote; this keeps one record in `every` (at most `live.rate_hz`
per second: a client can take that) and publishes, with the log's own packers and schemas,
the cycle record, joint states, frame transforms, a path segment every `log.paths_every`
cycles, and every event; the robot model and the recent events are latched (sent to each
new subscriber). Log
times are the log's: the run's time origin plus robot time.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from configs import Config, ConfigError
from hil.log import channels as ch
from hil.log.scene import ArmGeometry, PathTracer

SERVED = (ch.CYCLE, ch.JOINT_STATES, ch.EVENTS, ch.ROBOT, ch.TRANSFORMS, ch.PATHS)
_SHAPE = ch.LogShape(n_weights=0, joint_states=True)
LATCHED = {ch.ROBOT.topic: 1, ch.EVENTS.topic: 200}  # last messages a client gets when it subscribes


def job(config: Config) -> dict[str, Any] | None:
    """What the writer needs to serve the run; None without `live.port`. An inline writer runs
    in the loop's process, where the server must never be: refused (ConfigError, exit 2)."""
    live = config.live
    if live.port is None:
        return None
    if config.log.writer == "inline":
        raise ConfigError("live.port: the live view runs in the log writer's process, and log.writer "
                          "inline puts the writer in the loop's; use log.writer=process")
    return {"host": live.host, "port": live.port, "queue": live.queue_messages,
            "max_clients": live.max_clients,
            "every": max(1, round(1.0 / (live.rate_hz * config.loop.period_s))),
            "joint_names": [j.name for j in config.joints]}


class LiveFeed:
    """The server and what goes to it; `feed` after each drain, `close` at the end (its counts)."""

    def __init__(self, spec: dict[str, Any], arm: dict[str, Any]):
        from hil.live.server import LiveServer, ServedChannel  # asyncio and websockets only when serving

        self.every, self.names = spec["every"], spec["joint_names"]
        self.origin = arm["time_origin_ns"]
        self.geometry = ArmGeometry(arm["l1"], arm["l2"])
        self.paths_every = arm["paths_every"]
        self.tracer = PathTracer()
        self.pending: list[np.ndarray] = []
        self.ids = {c.topic: i + 1 for i, c in enumerate(SERVED)}
        served = [ServedChannel(self.ids[c.topic], c.topic, c.message_encoding, c.schema_name,
                                c.schema_encoding, c.schema(_SHAPE), latched=LATCHED.get(c.topic, 0))
                  for c in SERVED]
        self.server = LiveServer(spec["host"], spec["port"], served, spec["queue"], spec["max_clients"])
        try:
            host, port = self.server.start()
        except OSError as err:
            where = f"{spec['host']}:{spec['port']}"
            raise OSError(f"--live {where}: cannot serve ({err.strerror or err})") from None
        where = "local only (--live 0.0.0.0:PORT serves the network)" if host.startswith("127.") \
            else "on the network: anyone who can reach this address sees the run"
        print(f"live: ws://{host}:{port} (Foxglove: open connection, Foxglove WebSocket); {where}",
              file=sys.stderr, flush=True)
        self._publish(ch.ROBOT, 0, self.geometry, self.origin)

    def feed(self, recs: np.ndarray, events: np.ndarray) -> None:
        """The drained records and events: decimated records to their channels, every event
        (nothing is even packed while no client is connected)."""
        if len(events):
            self._publish(ch.EVENTS, events, self.origin)
        if not self.server.connected:
            self.pending.clear()
            return
        batch: list[tuple[int, int, bytes]] = []
        sel = recs[recs["k"] % self.every == 0] if len(recs) else recs
        if len(sel):
            batch += self._messages(ch.CYCLE, sel)
            batch += self._messages(ch.JOINT_STATES, sel, self.names, self.origin)
            batch += self._messages(ch.TRANSFORMS, sel, self.geometry, self.origin)
            self.pending.append(sel)
        if len(recs) and np.any(recs["k"] % self.paths_every == 0) and self.pending:
            points, self.pending = np.concatenate(self.pending), []
            batch += self._messages(ch.PATHS, self.tracer, points, self.origin)
        self.server.publish(batch)

    def close(self) -> dict[str, int]:
        return self.server.close()

    def _messages(self, channel: ch.LogChannel, *data: Any) -> list[tuple[int, int, bytes]]:
        cid = self.ids[channel.topic]
        return [(cid, self.origin + log_time, payload) for log_time, payload, _, _ in channel.pack(*data)]

    def _publish(self, channel: ch.LogChannel, *data: Any) -> None:
        self.server.publish(self._messages(channel, *data))
