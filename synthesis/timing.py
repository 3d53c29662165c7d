"""Motions in time: resampling, sampling at times, interpolating whole motions.

This is the offline / whole-motion API (the per-frame path lives in ``frame.py`` and uses the
same time semantics). A motion is a :class:`~synthesis.pose.Pose` whose *first* axis is time:
positions ``(T, ..., S, 3)`` and orientations ``(T, ..., S, 4)``.

Time semantics, used everywhere in this module:

- open motion of n samples over duration D: sample i is at ``i * D / (n - 1)``;
- cyclic motion of n samples over one period D: sample i is at phase ``i * D / n``, sample n
  is sample 0 again, moved by the per-cycle ``displacement`` (3,) metres, so at time t the
  figure has travelled ``floor(t / D) * displacement`` plus the within-cycle motion.

Between samples positions are lerped (eq. 1) and orientations slerped (eq. 2). Examples of
different durations are brought to a common sample count, interpolated pose by pose, their
durations interpolated by the same coefficient, and the result resampled to that duration;
coefficient 0 or 1 returns the example itself, with its own duration and sample count.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from .pose import Pose

__all__ = [
    "SegmentedMotion",
    "align_segments",
    "blend_motions",
    "blend_poses",
    "blend_segmented",
    "close_loop",
    "cycle_displacement",
    "interpolate_motions",
    "resample",
    "resample_to_rate",
    "sample_at",
    "sample_count",
    "sample_times",
]

Motion = tuple[Pose, float]


# --------------------------------------------------------------------------- validation


def _check_motion(pose: object, name: str = "pose") -> Pose:
    if not isinstance(pose, Pose):
        raise TypeError(f"Expected `{name}` to be a Pose, got {type(pose).__name__}")
    if pose.positions.ndim < 3:
        raise ValueError(
            f"Expected `{name}` to be a motion with positions (T, ..., S, 3), "
            f"got {pose.positions.shape}")
    if pose.positions.shape[0] < 1:
        raise ValueError(f"Expected `{name}` to have at least one sample, got T = 0")
    return pose


def _check_duration(duration: object, name: str = "duration") -> float:
    d = float(duration)  # type: ignore[arg-type]
    if not (np.isfinite(d) and d > 0):
        raise ValueError(f"Expected `{name}` to be a finite duration > 0 seconds, got {duration}")
    return d


def _check_count(n: object, name: str = "n") -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"Expected `{name}` to be an integer >= 1, got {n}")
    return int(n)


def _check_displacement(displacement: ArrayLike | None, name: str = "displacement"
                        ) -> NDArray[np.float64]:
    if displacement is None:
        return np.zeros(3)
    d = np.asarray(displacement, dtype=np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise ValueError(f"Expected `{name}` to be finite with shape (3,), got {d.shape}")
    return d


# --------------------------------------------------------------------------- kernels


def _float_dtype(*arrays: NDArray[np.generic]) -> np.dtype[np.floating]:
    dt = np.result_type(*arrays)
    return np.dtype(dt) if dt.kind == "f" else np.dtype(np.float64)


def _sample_fractional(pose: Pose, f: NDArray[np.float64], cyclic: bool,
                       displacement: NDArray[np.float64]) -> Pose:
    """Kernel: the motion at fractional sample indices ``f (M,)`` -> Pose (M, ..., S, ...).

    Exact at integer indices: the position weights are ``(1 - u, u)`` (exact at both ends)
    and at the last open sample ``lo == hi`` so nothing is slerped at all.
    """
    pos, ori = pose.positions, pose.orientations
    dtype = _float_dtype(pos, ori)
    t = pos.shape[0]
    base = np.floor(f)
    u = f - base
    lo_raw = base.astype(np.intp)
    if cyclic:
        hi_raw = lo_raw + 1
        lo, hi = lo_raw % t, hi_raw % t
        lead = (f.shape[0],) + (1,) * (pos.ndim - 1)
        disp = displacement.astype(dtype)
        p_lo = pos[lo] + (lo_raw // t).astype(dtype).reshape(lead) * disp
        p_hi = pos[hi] + (hi_raw // t).astype(dtype).reshape(lead) * disp
    else:
        lo = np.minimum(lo_raw, t - 1)
        hi = np.minimum(lo + 1, t - 1)
        u = f - lo
        p_lo, p_hi = pos[lo], pos[hi]
    ub = u.reshape((f.shape[0],) + (1,) * (pos.ndim - 2))
    w = ub[..., None]
    positions = ((1.0 - w) * p_lo + w * p_hi).astype(dtype)
    orientations = quat.slerp(ori[lo].astype(dtype), ori[hi].astype(dtype), ub.astype(dtype))
    return Pose(positions, orientations.astype(dtype))


def blend_poses(a: Pose, b: Pose, u: float) -> Pose:
    """Lerp positions and slerp orientations of two equal-shape poses by ``u``.

    a, b: Pose (..., S, ...) of the same shape; u: scalar coefficient (0 -> a, 1 -> b).
    Returns a new Pose; exact at u = 0 and u = 1 (orientations up to quaternion sign at 1).
    """
    if a.positions.shape != b.positions.shape:
        raise ValueError(f"Expected poses of equal shape, got {a.positions.shape} "
                         f"and {b.positions.shape}")
    dtype = _float_dtype(a.positions, b.positions, a.orientations, b.orientations)
    uu = np.asarray(u, dtype=np.float64)
    positions = ((1.0 - uu) * a.positions + uu * b.positions).astype(dtype)
    orientations = quat.slerp(a.orientations.astype(dtype), b.orientations.astype(dtype),
                              np.broadcast_to(uu.astype(dtype), a.orientations.shape[:-1]))
    return Pose(positions, orientations)


def _copy(pose: Pose) -> Pose:
    return Pose(pose.positions.copy(), pose.orientations.copy())


# --------------------------------------------------------------------------- public API


def sample_times(n: int, duration: float, cyclic: bool = False) -> NDArray[np.float64]:
    """Times (n,) seconds of the samples of a motion: ``i D / (n - 1)`` open, ``i D / n`` cyclic.

    An open motion of one sample has its only sample at 0.
    """
    n = _check_count(n)
    d = _check_duration(duration)
    i = np.arange(n, dtype=np.float64)
    if cyclic:
        return i * d / n
    return i * d / (n - 1) if n > 1 else np.zeros(1)


def sample_count(duration: float, fps: float, cyclic: bool = False) -> int:
    """Number of samples that gives a motion of ``duration`` seconds the rate ``fps`` (Hz).

    ``round(D fps) + 1`` for an open motion (both ends are samples), ``round(D fps)`` for a
    cyclic one (the end is sample 0 again); at least 2 open and 1 cyclic.
    """
    d = _check_duration(duration)
    rate = _check_duration(fps, "fps")
    k = round(d * rate)
    return max(k, 1) if cyclic else max(k + 1, 2)


def resample(pose: Pose, n: int, cyclic: bool = False,
             displacement: ArrayLike | None = None) -> Pose:
    """Resample a motion to ``n`` samples over the same duration.

    pose: Pose (T, ..., S, ...) — a motion, time first. Open: new sample j is at source index
    ``j (T - 1) / (n - 1)`` (both ends kept exactly). Cyclic: new sample j is at phase j / n,
    source index ``j T / n``, wrapping from sample T - 1 to sample 0 moved by ``displacement``
    (3,) metres per cycle (default zero). ``n == T`` returns an exact copy.
    Returns Pose (n, ..., S, ...) in the input's float dtype.
    """
    pose = _check_motion(pose)
    n = _check_count(n)
    disp = _check_displacement(displacement)
    t = pose.positions.shape[0]
    j = np.arange(n, dtype=np.float64)
    if cyclic:
        f = j * t / n
    else:
        f = j * (t - 1) / (n - 1) if n > 1 else np.zeros(1)
    return _sample_fractional(pose, f, cyclic, disp)


def sample_at(pose: Pose, times: ArrayLike, duration: float, cyclic: bool = False,
              displacement: ArrayLike | None = None) -> Pose:
    """The motion at arbitrary times.

    pose: Pose (T, ..., S, ...), time first, spanning ``duration`` seconds (open) or one period
    (cyclic). times: (...) seconds. Open motions hold their end poses outside [0, D]; cyclic
    motions wrap, travelling ``floor(t / D) * displacement`` (3,) metres. Returns Pose with
    leading shape ``times.shape`` followed by the pose's own trailing shape.
    """
    pose = _check_motion(pose)
    d = _check_duration(duration)
    disp = _check_displacement(displacement)
    tt = np.asarray(times, dtype=np.float64)
    if not np.all(np.isfinite(tt)):
        raise ValueError("Expected `times` to be finite")
    t = pose.positions.shape[0]
    flat = tt.reshape(-1)
    if cyclic:
        f = flat / d * t
    else:
        f = np.clip(flat / d, 0.0, 1.0) * (t - 1)
    out = _sample_fractional(pose, f, cyclic, disp)
    tail_p, tail_q = pose.positions.shape[1:], pose.orientations.shape[1:]
    return Pose(out.positions.reshape(tt.shape + tail_p),
                out.orientations.reshape(tt.shape + tail_q))


def resample_to_rate(pose: Pose, duration: float, fps: float, cyclic: bool = False,
                     displacement: ArrayLike | None = None) -> Pose:
    """Resample a motion of ``duration`` seconds to the rate ``fps`` (see :func:`sample_count`).

    pose: Pose (T, ..., S, ...). Returns Pose (n, ..., S, ...), n = ``sample_count(D, fps)``.
    """
    return resample(pose, sample_count(duration, fps, cyclic), cyclic, displacement)


def _check_weights(k: int, weights: ArrayLike | None, u: float | None) -> NDArray[np.float64]:
    if (weights is None) == (u is None):
        raise ValueError("Give exactly one of `weights` and `u`")
    if u is not None:
        if k != 2:
            raise ValueError(f"A coefficient `u` blends exactly 2 examples, got {k}")
        uu = float(u)
        if not np.isfinite(uu):
            raise ValueError(f"Expected `u` to be finite, got {u}")
        return np.array([1.0 - uu, uu])
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (k,):
        raise ValueError(f"Expected `weights` to have shape ({k},), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("Expected `weights` to be finite and >= 0")
    if abs(w.sum() - 1.0) > 1e-6:
        raise ValueError(f"Expected `weights` to sum to 1, got {w.sum()}")
    return w


def interpolate_motions(examples: Sequence[Motion], weights: ArrayLike | None = None, *,
                        u: float | None = None, fps: float | None = None, cyclic: bool = False,
                        displacements: ArrayLike | None = None) -> Motion:
    """Interpolate whole example motions and their durations (the paper's motion blend).

    examples: K pairs ``(pose (T_k, ..., S, ...), duration_k seconds)``; all poses share the
        trailing shape, sample counts may differ.
    weights: (K,) >= 0 summing to 1, or ``u`` for two examples (weights ``(1 - u, u)``; any
        finite u, extrapolating outside [0, 1]).
    fps: if given, the result is resampled to the interpolated duration at this rate (Hz);
        otherwise it keeps the common sample count ``max(T_k)``.
    cyclic: the examples are cycles (wrap in time); ``displacements (K, 3)`` metres per cycle.
    Returns ``(pose, duration)``. Orientations blend by successive slerps (the K = 2 case is
    one slerp by u); a one-hot weight returns that example exactly, with its own duration and
    sample count. The duration (and a cyclic displacement) interpolate linearly.
    """
    k = len(examples)
    if k < 1:
        raise ValueError("Need at least one example motion")
    poses = [_check_motion(p, f"examples[{i}]") for i, (p, _) in enumerate(examples)]
    durations = np.array([_check_duration(d, f"examples[{i}] duration")
                          for i, (_, d) in enumerate(examples)])
    tail = poses[0].positions.shape[1:]
    for i, p in enumerate(poses):
        if p.positions.shape[1:] != tail:
            raise ValueError(f"Expected examples[{i}] to have shape (T, *{tail}), "
                             f"got {p.positions.shape}")
    w = _check_weights(k, weights, u)
    if displacements is None:
        disps = np.zeros((k, 3))
    else:
        disps = np.asarray(displacements, dtype=np.float64)
        if disps.shape != (k, 3) or not np.all(np.isfinite(disps)):
            raise ValueError(f"Expected `displacements` to be finite with shape ({k}, 3), "
                             f"got {disps.shape}")
    hot = np.flatnonzero(w == 1.0)
    if hot.size == 1 and np.count_nonzero(w) == 1:
        i = int(hot[0])
        return _copy(poses[i]), float(durations[i])
    duration = float(w @ durations)
    if not duration > 0:
        raise ValueError(f"Interpolated duration {duration} s is not > 0")
    n = max(p.positions.shape[0] for p in poses)
    aligned = [resample(p, n, cyclic, disps[i]) for i, p in enumerate(poses)]
    # Successive slerps: after step i the accumulator is the normalised blend of examples
    # 0..i, so the K = 2 case is exactly eq. 1 / eq. 2 with coefficient u.
    out, acc = aligned[0], w[0]
    for i in range(1, k):
        total = acc + w[i]
        if total == 0.0:
            continue
        out = blend_poses(out, aligned[i], w[i] / total)
        acc = total
    if fps is not None:
        out = resample_to_rate(out, duration, fps, cyclic, w @ disps)
    return out, duration


def blend_motions(a: Motion, b: Motion, u: float, *, cyclic: bool = False,
                  displacements: ArrayLike | None = None) -> Motion:
    """The 1-D building block of a grid of motions: blend ``a`` and ``b`` by ``u``.

    a, b: ``(pose (T, ..., S, ...), duration seconds)``. Returns ``(pose, duration)`` with
    ``max(T_a, T_b)`` samples and duration ``(1 - u) D_a + u D_b``; u = 0 / 1 returns ``a`` /
    ``b`` exactly. Apply it axis after axis, then :func:`resample_to_rate` once at the end.
    displacements: (2, 3) metres per cycle for cyclic examples (blend them with the same u).
    """
    return interpolate_motions([a, b], u=u, cyclic=cyclic, displacements=displacements)


def cycle_displacement(pose: Pose, segment: int = 0, vertical: bool = False
                       ) -> NDArray[np.float64]:
    """Per-cycle travel (3,) metres, model space, of a cycle captured with both ends.

    pose: Pose (T, S, ...) whose last sample is the first sample of the next cycle. The travel
    is that of ``segment`` (the root by default), with the vertical (Y) part zeroed unless
    ``vertical`` (a walk on level ground returns to its height).
    """
    pose = _check_motion(pose)
    if pose.positions.ndim != 3:
        raise ValueError(f"Expected `pose` to have positions (T, S, 3), got {pose.positions.shape}")
    if not 0 <= segment < pose.segments:
        raise ValueError(f"Expected `segment` in 0..{pose.segments - 1}, got {segment}")
    d: NDArray[np.float64] = (pose.positions[-1, segment]
                              - pose.positions[0, segment]).astype(np.float64)
    if not vertical:
        d[1] = 0.0
    return d


def close_loop(pose: Pose, blend_samples: int, displacement: ArrayLike | None = None) -> Pose:
    """Make a captured cycle seamless, in the cyclic convention.

    pose: Pose (T, ..., S, ...), T >= 2, a cycle captured with both ends: sample T - 1 is
    meant to be sample 0 of the next cycle, moved by ``displacement`` (3,) metres (default
    :func:`cycle_displacement` for a (T, S, ...) pose, else zero). The mismatch between the
    two ends is split in half: the first and the last ``blend_samples`` samples are bent
    towards the midway boundary pose with a smoothstep weight (1 at the ends, 0 inside).
    Returns Pose (T - 1, ..., S, ...): samples at phases i / (T - 1), whose wrap
    (sample T - 1 = sample 0 + displacement) is exact.
    """
    pose = _check_motion(pose)
    t = pose.positions.shape[0]
    if t < 2:
        raise ValueError(f"Expected a cycle of at least 2 samples, got T = {t}")
    m = int(blend_samples)
    if m != blend_samples or m < 0 or 2 * m > t:
        raise ValueError(f"Expected `blend_samples` an integer in 0..{t // 2}, got {blend_samples}")
    if displacement is None and pose.positions.ndim == 3:
        disp = cycle_displacement(pose)
    else:
        disp = _check_displacement(displacement)
    dtype = _float_dtype(pose.positions, pose.orientations)
    pos = pose.positions.astype(np.float64)
    ori = pose.orientations.astype(np.float64)
    first_p, last_p = pos[0], pos[-1] - disp
    first_q = ori[0]
    last_q = quat.align_hemisphere(ori[-1], first_q)
    mid_p = 0.5 * (first_p + last_p)
    mid_q = quat.slerp(first_q, last_q, np.full(first_q.shape[:-1], 0.5))
    # Corrections that take each end onto the midway pose; ramped in over m samples.
    fix_p0, fix_p1 = mid_p - first_p, mid_p - last_p
    fix_q0 = quat.multiply(mid_q, quat.conjugate(first_q))
    fix_q1 = quat.multiply(mid_q, quat.conjugate(last_q))
    s = np.zeros(t)
    if m > 0:
        x = 1.0 - np.arange(m) / m
        s[:m] = x * x * (3.0 - 2.0 * x)
    s_end = s[::-1]  # weight of the end correction, 1 at sample T - 1
    lead = (t,) + (1,) * (pos.ndim - 1)
    new_pos = pos + s.reshape(lead) * fix_p0 + s_end.reshape(lead) * fix_p1
    ident = quat.identity(fix_q0.shape[:-1])
    wq = (t,) + (1,) * (ori.ndim - 2)
    r0 = quat.slerp(ident, fix_q0, s.reshape(wq))
    r1 = quat.slerp(ident, fix_q1, s_end.reshape(wq))
    new_ori = quat.normalize(quat.multiply(r1, quat.multiply(r0, ori)))
    # Samples outside both ramps stay bit-for-bit as captured.
    touched = ((s > 0) | (s_end > 0)).reshape(lead)
    new_pos = np.where(touched, new_pos, pos)
    new_ori = np.where(touched, new_ori, ori)
    # Sample T - 1 is now the midway pose plus displacement: the next cycle's sample 0.
    return Pose(new_pos[:-1].astype(dtype), new_ori[:-1].astype(dtype))


# --------------------------------------------------------------------------- segmented


def _readonly_pose(pose: Pose) -> Pose:
    p, q = np.array(pose.positions, copy=True), np.array(pose.orientations, copy=True)
    p.setflags(write=False)
    q.setflags(write=False)
    return Pose(p, q)


class SegmentedMotion:
    """A motion of K timed segments (a reach: rest -> target, target -> rest). Frozen.

    pose: Pose (T, ..., S, ...), time first, all segments end to end; the boundary poses are
        shared, so segment k is samples ``boundaries[k] .. boundaries[k + 1]`` inclusive.
    boundaries: K + 1 rising sample indices, 0 = b_0 < ... < b_K = T - 1.
    durations: (K,) seconds > 0, segment k lasting ``durations[k]``; within a segment sample
        i is at ``i * D_k / (n_k - 1)`` as for any open motion.
    Build one from separate segment poses with :meth:`from_segments`.
    """

    __slots__ = ("boundaries", "durations", "pose")
    pose: Pose
    boundaries: tuple[int, ...]
    durations: NDArray[np.float64]

    def __init__(self, pose: Pose, boundaries: Sequence[int], durations: ArrayLike) -> None:
        pose = _check_motion(pose)
        t = pose.positions.shape[0]
        b = tuple(int(x) for x in boundaries)
        if len(b) < 2 or b[0] != 0 or b[-1] != t - 1 or any(x >= y for x, y in pairwise(b)):
            raise ValueError(f"Expected `boundaries` to rise from 0 to T - 1 = {t - 1}, got {b}")
        d = np.array(durations, dtype=np.float64)
        if d.shape != (len(b) - 1,):
            raise ValueError(f"Expected `durations` to have shape ({len(b) - 1},), got {d.shape}")
        if not np.all(np.isfinite(d)) or np.any(d <= 0):
            raise ValueError("Expected `durations` to be finite and > 0 seconds")
        d.setflags(write=False)
        object.__setattr__(self, "pose", _readonly_pose(pose))
        object.__setattr__(self, "boundaries", b)
        object.__setattr__(self, "durations", d)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"SegmentedMotion is frozen; cannot set {name!r}")

    def __repr__(self) -> str:
        return (f"SegmentedMotion(samples={self.samples}, boundaries={self.boundaries}, "
                f"durations={self.durations.tolist()})")

    @classmethod
    def from_segments(cls, segments: Sequence[Pose], durations: ArrayLike,
                      atol: float = 1e-4) -> SegmentedMotion:
        """Join K segment motions (each Pose (n_k, ..., S, ...), n_k >= 2) end to end.

        The last pose of segment k must equal the first of segment k + 1 within ``atol``
        metres (and rotations); the shared pose is kept once (segment k's).
        """
        segs = [_check_motion(s, f"segments[{i}]") for i, s in enumerate(segments)]
        if not segs:
            raise ValueError("Need at least one segment")
        for i, s in enumerate(segs):
            if s.positions.shape[0] < 2:
                raise ValueError(f"Expected segments[{i}] to have >= 2 samples")
            if s.positions.shape[1:] != segs[0].positions.shape[1:]:
                raise ValueError(f"Expected segments[{i}] to have shape "
                                 f"(n, *{segs[0].positions.shape[1:]}), got {s.positions.shape}")
        for i in range(len(segs) - 1):
            if not segs[i][-1].allclose(segs[i + 1][0], atol=atol):
                raise ValueError(f"Segments {i} and {i + 1} do not share their boundary pose")
        return cls(*_join(segs), durations)

    @property
    def count(self) -> int:
        """Number of segments K."""
        return len(self.boundaries) - 1

    @property
    def samples(self) -> int:
        """Total sample count T (boundary poses counted once)."""
        return int(self.pose.positions.shape[0])

    @property
    def duration(self) -> float:
        """Total duration in seconds."""
        return float(self.durations.sum())

    def segment_samples(self) -> tuple[int, ...]:
        """(K,) sample counts n_k of the segments, boundaries included."""
        return tuple(y - x + 1 for x, y in zip(self.boundaries, self.boundaries[1:]))

    def segment(self, k: int) -> Pose:
        """Segment k as a motion Pose (n_k, ..., S, ...), both boundary poses included."""
        if not 0 <= k < self.count:
            raise IndexError(f"Segment {k} outside 0..{self.count - 1}")
        return self.pose[self.boundaries[k]: self.boundaries[k + 1] + 1]

    def boundary_pose(self, k: int) -> Pose:
        """Boundary pose k (0..K), Pose (..., S, ...): where a reach's parameters are read."""
        if not 0 <= k <= self.count:
            raise IndexError(f"Boundary {k} outside 0..{self.count}")
        return self.pose[self.boundaries[k]]

    def sample(self, t: ArrayLike) -> Pose:
        """The motion at times ``t (...)`` seconds (held at the ends outside [0, duration]).

        Returns Pose with leading shape ``t.shape``. Segment k covers
        ``[sum(D_<k), sum(D_<=k)]``; a time exactly on a boundary gives the boundary pose.
        """
        tt = np.asarray(t, dtype=np.float64)
        if not np.all(np.isfinite(tt)):
            raise ValueError("Expected `t` to be finite")
        starts = np.concatenate(([0.0], np.cumsum(self.durations)))
        flat = np.clip(tt.reshape(-1), 0.0, starts[-1])
        k = np.clip(np.searchsorted(starts, flat, side="right") - 1, 0, self.count - 1)
        b = np.asarray(self.boundaries, dtype=np.float64)
        local = np.clip((flat - starts[k]) / self.durations[k], 0.0, 1.0)
        f = b[k] + local * (b[k + 1] - b[k])
        out = _sample_fractional(self.pose, f, False, np.zeros(3))
        return Pose(out.positions.reshape(tt.shape + self.pose.positions.shape[1:]),
                    out.orientations.reshape(tt.shape + self.pose.orientations.shape[1:]))


def _join(segs: Sequence[Pose]) -> tuple[Pose, tuple[int, ...]]:
    pos = [segs[0].positions] + [s.positions[1:] for s in segs[1:]]
    ori = [segs[0].orientations] + [s.orientations[1:] for s in segs[1:]]
    counts = [s.positions.shape[0] - 1 for s in segs]
    bounds = tuple(int(x) for x in np.concatenate(([0], np.cumsum(counts))))
    return Pose(np.concatenate(pos), np.concatenate(ori)), bounds


def align_segments(motions: Sequence[SegmentedMotion]) -> tuple[SegmentedMotion, ...]:
    """Resample every segment k of every motion to the common count ``max_m n_k``.

    motions: segmented motions with the same segment count K and trailing pose shape.
    Boundary poses are kept exactly (open resampling keeps both ends); durations unchanged.
    Afterwards all motions have identical ``boundaries`` and blend sample by sample.
    """
    if not motions:
        raise ValueError("Need at least one segmented motion")
    for i, m in enumerate(motions):
        if not isinstance(m, SegmentedMotion):
            raise TypeError(f"Expected motions[{i}] to be a SegmentedMotion")
        if m.count != motions[0].count:
            raise ValueError(f"Expected {motions[0].count} segments, motions[{i}] has {m.count}")
        if m.pose.positions.shape[1:] != motions[0].pose.positions.shape[1:]:
            raise ValueError(f"motions[{i}] has pose shape {m.pose.positions.shape[1:]}, "
                             f"expected {motions[0].pose.positions.shape[1:]}")
    counts = np.max([m.segment_samples() for m in motions], axis=0)
    out = []
    for m in motions:
        if m.segment_samples() == tuple(int(c) for c in counts):
            out.append(m)
            continue
        segs = [resample(m.segment(k), int(counts[k])) for k in range(m.count)]
        out.append(SegmentedMotion(*_join(segs), m.durations))
    return tuple(out)


def blend_segmented(a: SegmentedMotion, b: SegmentedMotion, u: float) -> SegmentedMotion:
    """Blend two segmented motions segment by segment with coefficient ``u``.

    Both are aligned (:func:`align_segments`), then blended sample by sample (lerp positions,
    slerp orientations) and each segment's duration interpolated linearly. u = 0 / 1 returns
    ``a`` / ``b`` itself.
    """
    uu = float(u)
    if not np.isfinite(uu):
        raise ValueError(f"Expected `u` to be finite, got {u}")
    aa, bb = align_segments([a, b])
    if uu == 0.0:
        return a
    if uu == 1.0:
        return b
    durations = (1.0 - uu) * aa.durations + uu * bb.durations
    if np.any(durations <= 0):
        raise ValueError(f"Interpolated segment durations {durations} are not all > 0")
    return SegmentedMotion(blend_poses(aa.pose, bb.pose, uu), aa.boundaries, durations)
