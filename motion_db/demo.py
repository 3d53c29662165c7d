"""The built-in demo database: the paper's demonstrations, from the procedural actor.

Built from :func:`motion_db.actor.record_demo` (synthetic "motion capture" of our own actor:
analytic poses plus capture noise and irregular clocks, no real data) by the real builders:
time alignment (:mod:`motion_db.align`) and scattered-to-grid resampling
(:mod:`motion_db.resample`). Motion types, in wire order:

0. ``hand`` (pose): the right fingertip at (x, y, z) metres, model space; resampled one
   dimension at a time (lines along x, then across y, then planes across z).
1. ``pedal`` (pose): the right foot's ball at cylindrical (x, r, angle) about the pedal
   axis, the angle periodic (cubic); both feet are effectors, half a turn apart.
2. ``walk`` (cyclic): one parameter, the ground slope in degrees, 5 examples; each cycle
   closed into a loop, all at one sample count; durations and travel per cycle interpolated.
3. ``reach`` (segmented): rest -> contact -> rest; params the fingertip at contact read from
   the boundary pose; grid 3 x 3 x 2.
4. ``chalkboard`` (text path on ``hand``): any typed text, in the captured alphabet.
5. ``helix`` (helix path on ``hand``).

:func:`demo_database` is cached in-process and :func:`demo_database_bytes` gives the same
archive bytes on every call and every run (a client's cache by hash survives restarts).
``python -m motion_db.demo --stats`` prints build time, archive size and load time.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from synthesis.composite import PathMotion
from synthesis.grid import Axis, Grid
from synthesis.motion import MotionType
from synthesis.paths import Font

from .actor import (
    ACTOR_FOOT,
    ACTOR_HAND,
    ACTOR_LEFT_FOOT,
    BOARD_ORIGIN,
    LETTER_HEIGHT,
    DemoRecordings,
    actor_skeleton,
    advance,
    record_demo,
)
from .align import close_cycle, split_segments
from .archive import dumps
from .database import Database, font_entries
from .resample import ResampleResult, resample_lines

__all__ = [
    "DEMO_SEED",
    "HAND_AXES",
    "MOTION_NAMES",
    "demo_database",
    "demo_database_bytes",
    "demo_font",
    "main",
]

F64 = NDArray[np.float64]

DEMO_SEED = 0
MOTION_NAMES = ("hand", "pedal", "walk", "reach", "chalkboard", "helix")
# The hand grid: 0.1 m spacing in x, one node per recorded line (y, all five: the actor's
# elbow swivel is smooth over the whole box) and plane (z).
HAND_AXES = (Axis("x", -0.3, 0.4, 8, unit="m"), Axis("y", 0.6, 1.6, 5, unit="m"),
             Axis("z", 0.25, 0.55, 4, unit="m"))
_PEDAL_ANGLES = 8
_WALK_SAMPLES = 32
_WALK_BLEND = 0.1     # fraction of the cycle cross-faded; the takes hold ~1.12 cycles
_REACH_FPS = 30.0     # samples per second of the longest reach segment
_FONT_STEP = 0.04     # em between resampled font points
_WRITING_SPEED = 0.3  # m/s, the actor's chalk speed in the captured alphabet
_HELIX_SPEED = 0.5    # m/s
_TEXT_MAX = 64        # UTF-8 bytes


def _residual_metadata(res: ResampleResult) -> dict[str, str]:
    r = res.residual
    return {"residual.position_mean_mm": f"{r.position_mean * 1e3:.3f}",
            "residual.position_max_mm": f"{r.position_max * 1e3:.3f}",
            "residual.orientation_max_deg": f"{math.degrees(r.orientation_max):.3f}",
            "residual.outside": str(r.outside)}


def _hand(rec: DemoRecordings, effector: int) -> MotionType:
    h = rec.hand
    grid = Grid(HAND_AXES)
    # Lines (samples along x) within planes; labels: line in its plane, plane.
    res = resample_lines(h.params, h.poses.positions[:, None], h.poses.orientations[:, None],
                         grid, groups=np.stack((h.line, h.plane), axis=-1),
                         order=("x", "y", "z"))
    g = grid.shape
    meta = {"source": "actor.record_hand_planes: 4 planes x 5 lines x 10 samples",
            "params": "right fingertip position, metres, model space",
            "resampling": "resample_lines: along x, then y, then z", **_residual_metadata(res)}
    return MotionType("hand", "pose", grid, res.positions, res.orientations,
                      np.zeros(g + (0,), np.float32), (0,), np.zeros(g + (3,), np.float32),
                      (effector,), meta)


def _pedal(rec: DemoRecordings, feet: tuple[int, int]) -> MotionType:
    p = rec.pedaling
    rows, radii = p.rows, p.radii
    grid = Grid((Axis("x", float(rows[0]), float(rows[-1]), len(rows), unit="m"),
                 Axis("r", float(radii[0]), float(radii[-1]), len(radii), unit="m"),
                 Axis("angle", 0.0, 2.0 * np.pi, _PEDAL_ANGLES, periodic=True, unit="rad")))
    # Rings (samples around the angle) within rows; labels: ring in its row, row.
    res = resample_lines(p.params, p.poses.positions[:, None], p.poses.orientations[:, None],
                         grid, groups=np.stack((p.ring, p.row), axis=-1),
                         order=("angle", "r", "x"))
    g = grid.shape
    meta = {"source": "actor.record_pedaling: 3 rows x 3 rings x 8 angles",
            "params": "right foot ball about the pedal axis: x m, radius m, angle rad "
                      "(0 = crank up, pi/2 = forward); the left foot is half a turn away",
            "pedal_axis_yz": f"{p.axis[0]:.3f}, {p.axis[1]:.3f}",
            "resampling": "resample_lines: around the angle, then r, then x",
            **_residual_metadata(res)}
    return MotionType("pedal", "pose", grid, res.positions, res.orientations,
                      np.zeros(g + (0,), np.float32), (0,), np.zeros(g + (3,), np.float32),
                      feet, meta)


def _walk(rec: DemoRecordings, feet: tuple[int, int]) -> MotionType:
    loops, durations, disps, slopes = [], [], [], []
    for w in rec.walks:
        # The period is the actor's gait cycle (known for this synthetic capture); the take
        # holds enough before its end for a true cross-fade of _WALK_BLEND of a cycle.
        pose, d, disp = close_cycle(w.times, w.poses, period=w.duration, n=_WALK_SAMPLES,
                                    blend=_WALK_BLEND, vertical=True)
        loops.append(pose)
        durations.append([d])
        disps.append(disp)
        slopes.append([w.slope_deg])
    lo, hi = slopes[0][0], slopes[-1][0]
    grid = Grid((Axis("slope", lo, hi, len(slopes), unit="deg"),))
    res = resample_lines(np.array(slopes), np.stack([p.positions for p in loops]),
                         np.stack([p.orientations for p in loops]), grid,
                         scalars={"durations": np.array(durations),
                                  "displacement": np.array(disps)})
    meta = {"source": f"actor.record_walks: {len(slopes)} slopes "
                      + ", ".join(f"{s[0]:g}" for s in slopes) + " deg",
            "params": "ground slope, degrees (positive uphill)",
            "alignment": f"close_cycle: {_WALK_SAMPLES} samples, cross-fade {_WALK_BLEND:g}",
            "resampling": "resample_lines", **_residual_metadata(res)}
    return MotionType("walk", "cyclic", grid, res.positions, res.orientations,
                      res.scalars["durations"], (0, _WALK_SAMPLES),
                      res.scalars["displacement"], feet, meta)


def _reach(rec: DemoRecordings, effector: int) -> MotionType:
    takes = rec.reaches
    spans = np.max([np.diff(r.times[list(r.boundaries)]) for r in takes], axis=0)
    counts = [max(2, math.ceil(_REACH_FPS * float(s)) + 1) for s in spans]
    segs = [split_segments(r.times, r.poses, r.boundaries, counts) for r in takes]
    bounds = segs[0][1]
    # Parameters read from the boundary pose: the fingertip at the moment of contact.
    params = np.array([r.poses.positions[r.boundaries[1], effector] for r in takes])
    xs = sorted({r.column for r in takes})
    ys = sorted({r.row for r in takes})
    zs = sorted({r.plane for r in takes})
    goals = np.array([r.goal for r in takes])

    def axis(name: str, k: int, n: int) -> Axis:
        return Axis(name, float(goals[:, k].min()), float(goals[:, k].max()), n, unit="m")

    grid = Grid((axis("x", 0, len(xs)), axis("y", 1, len(ys)), axis("z", 2, len(zs))))
    res = resample_lines(params, np.stack([s[0].positions for s in segs]),
                         np.stack([s[0].orientations for s in segs]), grid,
                         groups=np.array([(r.row, r.plane) for r in takes]),
                         order=("x", "y", "z"),
                         scalars={"durations": np.array([s[2] for s in segs])})
    g = grid.shape
    meta = {"source": f"actor.record_reaches: {len(takes)} reaches to 2 planes of 9 goals",
            "params": "right fingertip at contact (the boundary pose), metres, model space",
            "alignment": f"split_segments: {counts[0]} + {counts[1]} samples",
            "resampling": "resample_lines: along x, then y, then z", **_residual_metadata(res)}
    return MotionType("reach", "segmented", grid, res.positions, res.orientations,
                      res.scalars["durations"], bounds, np.zeros(g + (3,), np.float32),
                      (effector,), meta)


def _resample_stroke(points: F64, step: float) -> F64:
    """A polyline (K, 2) resampled at equal arc-length steps of about ``step`` (ends kept)."""
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=-1))))
    s = np.linspace(0.0, arc[-1], max(2, math.ceil(arc[-1] / step) + 1))
    return np.stack([np.interp(s, arc, points[:, k]) for k in range(2)], axis=-1)


def demo_font(rec: DemoRecordings) -> Font:
    """The font read from the captured alphabet: each letter's measured fingertip path
    mapped back to em units on the board (x right, y up) and resampled by arc length."""
    o = np.asarray(BOARD_ORIGIN)
    chars = "".join(sorted(rec.alphabet))
    strokes = []
    for c in chars:
        p = rec.alphabet[c].positions
        # The board's em x runs to the actor's right, i.e. model -X (board_to_world).
        em = np.stack(((o[0] - p[:, 0]) / LETTER_HEIGHT, (p[:, 1] - o[1]) / LETTER_HEIGHT), -1)
        strokes.append(_resample_stroke(em, _FONT_STEP))
    starts = np.concatenate(([0], np.cumsum([len(s) for s in strokes])))
    return Font(chars, np.concatenate(strokes), starts, np.array([advance(c) for c in chars]))


def _paths(hand: int) -> tuple[PathMotion, PathMotion]:
    x, y, z = HAND_AXES
    board = PathMotion(
        "chalkboard", "text", hand,
        (Axis("x", x.lo, x.hi, 2, unit="m"), Axis("y", y.lo, y.hi, 2, unit="m"),
         Axis("z", z.lo, z.hi, 2, unit="m"), Axis("height", 0.03, 0.25, 2, unit="m")),
        _WRITING_SPEED, _TEXT_MAX,
        {"params": "model-space start of the baseline (the text runs to the figure's right, "
                   "-X, on a board facing it) and the letter height, metres",
         "font": "measured from actor.record_alphabet (26 single-stroke letters)"})
    helix = PathMotion(
        "helix", "helix", hand,
        (Axis("cx", -0.1, 0.2, 2, unit="m"), Axis("cy", 0.8, 1.4, 2, unit="m"),
         Axis("cz", 0.3, 0.5, 2, unit="m"), Axis("radius", 0.02, 0.2, 2, unit="m"),
         Axis("pitch", 0.0, 0.3, 2, unit="m"), Axis("turns", 0.25, 6.0, 2, unit="turns")),
        _HELIX_SPEED, 0,
        {"params": "centre (metres, model space), radius and pitch (metres per turn) of a "
                   "helix about the X axis, and its number of turns"})
    return board, helix


@lru_cache(maxsize=1)
def demo_database() -> Database:
    """The built-in demo database (deterministic; built once per process, then cached).

    Six motion types in wire order ``MOTION_NAMES``; the data is synthetic (the
    procedural actor of :mod:`motion_db.actor`), which its metadata says.
    """
    rec = record_demo(seed=DEMO_SEED)
    sk = actor_skeleton()
    hand, foot, left = sk.index(ACTOR_HAND), sk.index(ACTOR_FOOT), sk.index(ACTOR_LEFT_FOOT)
    motions = (_hand(rec, hand), _pedal(rec, (foot, left)), _walk(rec, (foot, left)),
               _reach(rec, hand))
    arrays, font_meta = font_entries(demo_font(rec))
    metadata = {
        "title": "marionet demo",
        "source": "synthetic: the procedural actor of motion_db.actor (analytic poses, "
                  "~2 mm / 0.3 deg capture noise, irregular 120 Hz clocks), not real capture",
        "builder": "motion_db.demo",
        "seed": str(DEMO_SEED),
        "units": "metres, seconds, radians; Y up, the figure faces +Z",
        **font_meta,
    }
    return Database(sk, motions, metadata, arrays, paths=_paths(0))


@lru_cache(maxsize=1)
def demo_database_bytes() -> bytes:
    """``archive.dumps(demo_database())``: quantised, compressed, identical on every run."""
    return dumps(demo_database())


def main(argv: list[str] | None = None) -> int:
    """``python -m motion_db.demo --stats``: build time, archive size, load time."""
    import argparse
    import time

    from .archive import content_hash, loads

    parser = argparse.ArgumentParser(prog="python -m motion_db.demo", description=main.__doc__)
    parser.add_argument("--stats", action="store_true", help="measure and print the figures")
    args = parser.parse_args(argv)
    if not args.stats:
        parser.print_help()
        return 2
    t0 = time.perf_counter()
    db = demo_database()
    t1 = time.perf_counter()
    data = demo_database_bytes()
    t2 = time.perf_counter()
    loads_s = min(_timed(loads, data) for _ in range(5))
    print(f"build {t1 - t0:.2f} s, dumps {t2 - t1:.2f} s, archive {len(data) / 1e6:.3f} MB "
          f"({len(data)} bytes), loads {loads_s * 1e3:.1f} ms, "
          f"sha256 {content_hash(data).hex()[:16]}")
    for entry in db.catalogue():
        shape = "x".join(str(p["count"]) for p in entry["params"])
        meta = entry["metadata"]
        res = meta.get("residual.position_max_mm")
        extra = f", residual max {res} mm" if res else ""
        print(f"  {entry['index']} {entry['name']:<10} {entry['kind']:<9} "
              f"params {','.join(p['name'] for p in entry['params'])} ({shape}), "
              f"T = {entry['samples']}{extra}")
    return 0


def _timed(fn: object, arg: bytes) -> float:
    import time

    t = time.perf_counter()
    fn(arg)  # type: ignore[operator]
    return time.perf_counter() - t


if __name__ == "__main__":
    raise SystemExit(main())
