"""A Foxglove WebSocket (protocol v1) server that never makes its publisher wait.

Why our own server for a live run, on `websockets`, and not foxglove-sdk's: a run must count
what a slow client lost (the SDK's server drops the oldest messages of a full client queue
without saying how many). Here each client has a bounded queue of its own; `publish` only
hands a batch to the server's thread (one wake-up per batch), which appends to each
subscriber's queue and, when a queue is full, drops its oldest message and counts it. A
client that reads slowly or not at all fills its own queue and nobody else's; the
publisher (the log writer) never waits for a socket.

Protocol (github.com/foxglove/ws-protocol, subprotocol `foxglove.websocket.v1`, which
foxglove-sdk names `foxglove.sdk.v1`: one protocol, and a client offering either is served): on connect
`serverInfo` and `advertise` (JSON text), then `subscribe` / `unsubscribe` from the client,
and for each message to a subscription a binary frame: opcode 0x01, uint32 subscription id,
uint64 log time (ns), the payload, little-endian.

What a client sends is outside input. A message longer than MAX_MESSAGE closes its
connection (1009, message too big: websockets does it before reading it); one that does not
decode, nests too deeply for the JSON parser or is no well-formed request is ignored. At most
`max_clients` are connected at once: one more is told why and closed (1013, try again later),
so a crowd of clients cannot take the writer's process from the run.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import WebSocketException

SUBPROTOCOL = "foxglove.websocket.v1"
SUBPROTOCOLS = (SUBPROTOCOL, "foxglove.sdk.v1")  # the protocol's two names (the SDK's is the newer)
_MESSAGE_DATA = struct.Struct("<BIQ")  # opcode 0x01, subscription id, log time
_OP_MESSAGE_DATA = 0x01
# A subscribe to every channel is a few hundred bytes; anything much longer is no request.
MAX_MESSAGE = 64 << 10
CLOSE_TRY_AGAIN_LATER = 1013  # RFC 6455 registry: the server is overloaded, come back later


@dataclass(frozen=True)
class ServedChannel:
    """A channel as advertised: id, topic, message encoding, schema name, encoding and text.
    `latched`: how many of its last messages are kept and sent to each new subscriber (the
    robot model: 1; the events: the run's recent ones)."""

    id: int
    topic: str
    encoding: str
    schema_name: str
    schema_encoding: str
    schema: str
    latched: int = 0

    def advert(self) -> dict[str, Any]:
        return {"id": self.id, "topic": self.topic, "encoding": self.encoding, "schemaName": self.schema_name,
                "schema": self.schema, "schemaEncoding": self.schema_encoding}


@dataclass
class _Client:
    connection: ServerConnection
    limit: int
    subscriptions: dict[int, int] = field(default_factory=dict)  # channel id -> subscription id
    queue: collections.deque = field(default_factory=collections.deque)
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    sent: int = 0
    dropped: int = 0

    def put(self, frame: bytes) -> None:
        if len(self.queue) >= self.limit:
            self.queue.popleft()
            self.dropped += 1
        self.queue.append(frame)
        self.ready.set()


class ThreadedServer:
    """A websockets server on an event loop in a thread of its own, serving `_session` under
    both names of the protocol: `start()` binds (OSError if it cannot), `stop()` ends it."""

    def __init__(self, host: str, port: int, thread_name: str):
        self.host, self.port = host, port
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name=thread_name, daemon=True)
        self._server: Any = None

    def start(self) -> tuple[str, int]:
        """Bind and serve; returns the address actually bound (port 0: the one the OS chose)."""
        self._thread.start()
        future = asyncio.run_coroutine_threadsafe(self._serve(), self._loop)
        try:
            self._server = future.result(10.0)
        except OSError:
            self._stop_loop()
            raise
        host, port = self._server.sockets[0].getsockname()[:2]
        return host, port

    async def _serve(self) -> Any:
        return await serve(self._session, self.host, self.port, subprotocols=list(SUBPROTOCOLS),
                           compression=None, ping_interval=None, max_size=MAX_MESSAGE)

    async def _session(self, connection: ServerConnection) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        """Stop serving (clients are disconnected) and the thread."""
        if self._server is not None:
            with contextlib.suppress(Exception):
                asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop).result(5.0)
        self._stop_loop()

    def _stop_loop(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5.0)

    async def _shutdown(self) -> None:
        self._server.close()
        await asyncio.wait_for(self._server.wait_closed(), 3.0)


class LiveServer(ThreadedServer):
    """The server in a thread of its own: `start()` binds (OSError if it cannot), `publish()`
    from any thread, `close()` returns the counts (clients seen, messages sent, dropped)."""

    def __init__(self, host: str, port: int, channels: list[ServedChannel], queue_messages: int,
                 max_clients: int, name: str = "sr800_hil"):
        super().__init__(host, port, "hil-live")
        self.name = name
        self.channels = {c.id: c for c in channels}
        self.limit = queue_messages
        self.max_clients = max_clients
        self.clients: list[_Client] = []
        self.connected = 0  # read by the publisher's thread: publish() does nothing without a client
        self.clients_seen = 0
        self._retired = {"sent": 0, "dropped": 0}
        self._latched = {c.id: collections.deque(maxlen=c.latched) for c in channels if c.latched}

    # -- the publisher's side ------------------------------------------------------------------

    def publish(self, batch: list[tuple[int, int, bytes]]) -> None:
        """(channel id, log time ns, payload) messages; never waits. A latched channel's last
        messages are kept for later subscribers even while nobody is connected."""
        if self.connected or any(m[0] in self._latched for m in batch):
            self._loop.call_soon_threadsafe(self._fan_out, batch)

    def close(self) -> dict[str, int]:
        """Stop serving (clients are disconnected) and return the counts."""
        self.stop()
        sent = self._retired["sent"] + sum(c.sent for c in self.clients)
        dropped = self._retired["dropped"] + sum(c.dropped for c in self.clients)
        return {"live_clients": self.clients_seen, "live_sent": sent, "live_dropped": dropped}

    # -- the server's thread -------------------------------------------------------------------

    def _fan_out(self, batch: list[tuple[int, int, bytes]]) -> None:
        for cid, log_time, payload in batch:
            if cid in self._latched:
                self._latched[cid].append((log_time, payload))
            for client in self.clients:
                sub = client.subscriptions.get(cid)
                if sub is not None:
                    client.put(_MESSAGE_DATA.pack(_OP_MESSAGE_DATA, sub, log_time) + payload)

    async def _session(self, connection: ServerConnection) -> None:
        if len(self.clients) >= self.max_clients:  # counted and added with no await between
            reason = f"too many clients: live.max_clients={self.max_clients}"
            await connection.close(CLOSE_TRY_AGAIN_LATER, reason)
            return
        client = _Client(connection, self.limit)
        self.clients.append(client)
        self.connected += 1
        self.clients_seen += 1
        sender = asyncio.create_task(self._send_loop(client))
        try:
            await connection.send(json.dumps({
                "op": "serverInfo", "name": self.name, "capabilities": [], "supportedEncodings": [],
                "metadata": {}, "sessionId": str(time.time_ns())}))
            await connection.send(json.dumps({"op": "advertise",
                                              "channels": [c.advert() for c in self.channels.values()]}))
            async for text in connection:
                self._request(client, text)
        except WebSocketException:
            pass
        finally:
            sender.cancel()
            self.clients.remove(client)
            self.connected -= 1
            self._retired["sent"] += client.sent
            self._retired["dropped"] += client.dropped + len(client.queue)

    def _request(self, client: _Client, text: str | bytes) -> None:
        """A client's subscribe / unsubscribe; anything else (or malformed) is ignored."""
        try:
            msg = json.loads(text)
            if msg.get("op") == "subscribe":
                for s in msg["subscriptions"]:
                    cid, sub = int(s["channelId"]), int(s["id"])
                    if cid in self.channels:
                        client.subscriptions[cid] = sub
                        for log_time, payload in self._latched.get(cid, ()):
                            client.put(_MESSAGE_DATA.pack(_OP_MESSAGE_DATA, sub, log_time) + payload)
            elif msg.get("op") == "unsubscribe":
                gone = {int(i) for i in msg["subscriptionIds"]}
                client.subscriptions = {c: s for c, s in client.subscriptions.items() if s not in gone}
        except (ValueError, TypeError, KeyError, AttributeError, OverflowError, RecursionError, struct.error):
            return  # ValueError includes a JSON or UTF-8 decode error; RecursionError: [[[[...]]]]

    async def _send_loop(self, client: _Client) -> None:
        with contextlib.suppress(WebSocketException, asyncio.CancelledError):
            while True:
                await client.ready.wait()
                client.ready.clear()
                while client.queue:
                    await client.connection.send(client.queue.popleft())
                    client.sent += 1
