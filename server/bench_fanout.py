"""Benchmark: the server's cost of fanning one tick frame out to N live connections.

``python -m server.bench_fanout [--clients 1000] [--frames 200] [--size 400]`` opens N
real WebSocket connections on 127.0.0.1 to a ``LocalFanout`` in this process, publishes
frames of ``size`` bytes, and prints the CPU microseconds per connection per frame
spent in ``publish`` (the tick loop's share of the fan-out; the kernel's socket copy is
inside it), and, for comparison, in ``drop_slow`` (the write-buffer scan, which the hub
runs once per second rather than with every frame). A reader task per connection
drains the sockets so buffers never fill.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time

import websockets
from websockets.asyncio.client import connect
from websockets.asyncio.server import ServerConnection, serve

from .backend import LocalFanout

__all__ = ["main", "run"]


async def run(clients: int, frames: int, size: int) -> dict[str, float]:
    """Publish ``frames`` frames to ``clients`` connections; returns the measured costs."""
    fanout = LocalFanout()
    joined = asyncio.Event()

    async def handler(ws: ServerConnection) -> None:
        fanout.add(ws)
        if len(fanout) == clients:
            joined.set()
        await ws.wait_closed()

    async with serve(handler, "127.0.0.1", 0, compression=None) as server:
        port = server.sockets[0].getsockname()[1]
        peers = [await connect(f"ws://127.0.0.1:{port}", compression=None)
                 for _ in range(clients)]
        received = [0]

        async def drain(peer: websockets.ClientConnection) -> None:
            async for _ in peer:
                received[0] += 1

        readers = [asyncio.create_task(drain(p)) for p in peers]
        await asyncio.wait_for(joined.wait(), 30.0)
        frame = bytes(size)
        spent = scan = 0.0
        for _ in range(frames):
            start = time.process_time()
            fanout.publish(frame)
            middle = time.process_time()
            fanout.drop_slow()
            scan += time.process_time() - middle
            spent += middle - start
            await asyncio.sleep(0)  # let the readers run between ticks
        deadline = time.monotonic() + 30.0
        while received[0] < clients * frames and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        for p in peers:
            await p.close()
        for r in readers:
            r.cancel()
    return {"clients": clients, "frames": frames, "size": size,
            "publish_us_per_connection": spent / (clients * frames) * 1e6,
            "scan_us_per_connection": scan / (clients * frames) * 1e6,
            "delivered": received[0] / (clients * frames)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m server.bench_fanout", description=__doc__)
    p.add_argument("--clients", type=int, default=1000)
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--size", type=int, default=400, help="tick payload bytes")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    result = asyncio.run(run(args.clients, args.frames, args.size))
    if args.json:
        print(json.dumps(result))
    else:
        print(f"fan-out of {args.size} B to {args.clients} connections: "
              f"{result['publish_us_per_connection']:.2f} us CPU per connection per frame "
              f"(delivered {result['delivered']:.0%}); write-buffer scan "
              f"{result['scan_us_per_connection']:.3f} us per connection (once per second)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
