"""The one batched call per frame: every avatar's pose from (motion, params, time).

``synthesize_frame`` (or a ``FrameSampler`` built once and called every frame) evaluates N
avatars, each playing one motion type of a database at its own parameters and time:

1. Window and weights. The parameters give each avatar a grid cell and the corner weights
   of ``blend`` (products of per-axis weights; the Catmull-Rom basis on cubic axes).
2. Timing. Durations are blended with the same weights (a scalar multilinear blend) and
   the avatar's time is mapped to a fractional sample index ``j + f``:
   cyclic: ``phase = t / D mod 1``, sample ``phase * T``; the neighbour of sample T - 1 is
   sample 0 moved by the displacement, and the figure has also travelled
   ``floor(t / D)`` times the blended displacement. Segmented: the segment k is found in
   the cumulative blended durations, ``t`` is clamped to ``[0, total]``, and the sample is
   ``b_k + (b_{k+1} - b_k) * (t - start_k) / D_k``. A pose family has the one sample 0.
3. Sampling and blending. Every corner example is sampled at ``j + f`` (positions lerp,
   orientations slerp, or nlerp in fast mode) and the corners are blended (the tree in
   exact mode, one weighted sum in fast mode).

Because all examples share the common sample count T, sampling each at the same fractional
index is exactly "resample every example to the interpolated duration, then blend pose by
pose" of the paper; and with coefficients 0 or 1 an example comes back with its own
duration. Positions are linear in the samples, so exact mode computes them with the same
weighted sum as fast mode (identical to the tree of lerps up to rounding); only the
orientations go through the slerp tree.

Speed: per motion type the sampler precomputes, once, a *block table*: for every grid cell
and sample j the W corner samples of the cell's window, contiguous, in float32, with
positions and orientations side by side ((C * T', W * 7 * S)), quaternions already flipped
into the hemisphere of the cell's base corner and the base corner made continuous along
time (sample T of a cyclic motion is stored as sample 0 plus the displacement). Each frame is
then one ``take`` of one or two consecutive rows per avatar and one batched matrix product
with the weights, in chunks of about a thousand avatars so the working set stays in cache.
Tables larger than ``max_table_bytes`` fall back to gathering the corners every frame and
aligning them on the fly (the same numbers, slower).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .batch import check_batch
from .blend import (
    base_corner,
    corner_weights,
    slerp_components,
    tree_orientations,
    window_from_lower,
)
from .grid import Grid
from .motion import MotionType
from .pose import Pose
from .quaternion import multiply

__all__ = ["FrameMode", "FrameSampler", "place", "synthesize_frame"]

FrameMode = Literal["fast", "exact"]

_CHUNK = 1024
_MAX_TABLE_BYTES = 256 * 2**20
# Blended durations are clamped to this (seconds): a cubic blend of positive durations can
# overshoot below zero far outside the examples, and a duration must stay positive.
_MIN_DURATION = 1e-4
_PAIR = np.array([0, 1], dtype=np.intp)


@dataclass(frozen=True, eq=False)
class _Compiled:
    """Per motion type, precomputed once: block table and per-cell window data."""

    motion: MotionType
    grid: Grid
    kind: str
    samples: int          # T
    rows_per_cell: int    # T' (T + 1 for cyclic)
    window: int           # W
    cell_shape: tuple[int, ...]
    cell_strides: NDArray[np.intp]
    table: NDArray[np.float32] | None   # (C * T', W * 7 * S) or None (too large)
    nodes: NDArray[np.float32]          # (G * T', S, 7) the fallback source
    cell_window: NDArray[np.intp]       # (C, W) flat node indices
    durations: NDArray[np.float64]      # (C, W, K)
    displacement: NDArray[np.float64]   # (C, W, 3)
    boundaries: NDArray[np.float64]     # (K + 1,)


def _compile(m: MotionType, max_table_bytes: int) -> _Compiled:
    grid = m.grid
    s, t = m.segments, m.samples
    cell_shape = tuple(a.count if a.periodic else a.count - 1 for a in grid.axes)
    lower = np.stack(np.unravel_index(np.arange(int(np.prod(cell_shape))), cell_shape), axis=-1)
    win = window_from_lower(grid, lower)                                 # (C, W)
    g = int(np.prod(grid.shape))
    pos = m.positions.reshape(g, t, s, 3)
    ori = m.orientations.reshape(g, t, s, 4)
    disp = m.displacement.reshape(g, 3)
    if m.kind == "cyclic":
        # Sample T is sample 0 one cycle on: the wrap needs no special case at run time.
        pos = np.concatenate((pos, pos[:, :1] + disp[:, None, None, :]), axis=1)
        ori = np.concatenate((ori, ori[:, :1]), axis=1)
    rows = pos.shape[1]
    nodes = np.ascontiguousarray(np.concatenate((pos, ori), axis=-1), dtype=np.float32)
    c, w = win.shape
    nbytes = c * rows * w * s * 7 * 4
    table = None
    if nbytes <= max_table_bytes:
        blk = _align_block(nodes[win].transpose(0, 2, 1, 3, 4), base_corner(grid))
        # Rows of (W, 7, S): components outermost, so the exact mode's per-component
        # arrays are contiguous runs of S and the weighted sum is one matmul over W.
        table = np.ascontiguousarray(blk.transpose(0, 1, 2, 4, 3), dtype=np.float32)
        table = table.reshape(c * rows, w * 7 * s)
    dur = m.durations.reshape(g, -1).astype(np.float64)
    return _Compiled(
        motion=m, grid=grid, kind=m.kind, samples=t, rows_per_cell=rows, window=w,
        cell_shape=cell_shape,
        cell_strides=np.cumprod((cell_shape[1:] + (1,))[::-1])[::-1].astype(np.intp),
        table=table, nodes=nodes.reshape(g * rows, s, 7), cell_window=win,
        durations=dur[win], displacement=disp.astype(np.float64)[win],
        boundaries=np.asarray(m.boundaries, dtype=np.float64))


def _align_block(blk: NDArray[np.float32], base: int) -> NDArray[np.float32]:
    """Flip quaternions of ``blk (..., T', W, S, 7)`` into the base corner's hemisphere.

    The base corner is first made continuous along the sample axis, then every corner at
    each sample is aligned to the base corner at that sample. Returns a new array.
    """
    out = blk.copy()
    ref = out[..., base, :, 3:]                                          # (..., T', S, 4)
    if ref.shape[-3] > 1:
        d = np.sum(ref[..., 1:, :, :] * ref[..., :-1, :, :], axis=-1)
        flips = np.cumsum(d < 0, axis=-2) % 2
        sign = np.concatenate((np.zeros_like(flips[..., :1, :]), flips), axis=-2)
        ref = np.where(sign[..., None] == 1, -ref, ref)
    d = np.sum(out[..., 3:] * ref[..., None, :, :], axis=-1, keepdims=True)
    out[..., 3:] = np.where(d < 0, -out[..., 3:], out[..., 3:])
    return out


class FrameSampler:
    """Precomputed synthesis of a database's motion types; call it once per frame.

    motions: the motion types (all with the same segment count S), indexed by the
    ``motion`` argument of ``__call__``. chunk: avatars per vectorised batch (about a
    thousand keeps the temporaries in cache). max_table_bytes: largest block table kept
    per motion type (see the module docstring).
    """

    def __init__(self, motions: Sequence[MotionType], chunk: int = _CHUNK,
                 max_table_bytes: int = _MAX_TABLE_BYTES) -> None:
        motions = tuple(motions)
        if not motions:
            raise ValueError("Expected at least one motion type")
        for m in motions:
            if not isinstance(m, MotionType):
                raise TypeError(f"Expected MotionType, got {type(m).__name__}")
        segs = {m.segments for m in motions}
        if len(segs) != 1:
            raise ValueError(f"All motion types must have the same segment count, got {segs}")
        if int(chunk) < 1:
            raise ValueError(f"Expected `chunk` >= 1, got {chunk}")
        self.motions = motions
        self.segments = segs.pop()
        self.params = max(m.params for m in motions)
        self.chunk = int(chunk)
        self._compiled = tuple(_compile(m, max_table_bytes) for m in motions)

    def __call__(self, motion: ArrayLike, params: ArrayLike, time: ArrayLike,
                 mode: FrameMode = "fast") -> Pose:
        """Poses of N avatars at this frame.

        motion: (N,) int indices into ``motions``; params: (N, P) with P >= the largest p
        (a motion with fewer parameters reads the first p columns), in the axes' units;
        time: (N,) seconds since each avatar's motion started; mode: "fast" (weighted sum,
        nlerp in time) or "exact" (slerp in time and the slerp tree). Returns a Pose with
        positions (N, S, 3) metres, model space, and orientations (N, S, 4), float32.
        """
        mi, prm, tm = self._check(motion, params, time, mode)
        n = mi.shape[0]
        out_p = np.empty((n, self.segments, 3), dtype=np.float32)
        out_q = np.empty((n, self.segments, 4), dtype=np.float32)
        # Work in motion-sorted order so every chunk writes a contiguous slice; one final
        # permutation restores the caller's order (skipped when already sorted).
        in_order = bool(np.all(mi[1:] >= mi[:-1]))
        order = np.arange(n) if in_order else np.argsort(mi, kind="stable")
        ms = mi[order]
        starts = np.searchsorted(ms, np.arange(len(self.motions) + 1))
        for k, comp in enumerate(self._compiled):
            for a in range(int(starts[k]), int(starts[k + 1]), self.chunk):
                b = min(a + self.chunk, int(starts[k + 1]))
                part = slice(a, b) if in_order else order[a:b]
                _evaluate(comp, prm[part, :comp.grid.ndim], tm[part], mode,
                          out_p[a:b], out_q[a:b])
        if not in_order:
            inverse = np.empty_like(order)
            inverse[order] = np.arange(n)
            out_p, out_q = out_p[inverse], out_q[inverse]
        return Pose(out_p, out_q)

    def _check(self, motion: ArrayLike, params: ArrayLike, time: ArrayLike,
               mode: str) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        if mode not in ("fast", "exact"):
            raise ValueError(f"Expected `mode` to be 'fast' or 'exact', got {mode!r}")
        return check_batch(motion, params, time, name="motion", count=len(self.motions),
                           min_params=self.params)


def _timing(c: _Compiled, w64: NDArray[np.float64], cell: NDArray[np.intp],
            t: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.float64],
                                             NDArray[np.float64] | None]:
    """Fractional sample (j, f) per avatar, and the travel offset (n, 3) of cyclic motions."""
    n = t.shape[0]
    if c.kind == "pose":
        return np.zeros(n, dtype=np.intp), np.zeros(n), None
    dur = np.maximum(np.einsum("nw,nwk->nk", w64, c.durations[cell]), _MIN_DURATION)
    if c.kind == "cyclic":
        x = t / dur[:, 0]
        cycles = np.floor(x)
        s = (x - cycles) * c.samples
        j = np.minimum(np.floor(s), c.samples - 1)
        disp = np.einsum("nw,nwk->nk", w64, c.displacement[cell])
        return j.astype(np.intp), s - j, cycles[:, None] * disp
    ends = np.cumsum(dur, axis=1)                                        # (n, K)
    tc = np.clip(t, 0.0, ends[:, -1])
    k = np.sum(tc[:, None] >= ends[:, :-1], axis=1)
    rows = np.arange(n)
    dk = dur[rows, k]
    local = np.clip((tc - (ends[rows, k] - dk)) / dk, 0.0, 1.0)
    b0, b1 = c.boundaries[k], c.boundaries[k + 1]
    s = b0 + local * (b1 - b0)
    j = np.minimum(np.floor(s), c.samples - 2)
    return j.astype(np.intp), s - j, None


def _evaluate(c: _Compiled, params: NDArray[np.float64], t: NDArray[np.float64], mode: str,
              out_p: NDArray[np.float32], out_q: NDArray[np.float32]) -> None:
    """One chunk of n avatars of one motion type, written into out_p (n, S, 3), out_q (n, S, 4)."""
    n = t.shape[0]
    lower, u = c.grid.locate(params)
    cell = lower @ c.cell_strides
    w64 = np.asarray(corner_weights(c.grid, u), dtype=np.float64)       # (n, W)
    j, f, travel = _timing(c, w64, cell, t)
    w = w64.astype(np.float32)
    rows = cell * c.rows_per_cell + j
    timed = c.rows_per_cell > 1
    blk = _gather(c, cell, rows, timed)                                  # (n, R, W, 7, S)
    r, s = blk.shape[1], blk.shape[-1]
    f32 = f.astype(np.float32)[:, None]
    wt = np.concatenate((w * (1.0 - f32), w * f32), axis=1) if timed else w   # (n, R W)
    res = np.matmul(wt[:, None, :], blk.reshape(n, r * c.window, 7 * s)).reshape(n, 7, s)
    pos = res[:, :3].transpose(0, 2, 1)
    if travel is not None:
        pos = pos + travel.astype(np.float32)[:, None, :]
    out_p[...] = pos
    if mode == "fast":
        q = res[:, 3:]
        q = q / np.sqrt(np.einsum("nks,nks->ns", q, q))[:, None, :]
        out_q[...] = q.transpose(0, 2, 1)
        return
    comps = [blk[:, 0, :, 3 + i, :] for i in range(4)]                   # (n, W, S) each
    if timed:
        f3 = f32[:, :, None]
        comps = slerp_components(comps, [blk[:, 1, :, 3 + i, :] for i in range(4)], f3)
    for i, comp in enumerate(tree_orientations(c.grid, comps, u.astype(np.float32))):
        out_q[..., i] = comp


def _gather(c: _Compiled, cell: NDArray[np.intp], rows: NDArray[np.intp],
            timed: bool) -> NDArray[np.float32]:
    """Corner samples (n, R, W, 7, S) at rows j (and j + 1 when ``timed``), aligned."""
    n = rows.shape[0]
    r = rows[:, None] + _PAIR if timed else rows[:, None]
    s = c.nodes.shape[1]
    if c.table is not None:
        return c.table.take(r, axis=0).reshape(n, r.shape[1], c.window, 7, s)
    # Fallback: gather every corner from the node table and align on the fly.
    j = r - (cell * c.rows_per_cell)[:, None]
    node_rows = c.cell_window[cell][:, None, :] * c.rows_per_cell + j[:, :, None]
    blk = _align_block(c.nodes.take(node_rows, axis=0), base_corner(c.grid))  # (n, R, W, S, 7)
    return np.ascontiguousarray(blk.transpose(0, 1, 2, 4, 3))


# Samplers of the most recently used motion tuples, least recently used first. Each holds
# block tables of up to ``_MAX_TABLE_BYTES`` per motion type, so the cache stays small.
_SAMPLER_CACHE_SIZE = 4
_SAMPLERS: OrderedDict[tuple[int, ...], FrameSampler] = OrderedDict()


def synthesize_frame(motions: Sequence[MotionType], motion: ArrayLike, params: ArrayLike,
                     time: ArrayLike, mode: FrameMode = "fast") -> Pose:
    """Functional form of ``FrameSampler(motions)(motion, params, time, mode)``.

    The sampler of a tuple of motion types is built on first use and kept in a small LRU
    cache of the 4 most recently used tuples (keyed by the objects' identities, which the
    entry keeps alive; memory is bounded by 4 samplers, each up to 256 MiB of block table
    per motion type). For more databases, or to control memory, build ``FrameSampler``
    objects and keep them. Arguments and result as in ``FrameSampler.__call__``.
    """
    key = tuple(id(m) for m in motions)
    sampler = _SAMPLERS.get(key)
    if sampler is None or any(a is not b for a, b in zip(sampler.motions, motions)):
        sampler = FrameSampler(motions)
        _SAMPLERS[key] = sampler
        while len(_SAMPLERS) > _SAMPLER_CACHE_SIZE:
            _SAMPLERS.popitem(last=False)
    _SAMPLERS.move_to_end(key)
    return sampler(motion, params, time, mode)


def place(pose: Pose, x: ArrayLike, z: ArrayLike, heading: ArrayLike) -> Pose:
    """Put model-space poses into the world: rotate about +Y by ``heading``, then move.

    pose: positions (N, S, 3) metres, orientations (N, S, 4); x, z: (N,) metres, the
    ground-plane translation; heading: (N,) radians, a right-handed rotation about +Y
    (heading pi/2 turns +Z into +X). Returns a new Pose in world space, in the
    pose's dtype.
    """
    pos, ori = pose.positions, pose.orientations
    n = pos.shape[0] if pos.ndim == 3 else -1
    arrs = [np.asarray(a, dtype=np.float64) for a in (x, z, heading)]
    for name, a in zip(("x", "z", "heading"), arrs):
        if pos.ndim != 3 or a.shape != (n,):
            raise ValueError(f"Expected `{name}` to have shape ({pos.shape[0]},) for a pose "
                             f"of shape (N, S, 3), got {a.shape} and {pos.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"Expected `{name}` to be finite")
    xs, zs, h = arrs
    dtype = pos.dtype
    c = np.cos(h).astype(dtype)[:, None]
    s = np.sin(h).astype(dtype)[:, None]
    px, py, pz = pos[..., 0], pos[..., 1], pos[..., 2]
    out_p = np.stack((c * px + s * pz + xs.astype(dtype)[:, None], py,
                      -s * px + c * pz + zs.astype(dtype)[:, None]), axis=-1)
    half = 0.5 * h
    qh = np.zeros((n, 1, 4), dtype=ori.dtype)
    qh[:, 0, 1] = np.sin(half)
    qh[:, 0, 3] = np.cos(half)
    return Pose(out_p, multiply(qh, ori))
