"""Reading message logs, and offline replay: the world as clients saw it, at any server time.

:func:`read_log` reads one ``.mlog`` file or a directory of rotated files (written by
``avatar-server --log DIR``; format in ``docs/LOGS.md``).  Damaged stretches (a torn tail
after a crash, flipped bytes, garbage) are skipped with a :class:`LogDamaged` warning and
listed in :attr:`Log.damage`; every valid record before and after them is kept.

:class:`Replay` turns the records into the sequence of world states clients received: the
specs logged between two tick records are published at the second one, collapsed to the
latest per avatar (exactly what the server's tick did), and a Leave removes an avatar at
once.  Each state is a :class:`~client.mirror.Mirror` fed the same way a live client's
is, and poses come from the client's own :class:`~client.animator.Animator`, so
``Replay.poses(t)`` equals what a live client computed for server time ``t`` once it had
received every tick up to ``t``.  :meth:`Replay.export` synthesizes every avatar at a
fixed frame rate (batched over frames and avatars) and writes one BVH or npz per avatar.
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from motion_db import Database
from motion_db.archive import content_hash
from protocol import Spec
from protocol.logfile import (
    Damage,
    Header,
    JoinRecord,
    LeaveRecord,
    LogFormatError,
    Record,
    SnapshotRecord,
    SpecRecord,
    TickRecord,
    describe,
    scan,
)

from .animator import Animator, AvatarPoses
from .cache import DatabaseCache
from .mirror import Columns, Mirror

__all__ = [
    "Log", "LogDamaged", "LogFile", "LogSummary", "Replay", "Step", "find_database",
    "parse_log", "read_log",
]

Progress = Callable[[int, int], None]
_T = TypeVar("_T", bound=np.generic)
# Rows (avatar-frames) per batched synthesis call of an export.
_CHUNK_ROWS = 4096


class LogDamaged(UserWarning):
    """A log file had damaged bytes that were skipped."""


@dataclass(frozen=True, slots=True)
class LogFile:
    """One file of a log: ``name``, ``size`` bytes, its ``header`` (None if damaged),
    record count and the damaged ranges skipped."""

    name: str
    size: int
    header: Header | None
    records: int
    damage: tuple[Damage, ...]


@dataclass(frozen=True)
class Log:
    """A whole log: the files in sequence order and all their records, in order."""

    files: tuple[LogFile, ...]
    records: tuple[Record, ...]

    @property
    def header(self) -> Header:
        """The first readable header (world id, db hash, tick rate, start times)."""
        for f in self.files:
            if f.header is not None:
                return f.header
        raise LogFormatError("no readable header in the log")

    @property
    def damage(self) -> list[tuple[str, Damage]]:
        """(file name, damaged range) for every skipped stretch."""
        return [(f.name, d) for f in self.files for d in f.damage]

    @property
    def size(self) -> int:
        """Total bytes of all files."""
        return sum(f.size for f in self.files)


def parse_log(blobs: Sequence[tuple[str, bytes]]) -> Log:
    """A :class:`Log` from ``(name, bytes)`` of each file, in sequence order (pure).

    Files whose headers name another world or database than the first are refused with
    :class:`LogFormatError`; damage is reported by a :class:`LogDamaged` warning.
    """
    files: list[LogFile] = []
    records: list[Record] = []
    first: Header | None = None
    for name, data in blobs:
        result = scan(data)
        header = result.records[0] if result.records and isinstance(
            result.records[0], Header) and result.offsets[0] == 0 else None
        if header is not None:
            if first is None:
                first = header
            elif (header.world, header.db_hash) != (first.world, first.db_hash):
                raise LogFormatError(f"{name}: world {header.world!r} / database "
                                     f"{header.db_hash.hex()[:16]} differ from the first file's")
        if result.damage:
            warnings.warn(f"{name}: skipped damaged log bytes: {describe(result.damage)}",
                          LogDamaged, stacklevel=3)
        files.append(LogFile(name, len(data), header, len(result.records), result.damage))
        records.extend(result.records)
    return Log(tuple(files), tuple(records))


def read_log(path: str | os.PathLike[str]) -> Log:
    """Read one log file, or every ``world-NNNNNN.mlog`` of a directory, in order."""
    p = Path(path)
    if p.is_dir():
        paths = sorted(p.glob("world-*.mlog"))
        if not paths:
            raise FileNotFoundError(f"{p}: no world-*.mlog files")
    else:
        paths = [p]
    return parse_log([(q.name, q.read_bytes()) for q in paths])


def find_database(db_hash: bytes, db_file: str | os.PathLike[str] | None = None,
                  cache_dir: str | os.PathLike[str] | None = None) -> bytes:
    """The archive bytes whose SHA-256 is ``db_hash``: ``db_file`` if given (refused with
    ValueError if its hash differs), else from the client cache (FileNotFoundError)."""
    if db_file is not None:
        data = Path(db_file).read_bytes()
        if content_hash(data) != db_hash:
            raise ValueError(f"{db_file} has sha256 {content_hash(data).hex()[:16]}..., the "
                             f"log was recorded with {db_hash.hex()[:16]}...; refusing it")
        return data
    cache = DatabaseCache(cache_dir)
    cached = cache.get(db_hash)
    if cached is None:
        raise FileNotFoundError(f"database sha256 {db_hash.hex()[:16]}... is not in the cache "
                                f"{cache.directory}; pass --db FILE")
    return cached


# ---------------------------------------------------------------- timeline


@dataclass(frozen=True, slots=True)
class Step:
    """One change of the world as clients saw it, at server ``time`` seconds: ``specs``
    published by a tick (or a snapshot), or ``left`` avatars removed."""

    time: float
    specs: tuple[Spec, ...] = ()
    left: tuple[int, ...] = ()


@dataclass
class _AvatarInfo:
    joined: float | None = None
    left: float | None = None
    specs: int = 0
    motions: Counter[int] = field(default_factory=Counter)


@dataclass(frozen=True)
class LogSummary:
    """What ``avatar-replay --inspect`` prints.  Times are server seconds."""

    world: str
    db_hash: str
    tick_hz: float
    files: int
    bytes: int
    start: float
    end: float
    counts: dict[str, int]
    avatars: dict[int, dict[str, Any]]
    damage: list[str]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last record."""
        return max(0.0, self.end - self.start)

    def format(self) -> str:
        """Human-readable, one fact per line."""
        lines = [f"world      {self.world!r}", f"database   sha256 {self.db_hash}",
                 f"tick rate  {self.tick_hz:g} Hz",
                 f"files      {self.files} ({self.bytes} bytes)",
                 (f"duration   {self.duration:.3f} s (server time {self.start:.3f} .. "
                  f"{self.end:.3f})"),
                 "records    " + ", ".join(f"{k} {v}" for k, v in self.counts.items()),
                 f"avatars    {len(self.avatars)}"]
        for avatar, info in self.avatars.items():
            lines.append(f"  avatar {avatar}: joined {info['joined']}, left {info['left']}, "
                         f"{info['specs']} specs, motions {info['motions']}")
        lines.append(f"damaged    {len(self.damage)} region(s)")
        lines.extend(f"  {d}" for d in self.damage)
        return "\n".join(lines)


def _times(record: Record) -> float:
    return record.server_time if isinstance(record, Header) else record.time


class Replay:
    """The world states of a log, and their poses under ``database``.

    ``log``: from :func:`read_log`.  ``database``: the world's database (its hash is the
    caller's business, see :func:`find_database`).  ``animator``: defaults to
    ``Animator(database)``, exactly what a live client builds.
    """

    def __init__(self, log: Log, database: Database | None = None,
                 animator: Animator | None = None) -> None:
        self.log = log
        self.database = database
        self.animator = animator if animator is not None else (
            Animator(database) if database is not None else None)
        self.steps = self._steps(log.records)
        self._step_times = np.array([s.time for s in self.steps], dtype=np.float64)

    @staticmethod
    def _steps(records: Sequence[Record]) -> tuple[Step, ...]:
        steps: list[Step] = []
        pending: dict[int, Spec] = {}
        for r in records:
            if isinstance(r, SpecRecord):
                pending.pop(r.spec.avatar, None)  # keep tick order = first-dirty order
                pending[r.spec.avatar] = r.spec
            elif isinstance(r, TickRecord):
                if pending:
                    steps.append(Step(r.time, tuple(pending.values())))
                pending = {}
            elif isinstance(r, LeaveRecord):
                pending.pop(r.avatar, None)
                if r.visible:
                    steps.append(Step(r.time, left=(r.avatar,)))
            elif isinstance(r, SnapshotRecord) and not steps and r.specs:
                # Only the start of a file read on its own: otherwise it repeats known state.
                steps.append(Step(r.time, r.specs))
        return tuple(steps)

    # ------------------------------------------------------------- inspect

    def summary(self) -> LogSummary:
        """Avatars, duration, record counts, bytes, database hash, damage."""
        log = self.log
        header = log.header
        counts: Counter[str] = Counter()
        info: dict[int, _AvatarInfo] = {}
        times = [_times(r) for r in log.records]
        for r in log.records:
            counts[type(r).__name__.removesuffix("Record").lower()] += 1
            if isinstance(r, JoinRecord):
                info.setdefault(r.avatar, _AvatarInfo()).joined = r.time
            elif isinstance(r, LeaveRecord):
                info.setdefault(r.avatar, _AvatarInfo()).left = r.time
            elif isinstance(r, SpecRecord):
                a = info.setdefault(r.spec.avatar, _AvatarInfo())
                a.specs += 1
                a.motions[r.spec.motion] += 1
        avatars = {k: {"joined": v.joined, "left": v.left, "specs": v.specs,
                       "motions": dict(sorted(v.motions.items()))}
                   for k, v in sorted(info.items())}
        damage = [f"{name}: {d.length} bytes at offset {d.offset} ({d.reason})"
                  for name, d in log.damage]
        return LogSummary(header.world, header.db_hash.hex(), header.tick_hz, len(log.files),
                          log.size, min(times, default=0.0), max(times, default=0.0),
                          dict(sorted(counts.items())), avatars, damage)

    # --------------------------------------------------------------- state

    def mirror_at(self, t: float) -> Mirror:
        """A Mirror holding the world as of server time ``t`` (every step at or before)."""
        mirror = Mirror()
        for step in self.steps[: int(np.searchsorted(self._step_times, t, side="right"))]:
            self._apply(mirror, step)
        return mirror

    @staticmethod
    def _apply(mirror: Mirror, step: Step) -> None:
        mirror.apply_specs(step.specs, step.time)
        for avatar in step.left:
            mirror.remove(avatar)

    def _require_animator(self) -> Animator:
        if self.animator is None:
            raise RuntimeError("Replay needs the world's database to synthesize poses")
        return self.animator

    def poses(self, at: float, state_at: float | None = None) -> AvatarPoses:
        """Every avatar's world-space pose at server time ``at`` seconds, from the world
        state as of ``state_at`` (default ``at``).  positions (N, S, 3) metres, orientations
        (N, S, 4) xyzw, world space; ids ascending."""
        return self._require_animator().poses(
            self.mirror_at(at if state_at is None else state_at), at)

    # -------------------------------------------------------------- export

    def frames(self, fps: float = 30.0) -> dict[int, tuple[NDArray[np.float64],
                                                            NDArray[np.float32],
                                                            NDArray[np.float32]]]:
        """Every avatar at frame times ``start + k / fps`` over the log, where it is visible.

        Returns avatar id -> (times (F,) server seconds, positions (F, S, 3) float32 metres,
        orientations (F, S, 4) float32 xyzw, world space).  Batched: one synthesis call per
        world state (chunked), the frames of a state shifted into its rows.
        """
        return self._frames(fps, None)

    def _frames(self, fps: float, progress: Progress | None) -> dict[
            int, tuple[NDArray[np.float64], NDArray[np.float32], NDArray[np.float32]]]:
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"Expected `fps` > 0, got {fps}")
        animator = self._require_animator()
        if not self.steps:
            return {}
        start = self.steps[0].time
        end = max(_times(r) for r in self.log.records)
        times = start + np.arange(int(np.floor((end - start) * fps)) + 1) / fps
        bounds = np.searchsorted(times, np.append(self._step_times, np.inf), side="left")
        mirror = Mirror()
        jobs: list[tuple[Columns, NDArray[np.float64]]] = []
        for i, step in enumerate(self.steps):  # loop over world states, not frames
            self._apply(mirror, step)
            frame_t = times[bounds[i]:bounds[i + 1]]
            cols = mirror.columns()
            if len(cols) and frame_t.size:
                per = max(1, _CHUNK_ROWS // len(cols))
                jobs.extend((cols, frame_t[k:k + per]) for k in range(0, frame_t.size, per))
        out_ids, out_t, out_p, out_q = [], [], [], []
        for done, (cols, frame_t) in enumerate(jobs):
            rows = _shifted(cols, frame_t)
            poses = animator.poses(rows, 0.0)
            out_ids.append(rows.ids)
            out_t.append(np.repeat(frame_t, len(cols)))
            out_p.append(poses.positions)
            out_q.append(poses.orientations)
            if progress is not None:
                progress(done + 1, len(jobs))
        if not out_ids:
            return {}
        ids, t = np.concatenate(out_ids), np.concatenate(out_t)
        pos, ori = np.concatenate(out_p), np.concatenate(out_q)
        order = np.lexsort((t, ids))
        ids, t, pos, ori = ids[order], t[order], pos[order], ori[order]
        cuts = np.flatnonzero(np.diff(ids)) + 1
        return {int(g[0]): (tt, pp, qq) for g, tt, pp, qq in zip(
            np.split(ids, cuts), np.split(t, cuts), np.split(pos, cuts), np.split(ori, cuts))}

    def export(self, directory: str | os.PathLike[str], fps: float = 30.0,
               fmt: Literal["bvh", "npz"] = "npz", progress: Progress | None = None) -> list[Path]:
        """Write one file per avatar into ``directory``: ``avatar-NNNNN.bvh`` (through
        ``motion_db.raw.from_pose`` + ``motion_db.bvh.write``) or ``avatar-NNNNN.npz``
        (``times`` (F,) server seconds, ``positions`` (F, S, 3), ``orientations`` (F, S, 4),
        world space).  ``progress(done, total)`` is called per synthesis batch."""
        if fmt not in ("bvh", "npz"):
            raise ValueError(f"Expected `fmt` 'bvh' or 'npz', got {fmt!r}")
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        frames = self._frames(fps, progress)
        written: list[Path] = []
        for avatar, (t, pos, ori) in frames.items():  # one file per avatar
            path = out / f"avatar-{avatar:05d}.{fmt}"
            if fmt == "npz":
                np.savez(path, times=t, positions=pos, orientations=ori,
                         avatar=np.int64(avatar), fps=np.float64(fps))
            else:
                path.write_text(self._bvh(pos, ori, fps), encoding="utf-8")
            written.append(path)
        return written

    def _bvh(self, pos: NDArray[np.float32], ori: NDArray[np.float32], fps: float) -> str:
        from motion_db import bvh, raw
        from motion_db.cli import skeleton_template
        from synthesis.pose import Pose

        assert self.database is not None
        skeleton = self.database.skeleton
        clip = raw.from_pose(skeleton, Pose(pos, ori), skeleton_template(skeleton),
                             frame_time=1.0 / fps)
        return bvh.write(clip)


def _shifted(cols: Columns, frame_t: NDArray[np.float64]) -> Columns:
    """``cols`` repeated once per frame, times shifted so that evaluating at server time 0
    gives each row its frame's time: ``at - t0 == t - t0`` exactly (IEEE subtraction is
    sign-symmetric), so rows match what ``Animator.poses(cols, t)`` computes."""
    n, f = len(cols), frame_t.size
    shift = np.repeat(frame_t, n)  # frame-major rows: frame k, avatar j at k * n + j

    def rep(a: NDArray[_T]) -> NDArray[_T]:
        out: NDArray[_T] = np.tile(a, (f,) + (1,) * (a.ndim - 1))
        return out

    return replace(
        cols, ids=rep(cols.ids), motion=rep(cols.motion), params=rep(cols.params),
        t0=rep(cols.t0) - shift, place=rep(cols.place), since=rep(cols.since) - shift,
        has_prev=rep(cols.has_prev), prev_motion=rep(cols.prev_motion),
        prev_params=rep(cols.prev_params), prev_t0=rep(cols.prev_t0) - shift,
        prev_place=rep(cols.prev_place), texts=cols.texts * f)
