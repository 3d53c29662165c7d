"""``avatar-client URL``: drive one avatar and synthesize every avatar each frame.

Like a real client without the drawing: it joins the world, sets a motion (default: the
first cyclic motion type at mid-range params) or plays a ``--script``, and every frame
synthesizes all avatars in one batched call.  Frames run on absolute times (frame k at
``start + k / fps``), never ``t += dt``.  A one-line status goes to stderr (avatars seen,
bytes/s in and out, frame time); ``--json OUT`` writes a summary at exit.  Ctrl-C, SIGTERM
and ``--duration`` end it cleanly (exit status 0).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from protocol import Placement

from .app import World, connect
from .script import Action, parse_script
from .viewer.cli import add_view_arguments, open_viewer

__all__ = ["build_parser", "main", "run"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``avatar-client``."""
    p = argparse.ArgumentParser(prog="avatar-client",
                                description="marionet client: drive one avatar, synthesize all.")
    p.add_argument("url", help="world server, ws://HOST:PORT")
    p.add_argument("--motion", help="motion type name or index (default: first cyclic)")
    p.add_argument("--params", help="comma-separated params, e.g. 0.1,1.2,0.4 (default: mid)")
    p.add_argument("--text", default=None, help="text to write, for the chalkboard motion")
    p.add_argument("--script", type=Path, help="timed actions, JSON lines (client.script)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds to run once live (default: until Ctrl-C)")
    p.add_argument("--cache-dir", type=Path, default=None, help="database cache directory")
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="summary file")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second")
    p.add_argument("--name", default="", help="display name")
    p.add_argument("--quiet", action="store_true", help="no status line")
    add_view_arguments(p)
    return p


def _progress_bar(received: int, total: int) -> None:
    width = 30
    done = int(width * received / total) if total else width
    sys.stderr.write(f"\rdatabase [{'#' * done}{' ' * (width - done)}] "
                     f"{received / 1024:.1f}/{total / 1024:.1f} KiB")
    if received >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _default_motion(world: World) -> int:
    assert world.database is not None
    kinds = [m.kind for m in world.database.motions]
    return kinds.index("cyclic") if "cyclic" in kinds else 0


def _apply(world: World, action: Action) -> None:
    place = None
    if action.placement is not None:
        x, z, heading = action.placement
        place = Placement(x=x, z=z, heading=heading)
    if action.motion is not None:
        motion: str | int = action.motion
        world.set_motion(motion, action.params, place, action.text)
    elif action.params is not None:
        world.set_params(action.params)
    elif action.placement is not None:
        world.set_placement(*action.placement)


async def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the client as configured by ``args``; returns the summary."""
    actions = parse_script(args.script.read_text(encoding="utf-8")) if args.script else []
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    quiet = args.quiet
    frames, frame_s, frame_max = 0, 0.0, 0.0
    seen: set[int] = set()
    try:
        async with connect(args.url, cache_dir=args.cache_dir, name=args.name,
                           progress=None if quiet else _progress_bar) as world:
            if not actions or actions[0].at > 0.0:
                params = [float(v) for v in args.params.split(",")] if args.params else None
                motion: str | int = _default_motion(world) if args.motion is None else (
                    int(args.motion) if args.motion.isdigit() else args.motion)
                world.set_motion(motion, params, text=args.text)
            views = contextlib.AsyncExitStack()
            # The viewer shows the poses this loop synthesizes: still one call per frame.
            viewer = await views.enter_async_context(
                open_viewer(world, args, fps=args.fps)) if args.view else None
            period = 1.0 / args.fps
            start = time.monotonic()
            end = start + args.duration if args.duration is not None else float("inf")
            next_status, last_in, last_out, last_t = start + 1.0, 0, 0, start
            version, pending = -1, list(actions)
            while not stop.is_set():
                target = start + frames * period
                if target >= end:
                    break
                delay = target - time.monotonic()
                if delay > 0:
                    with_timeout = asyncio.wait_for(stop.wait(), delay)
                    try:
                        await with_timeout
                        break
                    except TimeoutError:
                        pass
                now = time.monotonic()
                while pending and pending[0].at <= now - start:
                    _apply(world, pending.pop(0))
                began = time.perf_counter()
                poses = world.poses()
                spent = time.perf_counter() - began
                if viewer is not None:
                    viewer.publish(poses)
                frames += 1
                frame_s += spent
                frame_max = max(frame_max, spent)
                if world.mirror.version != version:  # ids change only with the mirror
                    version = world.mirror.version
                    seen.update(world.mirror.columns().ids.tolist())
                if not quiet and now >= next_status:
                    dt = now - last_t
                    sys.stderr.write(
                        f"\ravatar {world.avatar_id} | avatars {len(world.mirror)} "
                        f"(seen {len(seen)}) | in {(world.bytes_in - last_in) / dt:.0f} B/s "
                        f"out {(world.bytes_out - last_out) / dt:.0f} B/s | frame "
                        f"{1000 * spent:.2f} ms | {'live' if world.connected else 'offline'}  ")
                    sys.stderr.flush()
                    last_in, last_out, last_t = world.bytes_in, world.bytes_out, now
                    next_status = now + 1.0
            await views.aclose()
            if not quiet:
                sys.stderr.write("\n")
            return {
                "url": args.url,
                "avatar_id": world.avatar_id,
                "avatars_seen": len(seen),
                "db_bytes_downloaded": world.db_bytes_downloaded,
                "bytes_in": world.bytes_in,
                "bytes_out": world.bytes_out,
                "messages_in": world.messages_in,
                "frames_synthesized": frames,
                "mean_frame_ms": 1000.0 * frame_s / frames if frames else 0.0,
                "max_frame_ms": 1000.0 * frame_max,
                "seconds": time.monotonic() - start,
                "connections": world.stats.connections,
                "clock_offset_s": world.clock.offset,
                "round_trip_s": world.clock.round_trip,
                "errors": list(world.errors),
            }
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def joined_params(argv: Sequence[str]) -> list[str]:
    """``--params -0.1,1.2`` -> ``--params=-0.1,1.2``: the value after ``--params`` is always
    its value, though argparse would take a leading minus for an option."""
    out: list[str] = []
    args = iter(argv)
    for a in args:
        if a == "--params":
            value = next(args, None)
            out.append(a if value is None else f"--params={value}")
        else:
            out.append(a)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``avatar-client``; returns the exit status."""
    args = build_parser().parse_args(joined_params(sys.argv[1:] if argv is None else argv))
    if not args.fps > 0:
        print("avatar-client: error: --fps must be > 0", file=sys.stderr)
        return 2
    try:
        summary = asyncio.run(run(args))
    except (ConnectionError, ValueError, KeyError, OSError) as exc:
        print(f"avatar-client: error: {exc}", file=sys.stderr)
        return 1
    if args.json is not None:
        args.json.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return 0
