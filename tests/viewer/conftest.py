"""Fixtures of the viewer tests: a real world server on 127.0.0.1:0 and real clients."""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path

import pytest

from client import World, connect
from server.app import WorldServer, serve
from server.config import ServerConfig
from tests.worlds import tiny_database_bytes


@pytest.fixture
async def world_server() -> AsyncIterator[WorldServer]:
    async with serve(ServerConfig(port=0, status_interval=0.0), tiny_database_bytes()) as s:
        yield s


@pytest.fixture
async def me(world_server: WorldServer, tmp_path: Path) -> AsyncIterator[World]:
    """Our client, holding the hand pose family at mid-range."""
    async with connect(world_server.url, cache_dir=tmp_path / "me") as world:
        world.set_motion("hand", None)
        yield world


@pytest.fixture
async def other(world_server: WorldServer, tmp_path: Path) -> AsyncIterator[World]:
    """A second client walking, so the world has a moving avatar."""
    async with connect(world_server.url, cache_dir=tmp_path / "other") as world:
        world.set_motion("walk", None)
        yield world
