"""A front for foxglove-sdk's WebSocket server (`hil view`) that speaks both subprotocol names.

The Foxglove WebSocket protocol is one protocol under two names: `foxglove.websocket.v1`
(github.com/foxglove/ws-protocol, what older clients and Lichtblick offer) and
`foxglove.sdk.v1` (what foxglove-sdk's server accepts, and nothing else). `hil view` keeps
the SDK's server for its playback control and serves it on a loopback port of its own; this
front binds the address the user asked for, accepts a client that offers either name, opens
one connection to the SDK's server per client (as `foxglove.sdk.v1`) and copies the
messages both ways, unchanged. A client's messages longer than 64 KiB close its
connection (1009, hil.live.server.MAX_MESSAGE) before they are read; anything else it
sends is the SDK's to judge. When either side closes, so does the other; nothing a client
does reaches the server's process.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

from websockets.asyncio.client import connect
from websockets.asyncio.server import ServerConnection
from websockets.exceptions import WebSocketException

from hil.live.server import ThreadedServer

SDK_SUBPROTOCOL = "foxglove.sdk.v1"


class SubprotocolFront(ThreadedServer):
    """`start()` binds host:port (OSError if it cannot) in a thread of its own, in front of
    the SDK's server at 127.0.0.1:`backend_port`; `stop()` ends it."""

    def __init__(self, host: str, port: int, backend_port: int):
        super().__init__(host, port, "hil-view-front")
        self.backend = f"ws://127.0.0.1:{backend_port}"
        self.clients = 0  # connections seen

    async def _session(self, client: ServerConnection) -> None:
        self.clients += 1
        try:
            async with connect(self.backend, subprotocols=[SDK_SUBPROTOCOL], compression=None,
                               ping_interval=None, max_size=None) as sdk:
                pumps = [asyncio.create_task(_pump(client, sdk)), asyncio.create_task(_pump(sdk, client))]
                _done, pending = await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
                for task in pending:
                    task.cancel()
                await asyncio.gather(*pending, return_exceptions=True)
        except (WebSocketException, OSError):
            pass


async def _pump(source: Any, sink: Any) -> None:
    """Copy messages from source to sink until either closes."""
    with contextlib.suppress(WebSocketException):
        async for message in source:
            await sink.send(message)
