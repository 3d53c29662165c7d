"""Fixtures for the server tests: a real server on 127.0.0.1:0 and real WebSocket clients."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest

from server.app import WorldServer, serve
from server.config import ServerConfig
from tests.server.wsclient import Connect, TestClient
from tests.worlds import tiny_database_bytes


@pytest.fixture
def database() -> bytes:
    return tiny_database_bytes()


@pytest.fixture
def make_server(database: bytes) -> Callable[..., Any]:
    """``async with make_server(**config_changes) as server``: a server on a free port."""

    def make(**changes: Any) -> Any:
        config = ServerConfig(port=0, status_interval=0.0).replace(**changes)
        return serve(config, database)

    return make


@pytest.fixture
async def server(make_server: Callable[..., Any]) -> AsyncIterator[WorldServer]:
    async with make_server() as running:
        yield running


@pytest.fixture
async def connect(server: WorldServer) -> AsyncIterator[Connect]:
    """``await connect(cached=..., handshake=True)``: a client of ``server``, closed after."""
    clients: list[TestClient] = []

    async def make(**kwargs: Any) -> TestClient:
        client = await TestClient.connect(server.url, **kwargs)
        clients.append(client)
        return client

    yield make
    for client in clients:
        await client.close()
