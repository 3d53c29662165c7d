"""Config -> Database: the offline builder from real BVH clips (the paper's pipeline).

For every motion type of a :class:`~motion_db.config.BuildConfig`:

1. each clip is read (frame-time override, frame range), checked against the database
   skeleton's joint tree, and turned into hybrid poses (metres, model space);
2. per kind, one example per clip: *cyclic* -> a clean gait cycle cut at the lead foot's heel
   strike, canonically placed and closed into a loop (:mod:`motion_db.clips`), its speed and
   slope read from the data where the config says ``extract``; *pose* -> the first selected
   frame; *segmented* -> split at its boundary frames (:func:`motion_db.align.split_segments`);
   for both, ``extract`` reads the first effector's position at the boundary pose (the
   selected frame; the contact boundary, the second of ``boundaries``);
3. time alignment: all examples get one sample count, from ``fps`` times the longest
   example (per segment for segmented motions); durations are kept per example;
4. scattered -> grid (:mod:`motion_db.resample`): 1-D interpolation of the examples to the
   nodes for one parameter (``resample_lines``), exhaustive search for more. A node that no
   data surrounds (beyond ``tolerance`` cells) is refused with a :class:`BuildError`;
5. the grids become frozen float32 :class:`~synthesis.motion.MotionType`s of a
   :class:`~motion_db.database.Database`; the residuals at the examples are reported.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import TextIO, cast

import numpy as np
from numpy.typing import NDArray

from synthesis.grid import Grid
from synthesis.motion import MotionKind, MotionType
from synthesis.pose import Pose
from synthesis.skeleton import Skeleton

from . import bvh
from .align import AlignError, split_segments
from .clips import cut_cycle, effector_params, find_cycle
from .config import BuildConfig, ClipConfig, MotionConfig
from .database import Database
from .errors import MotionDbError
from .raw import RawClip
from .resample import ResampleError, resample_lines, resample_search

__all__ = ["BuildError", "BuildReport", "ExampleReport", "Progress", "build"]

F64 = NDArray[np.float64]


class BuildError(MotionDbError):
    """A clip or motion type the builder cannot turn into a grid (names the config key)."""


class Progress:
    """A tiny dependency-free progress bar on a text stream (stderr by default).

    On a terminal it redraws one line; elsewhere it writes one line per step. ``enabled``
    False makes it silent.
    """

    def __init__(self, total: int, stream: TextIO | None = None, enabled: bool = True,
                 width: int = 24) -> None:
        self.total = max(int(total), 1)
        self.done = 0
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def step(self, label: str) -> None:
        """Count one step done and show ``label``."""
        self.done = min(self.done + 1, self.total)
        if not self.enabled:
            return
        fill = round(self.width * self.done / self.total)
        bar = f"[{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total} {label}"
        if self.tty:
            end = "\n" if self.done == self.total else ""
            self.stream.write("\r\x1b[K" + bar + end)
        else:
            self.stream.write(bar + "\n")
        self.stream.flush()


@dataclass(frozen=True)
class ExampleReport:
    """What one clip contributed: its parameters, timing and how well the grid fits it.

    params: p values in the axes' units (given or extracted). duration: seconds (cycle
    period, or the total of the segments). speed m/s and slope degrees as measured (cyclic;
    NaN otherwise). wrap_jump, within_jump: m/s seam check of a loop (NaN otherwise).
    residual: metres, the largest position error of grid synthesis at the example's params.
    """

    clip: str
    params: tuple[float, ...]
    duration: float
    speed: float
    slope: float
    start: float
    wrap_jump: float
    within_jump: float
    residual: float


@dataclass(frozen=True)
class BuildReport:
    """Per motion type, the examples' reports and the grid's residuals (metres, radians)."""

    motions: dict[str, tuple[ExampleReport, ...]] = field(default_factory=dict)
    position_max: dict[str, float] = field(default_factory=dict)
    orientation_max: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class _Example:
    pose: Pose                      # (T, S, ...) or for cycles (n, S, ...)
    durations: F64                  # (K,)
    displacement: F64               # (3,)
    params: tuple[float, ...]
    report: dict[str, float]
    bounds: tuple[int, ...] = ()    # segmented: boundary sample indices


def _read_clip(c: ClipConfig, skeleton: Skeleton) -> tuple[RawClip, int]:
    """The clip's selected frames and the file index of its first frame."""
    try:
        clip = bvh.load(c.path)
    except OSError as e:
        raise BuildError(f"{c.key}.path: cannot read {c.path}: {e.strerror}") from None
    except MotionDbError as e:
        raise BuildError(f"{c.key}.path: {c.path}: {e}") from None
    if clip.names != skeleton.names or not np.array_equal(clip.parents, skeleton.parents):
        raise BuildError(f"{c.key}.path: {c.path.name} has another joint tree than the "
                         "database skeleton")
    if c.frame_time is not None:
        clip = clip.with_frame_time(c.frame_time)
    first, stop, _ = c.frames.indices(clip.frame_count)
    part = clip.frames(first, stop)
    if part.frame_count < 1:
        raise BuildError(f"{c.key}.frames: selects no frames of {clip.frame_count}")
    return part, first


def _window(c: ClipConfig, first: int, count: int, dt: float) -> tuple[float, float] | None:
    if c.window is None:
        return None
    a, b, _ = c.window.indices(first + count)
    a, b = max(a - first, 0), min(b - first, count) - 1
    if b <= a:
        raise BuildError(f"{c.key}.window: outside the selected frames")
    return a * dt, b * dt


def _cyclic(m: MotionConfig, skeleton: Skeleton, scale: float, fps: float,
            progress: Progress) -> list[_Example]:
    feet = tuple(skeleton.index(e) for e in m.effectors)
    vertical = any("slope" in (c.extract or ()) for c in m.clips)
    loaded = []
    for c in m.clips:
        clip, first = _read_clip(c, skeleton)
        _, pose = clip.to_pose(scale)
        times = np.arange(clip.frame_count) * clip.frame_time
        window = _window(c, first, clip.frame_count, clip.frame_time)
        try:
            cut = find_cycle(times, pose.positions, feet[0], window=window, fade=m.blend)
        except AlignError as e:
            raise BuildError(f"{c.key}: {c.path.name}: {e}") from None
        loaded.append((c, times, pose, cut))
        progress.step(f"{m.name}: {c.path.name} cycle {cut.period:.3f} s")
    n = max(8, math.ceil(fps * max(cut.period for *_, cut in loaded)))
    out = []
    for c, times, pose, cut in loaded:
        w = cut_cycle(times, pose, n, feet, cut=cut, vertical=vertical, blend=m.blend)
        params = c.params if c.params is not None else \
            tuple(w.extract(e) for e in c.extract or ())
        out.append(_Example(w.pose, np.array([w.duration]), w.displacement, params, {
            "speed": w.speed, "slope": w.slope, "start": w.start, "wrap_jump": w.wrap_jump,
            "within_jump": w.within_jump, "duration": w.duration}))
    return out


def _pose_or_segments(m: MotionConfig, skeleton: Skeleton, scale: float, fps: float,
                      progress: Progress) -> list[_Example]:
    loaded = []
    for c in m.clips:
        clip, first = _read_clip(c, skeleton)
        _, pose = clip.to_pose(scale)
        loaded.append((c, clip, first, pose))
        progress.step(f"{m.name}: {c.path.name}")
    nan = float("nan")
    effector = skeleton.index(m.effectors[0]) if m.effectors else -1

    def params(c: ClipConfig, positions: NDArray[np.floating], frame: int) -> tuple[float, ...]:
        # Given in the config, or read from the boundary pose (the config checked the names).
        if c.params is not None:
            return c.params
        return effector_params(positions, effector, frame, c.extract or ())

    if m.kind == "pose":
        return [_Example(Pose(pose.positions[:1], pose.orientations[:1]), np.zeros(0),
                         np.zeros(3), params(c, pose.positions, 0), {"duration": 0.0})
                for c, _, _, pose in loaded]
    ks = {len(c.boundaries or ()) for c, *_ in loaded}
    if len(ks) != 1:
        raise BuildError(f"{m.key}.clip: every clip needs the same number of boundaries")
    spans = []
    for c, clip, first, _ in loaded:
        b = np.array(c.boundaries) - first
        if b[0] < 0 or b[-1] >= clip.frame_count:
            raise BuildError(f"{c.key}.boundaries: outside the selected frames")
        spans.append(np.diff(b) * clip.frame_time)
    counts = [max(2, math.ceil(fps * float(s)) + 1) for s in np.max(spans, axis=0)]
    out = []
    for c, clip, first, pose in loaded:
        times = np.arange(clip.frame_count) * clip.frame_time
        bounds = [b - first for b in c.boundaries or ()]
        seg, sample_bounds, durations = split_segments(times, pose, bounds, counts)
        # The contact boundary: the end of the first segment (a reach touching its target).
        out.append(_Example(seg, np.asarray(durations, dtype=np.float64), np.zeros(3),
                            params(c, pose.positions, bounds[1]),
                            {"duration": float(durations.sum()), "speed": nan,
                             "slope": nan}, sample_bounds))
    return out


def _motion_type(m: MotionConfig, examples: list[_Example], skeleton: Skeleton,
                 tolerance: float) -> tuple[MotionType, tuple[ExampleReport, ...], float, float]:
    grid = Grid(m.axes)
    params = np.array([e.params for e in examples], dtype=np.float64)
    pos = np.stack([e.pose.positions for e in examples]).astype(np.float64)
    ori = np.stack([e.pose.orientations for e in examples]).astype(np.float64)
    scalars = {"durations": np.stack([e.durations for e in examples]).reshape(len(examples), -1),
               "displacement": np.stack([e.displacement for e in examples])}
    try:
        if grid.ndim == 1:
            res = resample_lines(params, pos, ori, grid, scalars=scalars, tolerance=tolerance)
        else:
            res = resample_search(params, pos, ori, grid, scalars=scalars, tolerance=tolerance)
    except ResampleError as e:
        raise BuildError(f"{m.key} ({m.name!r}): {e}") from None
    t = pos.shape[1]
    boundaries = {"pose": (0,), "cyclic": (0, t)}.get(m.kind)
    if boundaries is None:
        boundaries = examples[0].bounds
    sources = ", ".join(c.path.name for c in m.clips)
    metadata = {"source": sources, "units": "metres, seconds; params in the axes' units"}
    for a in m.axes:
        metadata[f"axis.{a.name}"] = a.unit
    for c, ex in zip(m.clips, examples):
        metadata[f"example.{c.path.stem}"] = ", ".join(f"{v:.4g}" for v in ex.params)
    motion = MotionType(
        m.name, cast(MotionKind, m.kind), grid, res.positions.astype(np.float32),
        res.orientations.astype(np.float32), res.scalars["durations"].astype(np.float32),
        boundaries, res.scalars["displacement"].astype(np.float32),
        tuple(skeleton.index(e) for e in m.effectors), metadata)
    nan = float("nan")
    reports = tuple(ExampleReport(
        str(c.path), tuple(float(v) for v in e.params), float(e.report.get("duration", nan)),
        float(e.report.get("speed", nan)), float(e.report.get("slope", nan)),
        float(e.report.get("start", nan)), float(e.report.get("wrap_jump", nan)),
        float(e.report.get("within_jump", nan)), float(res.residual.per_example[i]))
        for i, (c, e) in enumerate(zip(m.clips, examples)))
    return motion, reports, res.residual.position_max, res.residual.orientation_max


def build(config: BuildConfig, progress: Progress | None = None) -> tuple[Database, BuildReport]:
    """Build the database a config describes.

    Returns ``(database, report)``; raises :class:`BuildError` (or another
    :class:`~motion_db.errors.MotionDbError`) naming the config key on bad data.
    """
    bar = progress or Progress(sum(len(m.clips) for m in config.motions) + 1, enabled=False)
    try:
        template = bvh.load(config.skeleton)
    except OSError as e:
        raise BuildError(f"database.skeleton: cannot read {config.skeleton}: {e.strerror}"
                         ) from None
    skeleton = template.skeleton(config.scale)
    bar.step(f"skeleton {config.skeleton.name}: {skeleton.size} segments")
    motions, report = [], BuildReport()
    for m in config.motions:
        missing = [e for e in m.effectors if e not in skeleton.names]
        if missing:
            raise BuildError(f"{m.key}.effectors: no segment named {missing[0]!r} in the "
                             "skeleton")
        if m.kind == "cyclic":
            examples = _cyclic(m, skeleton, config.scale, config.fps, bar)
        else:
            examples = _pose_or_segments(m, skeleton, config.scale, config.fps, bar)
        motion, reps, pmax, omax = _motion_type(m, examples, skeleton, config.tolerance)
        motions.append(motion)
        report.motions[m.name] = reps
        report.position_max[m.name] = pmax
        report.orientation_max[m.name] = omax
    metadata = {"title": config.title, "scale": repr(config.scale), "fps": repr(config.fps),
                "skeleton": config.skeleton.name, "builder": "motion_db.build"}
    return Database(skeleton, tuple(motions), metadata), report
