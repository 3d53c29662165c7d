"""``TestClient``: a real WebSocket client driving a ``protocol.ClientSession``, for tests.

It connects, handshakes and records every event with its arrival time, so tests
assert on protocol events rather than on bytes.  It is deliberately independent of
the ``client`` package (written in parallel).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Iterable
from typing import Any

import websockets
from websockets.asyncio.client import ClientConnection
from websockets.exceptions import ConnectionClosed

from protocol import MAX_FRAME, ClientEvent, ClientSession, State

__all__ = ["Connect", "TestClient"]

TIMEOUT = 3.0


class TestClient:
    """One client connection: a ClientSession fed with everything the server sends."""

    __test__ = False  # not a test class, despite the name

    def __init__(self, ws: ClientConnection, session: ClientSession) -> None:
        self.ws = ws
        self.session = session
        self.events: list[ClientEvent] = []
        self.arrivals: list[float] = []  # time.monotonic() of each event
        self.bytes_received = 0
        self.messages_received = 0

    @classmethod
    async def connect(cls, url: str, cached: Iterable[bytes] = (), name: str = "",
                      handshake: bool = True) -> TestClient:
        ws = await websockets.connect(url, compression=None, max_size=MAX_FRAME)
        client = cls(ws, ClientSession(cached=cached, name=name))
        if handshake:
            client.session.start()
            await client.flush()
            await client.wait_live()
        return client

    async def flush(self) -> None:
        for data in self.session.data_to_send():
            await self.ws.send(data)

    async def receive_one(self, timeout: float = TIMEOUT) -> None:
        """Receive one server message, feed it to the session, record its events."""
        async with asyncio.timeout(timeout):
            message = await self.ws.recv()
        assert isinstance(message, bytes), "the server sent a text frame"
        self.bytes_received += len(message)
        self.messages_received += 1
        self.session.receive_data(message)
        new = self.session.events_received()
        now = time.monotonic()
        self.events.extend(new)
        self.arrivals.extend(now for _ in new)
        await self.flush()

    async def wait_live(self) -> None:
        while self.session.state is not State.LIVE:
            await self.receive_one()
        await self.wait_for(lambda e: type(e).__name__ == "SnapshotReceived")

    async def wait_for(self, predicate: Callable[[Any], bool],
                       timeout: float = TIMEOUT) -> Any:
        """The first recorded event matching ``predicate``, receiving until one arrives."""
        deadline = time.monotonic() + timeout
        checked = 0
        while True:
            for event in self.events[checked:]:
                if predicate(event):
                    return event
            checked = len(self.events)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no matching event in {timeout} s; got {self.events[-5:]}")
            await self.receive_one(remaining)

    def of_type(self, kind: type) -> list[Any]:
        return [e for e in self.events if isinstance(e, kind)]

    async def closed_code(self, timeout: float = TIMEOUT) -> int | None:
        """Receive (recording events) until the server closes; its close code."""
        try:
            async with asyncio.timeout(timeout):
                while True:
                    message = await self.ws.recv()
                    if isinstance(message, bytes) and self.session.state is not State.CLOSED:
                        self.session.receive_data(message)
                        self.events.extend(self.session.events_received())
        except ConnectionClosed as exc:
            return exc.rcvd.code if exc.rcvd is not None else None

    async def close(self) -> None:
        await self.ws.close()


Connect = Callable[..., Awaitable[TestClient]]
