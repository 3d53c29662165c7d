"""Synthesizing load-test clients: the real ``client.connect`` World, poses every frame.

A share of the simulated clients are full clients: the real client library (websockets,
``ClientSession``, the mirror), driving their own avatar with ``set_motion`` /
``set_params`` and synthesizing *every* avatar of the world each frame with
``World.poses()``, frames on an absolute schedule (frame k at ``start + k / fps``; late
frames are skipped and counted, never bunched).  Their frame time shows whether a real
client keeps up with the world the test builds.
"""

from __future__ import annotations

import asyncio
import random
import time
from dataclasses import dataclass, field

from client.app import World, connect

from .behaviour import Catalogue, MotionInfo

__all__ = ["SynthResult", "run_synth_client"]


@dataclass(slots=True)
class SynthResult:
    """What one synthesizing client measured.  Times in seconds; frame times in ms."""

    frame_ms: list[float] = field(default_factory=list)
    frames: int = 0
    skipped: int = 0
    avatars: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    db_bytes: int = 0
    changes: int = 0
    errors: list[str] = field(default_factory=list)


async def run_synth_client(url: str, cache_dir: str, catalogue: Catalogue, seed: int,
                           fps: float, stop: asyncio.Event, measuring: asyncio.Event,
                           result: SynthResult) -> None:
    """Join, walk with a drifting slope (2 changes/s), synthesize every avatar each frame.

    Frame times and counters go into ``result`` only while ``measuring`` is set; returns
    when ``stop`` is set.
    """
    rng = random.Random(seed)
    walk = catalogue.get("walk")
    try:
        async with connect(url, cache_dir=cache_dir, name=f"synth{seed}",
                           reconnect=False) as world:
            result.db_bytes = world.db_bytes_downloaded
            params = walk.inside(rng)
            world.set_motion(walk.index, walk.quantise(params))
            await _frames(world, walk, params, rng, fps, stop, measuring, result)
            result.errors.extend(world.errors)
    except (ConnectionError, OSError) as exc:
        result.errors.append(f"synth client: {exc}")


async def _frames(world: World, walk: MotionInfo, params: list[float], rng: random.Random,
                  fps: float, stop: asyncio.Event, measuring: asyncio.Event,
                  result: SynthResult) -> None:
    period = 1.0 / fps
    start = time.monotonic()
    next_change = start + rng.uniform(0.3, 0.7)
    k = 0
    in0 = out0 = 0
    was_measuring = False
    while not stop.is_set():
        target = start + k * period
        delay = target - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)
        now = time.monotonic()
        late = int((now - target) / period)
        if late > 0:  # skip whole frames we are late for
            k += late
            if measuring.is_set():
                result.skipped += late
        if measuring.is_set() and not was_measuring:
            was_measuring = True
            in0, out0 = world.bytes_in, world.bytes_out
        if now >= next_change and world.connected:
            params = walk.nudge(params, rng, 0.05)
            world.set_params(walk.quantise(params))
            next_change = now + rng.uniform(0.3, 0.7)
            if measuring.is_set():
                result.changes += 1
        began = time.perf_counter()
        world.poses()
        spent = time.perf_counter() - began
        if measuring.is_set():
            result.avatars = len(world.mirror)
            result.frames += 1
            result.frame_ms.append(spent * 1e3)
            result.bytes_in = world.bytes_in - in0
            result.bytes_out = world.bytes_out - out0
        k += 1
