"""marionet client: the on-disk database cache, a mirror of the world, local synthesis.

``async with connect("ws://host:port") as world:`` joins a world: the motion database comes
from the cache (or is downloaded once, verified and cached), ``world.set_motion(...)`` /
``world.set_params(...)`` drive our avatar, and ``world.poses()`` synthesizes every avatar in
one batched call.  Pure parts usable offline (replays, tests): :class:`Mirror`,
:class:`Animator`, :class:`ClockSync`, :class:`DatabaseCache`.
"""

from __future__ import annotations

from .animator import BLEND_TIME, Animator, AvatarPoses, EvalBatch, Evaluator
from .app import ClientStats, World, connect
from .cache import DatabaseCache, default_cache_dir
from .clock import ClockSample, ClockSync
from .continuity import continue_params, quantize, start_motion
from .mirror import AvatarState, Columns, Mirror

__all__ = [
    "BLEND_TIME",
    "Animator",
    "AvatarPoses",
    "AvatarState",
    "ClientStats",
    "ClockSample",
    "ClockSync",
    "Columns",
    "DatabaseCache",
    "EvalBatch",
    "Evaluator",
    "Mirror",
    "World",
    "connect",
    "continue_params",
    "default_cache_dir",
    "quantize",
    "start_motion",
]
