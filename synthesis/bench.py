"""Frame synthesis benchmark: ``python -m synthesis.bench [--json] [--avatars N] ...``.

Times one ``FrameSampler`` call for N avatars of a random static pose family (a p-axis
grid with 5 nodes per axis, S segments, float32) in fast and exact mode, and a
straightforward per-avatar Python loop over the same inputs (on a subset, scaled per
avatar), all in the same run. Reports medians over the repeats, in microseconds per avatar
per frame, and the speedup of the batched fast path over the loop.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .blend import corner_weights, window_indices
from .frame import FrameSampler
from .grid import Axis, Grid
from .motion import MotionKind, MotionType
from .quaternion import from_rotvec, multiply, normalize

__all__ = ["main", "naive_frame", "random_motion", "run"]


def random_motion(grid: Grid, segments: int, samples: int = 1, kind: MotionKind = "pose",
                  seed: int = 0, durations: int = 1, spread: float = 0.4) -> MotionType:
    """A MotionType with random but smooth-ish example data, for tests and benchmarks.

    grid: the parameter axes; segments: S; samples: T (1 for a pose family); kind:
    "pose", "cyclic" or "segmented" (then ``durations`` segments with evenly spaced
    boundaries); spread: radians, the size (per axis) of the random rotations about one
    common rotation.
    """
    rng = np.random.default_rng(seed)
    g = grid.shape
    pos = rng.normal(size=g + (samples, segments, 3)).astype(np.float32)
    base = normalize(rng.normal(size=(1, segments, 4)))
    # Random rotations of about ``spread`` radians per axis away from one common rotation.
    q = multiply(from_rotvec(spread * rng.normal(size=g + (samples, segments, 3))), base)
    q = np.where(np.sum(q * base, axis=-1, keepdims=True) < 0, -q, q)
    bounds: tuple[int, ...]
    if kind == "pose":
        k, bounds = 0, (0,)
    elif kind == "cyclic":
        k, bounds = 1, (0, samples)
    else:
        k = durations
        bounds = tuple(round(float(x)) for x in np.linspace(0, samples - 1, k + 1))
    dur = rng.uniform(0.5, 1.5, size=g + (k,))
    disp = np.zeros(g + (3,))
    if kind == "cyclic":
        disp[..., 0] = rng.uniform(0.5, 1.5, size=g)
    return MotionType(name=f"random-{kind}", kind=kind, grid=grid, positions=pos,
                      orientations=q.astype(np.float32), durations=dur.astype(np.float32),
                      boundaries=bounds, displacement=disp.astype(np.float32))


def naive_frame(motion: MotionType, params: NDArray[np.float64]) -> tuple[
        NDArray[np.float32], NDArray[np.float32]]:
    """The obvious implementation for a pose family: one avatar at a time.

    params: (N, p). Returns positions (N, S, 3) and orientations (N, S, 4) float32, the
    same numbers as the fast mode of ``FrameSampler``.
    """
    n = params.shape[0]
    s = motion.segments
    pos_t = motion.positions.reshape(-1, s, 3)
    ori_t = motion.orientations.reshape(-1, s, 4)
    out_p = np.empty((n, s, 3), dtype=np.float32)
    out_q = np.empty((n, s, 4), dtype=np.float32)
    for a in range(n):
        idx, u = window_indices(motion.grid, params[a:a + 1])
        w = corner_weights(motion.grid, u)[0]
        p = np.zeros((s, 3))
        q = np.zeros((s, 4))
        ref = ori_t[idx[0, 0]]
        for c in range(idx.shape[1]):
            qc = ori_t[idx[0, c]]
            sign = np.where(np.sum(qc * ref, axis=-1) < 0, -1.0, 1.0)
            p += w[c] * pos_t[idx[0, c]]
            q += (w[c] * sign)[:, None] * qc
        out_p[a] = p
        out_q[a] = normalize(q)
    return out_p, out_q


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def run(avatars: int = 10_000, segments: int = 31, params: int = 3, repeats: int = 7,
        nodes: int = 5, naive_avatars: int = 500, chunk: int = 1024,
        seed: int = 0) -> dict[str, float | int]:
    """Run the benchmark and return its numbers (microseconds per avatar per frame)."""
    grid = Grid(tuple(Axis(f"p{k}", 0.0, 1.0, nodes) for k in range(params)))
    motion = random_motion(grid, segments, seed=seed)
    rng = np.random.default_rng(seed + 1)
    prm = rng.uniform(0.0, 1.0, size=(avatars, params))
    mi = np.zeros(avatars, dtype=np.intp)
    tm = np.zeros(avatars)
    t0 = time.perf_counter()
    sampler = FrameSampler([motion], chunk=chunk)
    build = time.perf_counter() - t0
    sampler(mi, prm, tm, "fast")  # warm up
    fast = _median_time(lambda: sampler(mi, prm, tm, "fast"), repeats)
    exact = _median_time(lambda: sampler(mi, prm, tm, "exact"), max(3, repeats // 2))
    sub = prm[:min(naive_avatars, avatars)]
    naive = _median_time(lambda: naive_frame(motion, sub), 3)
    fast_us = fast / avatars * 1e6
    exact_us = exact / avatars * 1e6
    naive_us = naive / sub.shape[0] * 1e6
    return {
        "segments": segments, "params": params, "avatars": avatars, "nodes_per_axis": nodes,
        "chunk": chunk, "repeats": repeats, "build_ms": build * 1e3,
        "fast_us_per_avatar": fast_us, "exact_us_per_avatar": exact_us,
        "naive_us_per_avatar": naive_us, "speedup_fast_vs_naive": naive_us / fast_us,
        "speedup_exact_vs_naive": naive_us / exact_us,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; prints a table, or one JSON object with ``--json``."""
    ap = argparse.ArgumentParser(prog="python -m synthesis.bench", description=__doc__)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--avatars", type=int, default=10_000)
    ap.add_argument("--segments", type=int, default=31)
    ap.add_argument("--params", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--nodes", type=int, default=5, help="grid nodes per axis")
    ap.add_argument("--chunk", type=int, default=1024, help="avatars per vectorised batch")
    args = ap.parse_args(argv)
    for name in ("avatars", "segments", "params", "repeats", "nodes", "chunk"):
        if getattr(args, name) < (2 if name == "nodes" else 1):
            ap.error(f"--{name} is too small")
    res = run(avatars=args.avatars, segments=args.segments, params=args.params,
              repeats=args.repeats, nodes=args.nodes, chunk=args.chunk)
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"synthesis.bench: {res['avatars']} avatars, S = {res['segments']}, "
          f"p = {res['params']} ({res['nodes_per_axis']} nodes per axis), float32")
    print(f"  {'mode':<8}{'us/avatar':>12}{'ms/frame':>12}{'vs naive':>12}")
    for mode in ("fast", "exact", "naive"):
        us = float(res[f"{mode}_us_per_avatar"])
        ratio = float(res["naive_us_per_avatar"]) / us
        print(f"  {mode:<8}{us:>12.3f}{us * res['avatars'] / 1e3:>12.2f}{ratio:>11.1f}x")
    print(f"  table build {res['build_ms']:.1f} ms (once)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
