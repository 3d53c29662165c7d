"""Benchmark: parse and write a 10,000-frame, 31-joint BVH made in memory from a real clip.

Run ``python -m motion_db.bench_bvh [clip.bvh]``. Without an argument the clip is
``cmu/02_06.bvh`` under ``$MARIONET_MOCAP_DIR`` (default ``<repo>/../shared/data/mocap``).
The clip's frames are tiled to 10,000 and written to text once; then it prints the best of
a few runs of :func:`motion_db.bvh.parse`, of :func:`motion_db.bvh.write`, and of the
number-conversion alternatives on the same MOTION text, with ratios from this run.
"""

from __future__ import annotations

import io
import os
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import bvh
from .raw import RawClip

__all__ = ["default_clip", "main", "make_clip", "timed"]

FRAMES = 10_000
REPEATS = 5


def default_clip() -> Path:
    """``cmu/02_06.bvh`` in ``$MARIONET_MOCAP_DIR`` or ``<repo>/../shared/data/mocap``."""
    env = os.environ.get("MARIONET_MOCAP_DIR")
    root = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap"
    return root / "cmu" / "02_06.bvh"


def make_clip(clip: RawClip, frames: int = FRAMES) -> RawClip:
    """``clip`` with its frames tiled to exactly ``frames`` frames."""
    if clip.frame_count == 0:
        raise ValueError("The source clip has no frames to tile")
    reps = -(-frames // clip.frame_count)
    values = np.tile(clip.values, (reps, 1))[:frames]
    return RawClip(clip.names, clip.parents, clip.offsets, clip.channels, clip.frame_time,
                   values, clip.end_sites)


def timed(fn: Callable[[], object], repeats: int = REPEATS) -> float:
    """Best wall time in seconds of ``repeats`` calls of ``fn``."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _fromstring(data: str) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return np.fromstring(data, sep=" ")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0]) if args else default_clip()
    if not path.is_file():
        print(f"no clip at {path} (set MARIONET_MOCAP_DIR or pass a .bvh path)", file=sys.stderr)
        return 2
    source = bvh.load(path)
    clip = make_clip(source)
    text = bvh.write(clip)
    joints = sum(not e for e in clip.end_sites)
    print(f"{path.name} tiled to {clip.frame_count} frames, {joints} joints "
          f"({clip.size} segments), {clip.values.shape[1]} channels, {len(text) / 1e6:.1f} MB")

    parsed = bvh.parse(text)
    if not np.array_equal(parsed.values, np.round(clip.values, 6)):
        print("warning: parse(write(clip)) differs from the clip beyond 6 decimals")
    data = text[text.index("Frame Time:"):].split("\n", 1)[1]

    t_parse = timed(lambda: bvh.parse(text))
    t_bytes = timed(lambda: bvh.parse(text.encode()))
    t_write = timed(lambda: bvh.write(clip))
    t_loadtxt = timed(lambda: np.loadtxt(io.StringIO(data), comments=None, ndmin=2))
    t_split = timed(lambda: np.array(data.split(), dtype=np.float64))
    t_fromstring = timed(lambda: _fromstring(data))
    t_pose = timed(lambda: parsed.to_pose(0.0254 / 0.45))

    print(f"parse(str)    {t_parse * 1e3:8.1f} ms   ({clip.frame_count / t_parse:,.0f} frames/s)")
    print(f"parse(bytes)  {t_bytes * 1e3:8.1f} ms")
    print(f"write         {t_write * 1e3:8.1f} ms")
    print(f"to_pose       {t_pose * 1e3:8.1f} ms")
    print("number conversion of the MOTION text alone (parse uses loadtxt):")
    print(f"  np.loadtxt              {t_loadtxt * 1e3:8.1f} ms   1.00x")
    print(f"  np.array(str.split())   {t_split * 1e3:8.1f} ms   {t_split / t_loadtxt:.2f}x")
    print(f"  np.fromstring(sep=' ')  {t_fromstring * 1e3:8.1f} ms   "
          f"{t_fromstring / t_loadtxt:.2f}x")
    print(f"parse overhead beyond loadtxt: {t_parse / t_loadtxt:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
