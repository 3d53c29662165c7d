"""The seam between one server process and a world shared by many (DESIGN.md).

Two small interfaces, with in-process implementations as the default:

* :class:`WorldBackend`: the world state (who is in it, every avatar's current
  spec, what changed since the last tick).  :class:`server.world.World` is the
  in-process one.  A later Redis backend keeps the same calls.  The tick leaves a
  backend as **encoded record bytes** (``protocol.encode_record``, made once per
  accepted update), so the hub builds a tick with one ``protocol.pack_tick`` and no
  per-avatar Python work; a Redis backend would store those bytes per avatar.
* :class:`Fanout`: deliver one already-encoded frame to every live connection.
  :class:`LocalFanout` writes to this process's connections with
  ``websockets.broadcast``; a Redis pub/sub fanout would publish the frame and let
  every process's subscriber hand it to its own LocalFanout.  Dropping clients too
  slow to follow is a separate, periodic call (:meth:`Fanout.drop_slow`), not
  per-frame work.

Interest management (sending a client only the avatars near it) would sit in the
Fanout too; nothing outside these two interfaces knows how many processes exist.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from typing import Protocol, runtime_checkable

import websockets
from websockets.asyncio.server import ServerConnection

from protocol import Spec, SpecUpdate

__all__ = ["Fanout", "LocalFanout", "WorldBackend"]


@runtime_checkable
class WorldBackend(Protocol):
    """World state behind the server.  Calls are synchronous and cheap."""

    def __len__(self) -> int:
        """Number of avatars in the world."""
        ...

    def join(self) -> int:
        """Allocate a new avatar id (u16); raises WorldFull when none is free."""
        ...

    def leave(self, avatar: int) -> bool:
        """Remove ``avatar``; True if clients had (or were about to) see it."""
        ...

    def apply(self, avatar: int, update: SpecUpdate) -> Spec:
        """Validate and store ``update`` for ``avatar``; raises SpecRejected."""
        ...

    def collect_tick(self) -> list[bytes]:
        """Tick records changed since the last call (latest per avatar), then cleared.

        Each item is one ``protocol.encode_record`` record (placement/text omitted
        where unchanged since the previous tick); join them with ``protocol.pack_tick``.
        """
        ...

    def snapshot(self) -> list[Spec]:
        """Every visible avatar's full spec."""
        ...


@runtime_checkable
class Fanout(Protocol):
    """Delivery of shared frames to live connections."""

    def __len__(self) -> int:
        """Number of live connections this process delivers to."""
        ...

    def add(self, connection: ServerConnection) -> None:
        """Start delivering to ``connection`` (it has had its snapshot)."""
        ...

    def discard(self, connection: ServerConnection) -> None:
        """Stop delivering to ``connection`` (no error if absent)."""
        ...

    def publish(self, frame: bytes) -> int:
        """Send ``frame`` (encoded once) to every live connection; returns how many."""
        ...

    def drop_slow(self) -> int:
        """Close connections too far behind (call about once a second); returns how many."""
        ...


class LocalFanout:
    """Fan-out to this process's connections with ``websockets.broadcast``.

    ``max_send_buffer``: bytes queued for one connection beyond which it is closed
    (1008, "too slow") by :meth:`drop_slow` instead of buffering ticks without bound;
    a client that skipped ticks would hold a wrong world, so it is dropped rather
    than skipped.  Checked periodically, not per frame: scanning every write buffer
    costs as much as the broadcast itself, and a second of ticks is far below 8 MiB.
    """

    def __init__(self, max_send_buffer: int = 8 << 20) -> None:
        self.max_send_buffer = max_send_buffer
        self._live: set[ServerConnection] = set()
        self._closing: set[asyncio.Task[None]] = set()
        #: Connections dropped for being too slow, since start.
        self.dropped_slow = 0

    def __len__(self) -> int:
        return len(self._live)

    def __iter__(self) -> Iterator[ServerConnection]:
        return iter(tuple(self._live))

    def add(self, connection: ServerConnection) -> None:
        self._live.add(connection)

    def discard(self, connection: ServerConnection) -> None:
        self._live.discard(connection)

    def publish(self, frame: bytes) -> int:
        # One frame object for everyone; broadcast skips connections not OPEN.
        websockets.broadcast(self._live, frame)
        return len(self._live)

    def drop_slow(self) -> int:
        limit = self.max_send_buffer
        slow = [c for c in self._live if _buffered(c) > limit]
        for connection in slow:
            self._drop(connection)
        return len(slow)

    def _drop(self, connection: ServerConnection) -> None:
        self._live.discard(connection)
        self.dropped_slow += 1
        task = asyncio.get_running_loop().create_task(connection.close(1008, "too slow"))
        self._closing.add(task)  # keep a reference until the close is done
        task.add_done_callback(self._closing.discard)


def _buffered(connection: ServerConnection) -> int:
    transport = connection.transport
    return 0 if transport is None else transport.get_write_buffer_size()
