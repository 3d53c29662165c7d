"""Scattered examples -> a regular grid of examples, as in the paper.

Captured examples do not lie on the grid. Two ways bring them onto it, both by running
interpolation synthesis itself (lerp positions, slerp orientations, lerp scalars):

* :func:`resample_lines` for *structured* capture: the examples come in nested groups
  (volume -> planes -> lines -> samples along a line), each only approximately on its
  line or plane. Samples along each line are interpolated to every grid node of the line's
  axis, then lines within a plane to the nodes of the plane's second axis, and so on, one
  dimension at a time. The other (measured) coordinates ride along and are interpolated
  with the same coefficients, so each step brackets on the coordinates actually reached.
* :func:`resample_search` for unstructured capture: for every node the nearest example in
  each orthant around it (scaled distance, periodic axes wrapped) is found by exhaustive
  search, and the 2^p picks are reduced by successive 1-D interpolations, axis 0 first.

Both refuse to invent data: a node that no data surrounds raises :class:`ResampleError`
naming the node. The one exception is *clamping within a tolerance*: on an axis whose
``edge`` policy is not ``"error"``, a node at most ``tolerance`` grid cells outside the data
takes the nearest data along that axis (``edge="clamp"``; ``edge="extrapolate"`` continues
the edge interval linearly instead, :func:`resample_lines` only). Periodic axes wrap.

Values are hybrid poses with any inner shape, positions ``(M, ..., S, 3)`` and orientations
``(M, ..., S, 4)`` (``...`` is e.g. time, T), plus named per-example scalars or vectors
``(M, ...)`` (durations, displacements). The result's orientations are hemisphere-aligned
across the grid (every node in the hemisphere of node 0, per segment and sample) so that
later blends need no sign flips, and a :class:`Residual` says how well the runtime's
synthesis from the result (cubic on cubic axes) reproduces the examples at their own
parameters.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from synthesis import quaternion as quat
from synthesis.blend import blend_exact, window_indices
from synthesis.grid import Grid

from .errors import MotionDbError

__all__ = ["ResampleError", "ResampleResult", "Residual", "resample_lines", "resample_search"]

Arr = NDArray[np.floating]

# Node-by-example distance matrices are built in chunks of about this many entries.
_CHUNK = 1 << 21


class ResampleError(MotionDbError):
    """A grid node that no example data surrounds (the builder refuses to invent it)."""


@dataclass(frozen=True)
class Residual:
    """How well the resampled grid reproduces the examples.

    The runtime's synthesis (:func:`synthesis.blend.blend_exact`: lerp/slerp along linear
    axes, Catmull-Rom along cubic ones such as a periodic angle, indices wrapped on periodic
    axes) of the result grid at each example's own parameters, compared with the example. Examples outside the grid's range
    on a linear axis are left out (the grid says nothing there): ``outside`` counts them.
    position_mean, position_max: metres, over examples, inner samples and segments.
    orientation_max: radians, the largest rotation angle between synthesis and example.
    per_example: (M,) metres, the largest position error of each example (NaN if outside).
    outside: number of examples left out.
    """

    position_mean: float
    position_max: float
    orientation_max: float
    per_example: Arr
    outside: int


@dataclass(frozen=True, eq=False)
class ResampleResult:
    """Examples resampled onto ``grid`` (G = grid.shape), read-only arrays.

    positions: (*G, ..., S, 3) metres, model space.
    orientations: (*G, ..., S, 4) unit quaternions (x, y, z, w), hemisphere-aligned to node 0.
    scalars: name -> (*G, ...) the per-example scalars/vectors, interpolated.
    residual: see :class:`Residual`.
    """

    grid: Grid
    positions: NDArray[np.floating]
    orientations: NDArray[np.floating]
    scalars: dict[str, NDArray[np.floating]]
    residual: Residual


# --------------------------------------------------------------------------- validation


@dataclass(frozen=True)
class _Values:
    """Validated examples, flattened: inner shape collapsed into R, scalars into C."""

    params: Arr          # (M, p)
    pos: Arr             # (M, R, 3)
    ori: Arr             # (M, R, 4)
    lin: Arr             # (M, C)
    inner: tuple[int, ...]                      # (..., S)
    scalar_shapes: tuple[tuple[str, tuple[int, ...]], ...]
    dtype: np.dtype[np.floating]


def _check_values(params: ArrayLike, positions: ArrayLike, orientations: ArrayLike,
                  grid: Grid, scalars: Mapping[str, ArrayLike] | None) -> _Values:
    if not isinstance(grid, Grid):
        raise TypeError(f"Expected `grid` to be a Grid, got {type(grid).__name__}")
    prm = grid.check_params(params)
    if prm.ndim != 2 or prm.shape[0] < 1:
        raise ValueError(f"Expected `params` to have shape (M, {grid.ndim}), got {prm.shape}")
    m = prm.shape[0]
    p = np.asarray(positions)
    if p.dtype.kind not in "fiu" or p.ndim < 3 or p.shape[0] != m or p.shape[-1] != 3:
        raise ValueError(f"Expected `positions` to have shape ({m}, ..., S, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("Expected `positions` to be finite")
    q = quat.as_quat(orientations, "orientations")
    if q.shape != p.shape[:-1] + (4,):
        raise ValueError(
            f"Expected `orientations` to have shape {p.shape[:-1] + (4,)}, got {q.shape}")
    cols: list[Arr] = []
    shapes: list[tuple[str, tuple[int, ...]]] = []
    for name, value in (scalars or {}).items():
        a = np.asarray(value, dtype=np.float64)
        if a.ndim < 1 or a.shape[0] != m or not np.all(np.isfinite(a)):
            raise ValueError(
                f"Expected scalar `{name}` to be finite with shape ({m}, ...), got {a.shape}")
        shapes.append((str(name), a.shape[1:]))
        cols.append(a.reshape(m, -1))
    lin = np.concatenate(cols, axis=1) if cols else np.zeros((m, 0))
    dtype = np.dtype(np.result_type(p.dtype, np.float32))
    return _Values(prm, p.reshape(m, -1, 3).astype(np.float64),
                   quat.normalize(q.reshape(m, -1, 4).astype(np.float64)), lin,
                   tuple(p.shape[1:-1]), tuple(shapes), dtype)


def _check_tolerance(tolerance: float) -> float:
    tol = float(tolerance)
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(
            f"Expected `tolerance` to be a finite number of cells >= 0, got {tolerance}")
    return tol


# --------------------------------------------------------------------------- kernels


def _mix(a: Arr, b: Arr, u: Arr) -> Arr:
    """``(1 - u) a + u b``, exact at both ends; u (...) broadcast over a trailing axis."""
    w = u[..., None]
    return (1.0 - w) * a + w * b


def _wrap(d: Arr, period: float | Arr) -> Arr:
    """Differences wrapped into [-period / 2, period / 2)."""
    return np.mod(d + 0.5 * period, period) - 0.5 * period


def _mix_coords(grid: Grid, a: Arr, b: Arr, u: Arr) -> Arr:
    """Interpolate parameter coordinates (..., p); periodic ones along the short way round."""
    out = _mix(a, b, u)
    for k, axis in enumerate(grid.axes):
        if axis.periodic:
            period = axis.hi - axis.lo
            c = a[..., k] + u * _wrap(b[..., k] - a[..., k], period)
            out[..., k] = axis.lo + np.mod(c - axis.lo, period)
    return out


def _describe(grid: Grid, node: dict[int, int]) -> str:
    parts = [f"{grid.axes[k].name}[{i}]={grid.axes[k].values[i]:.6g}"
             for k, i in sorted(node.items())]
    return "(" + ", ".join(parts) + ")"


def _interp_axis(grid: Grid, k: int, coords: Arr, pos: Arr, ori: Arr, lin: Arr,
                 tolerance: float, inner: Sequence[int], where: str
                 ) -> tuple[Arr, Arr, Arr, Arr]:
    """One step of the line/plane/volume resampling, along grid axis ``k``.

    coords (N, J, p), pos (N, J, R, 3), ori (N, J, R, 4), lin (N, J, C): N members (samples
    of a line, lines of a plane, ...), each already resolved at J nodes of the inner axes
    ``inner`` (C order). Returns the same quantities at (J, n) with n = axis k's node count.
    """
    axis = grid.axes[k]
    t = axis.values
    n_mem, nj = coords.shape[:2]
    c = coords[..., k]
    if axis.periodic:
        if n_mem < 2:
            raise ResampleError(f"{where}: a periodic axis {axis.name!r} needs at least 2 "
                                f"examples to interpolate around, got {n_mem}")
        period = axis.hi - axis.lo
        c = axis.lo + np.mod(c - axis.lo, period)
        perm = np.argsort(c, axis=0, kind="stable")
        cs = np.take_along_axis(c, perm, axis=0)
        # One copy of each end beyond the period brackets every node, wrapping round.
        ext = np.concatenate((cs[-1:] - period, cs, cs[:1] + period))
        lo_e = np.sum(ext[:, :, None] <= t, axis=0) - 1                      # (J, n) in [0, N]
        jj = np.arange(nj)[:, None]
        c_lo, c_hi = ext[lo_e, jj], ext[lo_e + 1, jj]
        lo_s, hi_s = (lo_e - 1) % n_mem, lo_e % n_mem
        span = c_hi - c_lo
        u = np.where(span > 0, (t - c_lo) / np.where(span > 0, span, 1.0), 0.0)
    else:
        perm = np.argsort(c, axis=0, kind="stable")
        cs = np.take_along_axis(c, perm, axis=0)
        jj = np.arange(nj)[:, None]
        cnt = np.sum(cs[:, :, None] <= t, axis=0)
        lo_s = np.clip(cnt - 1, 0, max(n_mem - 2, 0))
        hi_s = np.minimum(lo_s + 1, n_mem - 1)
        c_lo, c_hi = cs[lo_s, jj], cs[hi_s, jj]
        span = c_hi - c_lo
        u = np.where(span > 0, (t - c_lo) / np.where(span > 0, span, 1.0), 0.0)
        gap = np.maximum(np.maximum(cs[0][:, None] - t, t - cs[-1][:, None]), 0.0)
        outside = gap > 0
        allowed = (gap <= tolerance * axis.spacing) & (axis.edge != "error")
        refused = outside & ~allowed
        if np.any(refused):
            j, i = (int(x[0]) for x in np.nonzero(refused))
            at = np.unravel_index(j, [grid.shape[a] for a in inner])
            node = dict(zip(inner, (int(x) for x in at), strict=True))
            node[k] = i
            raise ResampleError(
                f"No example data surrounds grid node {_describe(grid, node)} in {where}: "
                f"the data along {axis.name!r} covers [{cs[0, j]:.6g}, {cs[-1, j]:.6g}], "
                f"{gap[j, i] / axis.spacing:.3g} cells away (tolerance {tolerance:g} cells, "
                f"edge={axis.edge!r})")
        if axis.edge == "clamp":
            u = np.clip(u, 0.0, 1.0)
        # edge == "extrapolate": u beyond [0, 1] continues the edge interval linearly.
    i_lo, i_hi = perm[lo_s, jj], perm[hi_s, jj]                               # members, (J, n)
    out_c = _mix_coords(grid, coords[i_lo, jj], coords[i_hi, jj], u)
    out_c[..., k] = t
    return (out_c, _mix(pos[i_lo, jj], pos[i_hi, jj], u[..., None]),
            quat.slerp(ori[i_lo, jj], ori[i_hi, jj], u[..., None]),
            _mix(lin[i_lo, jj], lin[i_hi, jj], u))


def _synthesize(grid: Grid, pos: Arr, ori: Arr, params: Arr) -> tuple[Arr, Arr]:
    """Synthesize from a grid, ``pos (*G, R, 3)``, ``ori (*G, R, 4)``, at ``params (M, p)``.

    The runtime's own evaluation (:func:`synthesis.blend.blend_exact`): the paper's tree of
    lerps/slerps on linear axes and the Catmull-Rom step on cubic ones (a periodic angle),
    over the window clients read, so the residual describes what they synthesize.
    Returns float64 ``(M, R, 3)`` and ``(M, R, 4)``.
    """
    r = pos.shape[-2]
    gp, gq = pos.reshape(-1, r, 3), ori.reshape(-1, r, 4)
    idx, u = window_indices(grid, params)                                     # (M, W), (M, p)
    m, w = idx.shape
    step = max(1, _CHUNK // max(1, w * r * 7))
    out_p, out_q = np.empty((m, r, 3)), np.empty((m, r, 4))
    for s in range(0, m, step):
        out_p[s:s + step], out_q[s:s + step] = blend_exact(
            grid, gp[idx[s:s + step]], gq[idx[s:s + step]], u[s:s + step])
    return out_p, out_q


def _residual(grid: Grid, pos: Arr, ori: Arr, v: _Values) -> Residual:
    inside = np.ones(v.params.shape[0], dtype=bool)
    for k, axis in enumerate(grid.axes):
        if not axis.periodic:
            eps = 1e-9 * axis.spacing
            inside &= (v.params[:, k] >= axis.lo - eps) & (v.params[:, k] <= axis.hi + eps)
    per = np.full(v.params.shape[0], np.nan)
    if not np.any(inside):
        return Residual(float("nan"), float("nan"), float("nan"), per, int(inside.size))
    # On the boundary within eps: clamp, so an axis with edge="error" does not refuse it.
    lo = np.array([-np.inf if a.periodic else a.lo for a in grid.axes])
    hi = np.array([np.inf if a.periodic else a.hi for a in grid.axes])
    sp, sq = _synthesize(grid, pos, ori, np.clip(v.params[inside], lo, hi))
    err = np.linalg.norm(sp - v.pos[inside], axis=-1)                          # (M_in, R)
    dots = np.clip(np.abs(np.sum(sq * v.ori[inside], axis=-1)), 0.0, 1.0)
    per[inside] = err.max(axis=1)
    return Residual(float(err.mean()), float(err.max()),
                    float(2.0 * np.arccos(dots).max()), per, int(np.count_nonzero(~inside)))


def _finish(grid: Grid, v: _Values, pos: Arr, ori: Arr, lin: Arr) -> ResampleResult:
    """pos (*G, R, 3), ori (*G, R, 4), lin (*G, C) in grid axis order -> the result."""
    g = grid.shape
    ref = ori[(0,) * grid.ndim]
    ori = quat.align_hemisphere(ori, ref)
    residual = _residual(grid, pos, ori, v)
    scalars: dict[str, NDArray[np.floating]] = {}
    col = 0
    for name, shape in v.scalar_shapes:
        size = int(np.prod(shape, dtype=np.intp))
        a = np.ascontiguousarray(lin[..., col:col + size].reshape(g + shape))
        a.setflags(write=False)
        scalars[name] = a
        col += size
    out_p = np.ascontiguousarray(pos.reshape(g + v.inner + (3,)), dtype=v.dtype)
    out_q = np.ascontiguousarray(ori.reshape(g + v.inner + (4,)), dtype=v.dtype)
    out_p.setflags(write=False)
    out_q.setflags(write=False)
    return ResampleResult(grid, out_p, out_q, scalars, residual)


# --------------------------------------------------------------------------- lines


def _axis_index(grid: Grid, a: int | str) -> int:
    if isinstance(a, str):
        if a not in grid.names:
            raise ValueError(f"Unknown axis {a!r}; the grid has {grid.names}")
        return grid.names.index(a)
    if isinstance(a, bool) or int(a) != a or not 0 <= int(a) < grid.ndim:
        raise ValueError(f"Expected an axis index in 0..{grid.ndim - 1} or a name, got {a!r}")
    return int(a)


def resample_lines(params: ArrayLike, positions: ArrayLike, orientations: ArrayLike,
                   grid: Grid, groups: ArrayLike | None = None,
                   order: Sequence[int | str] | None = None,
                   scalars: Mapping[str, ArrayLike] | None = None,
                   tolerance: float = 0.5) -> ResampleResult:
    """Resample structured scattered examples one dimension at a time (lines, planes, ...).

    params: (M, p) measured parameters of each example, in the axes' units.
    positions: (M, ..., S, 3) metres, model space; orientations: (M, ..., S, 4) (x, y, z, w).
    grid: the target grid (p axes).
    groups: (M, p - 1) integer labels: column 0 names the line an example belongs to,
        column 1 the plane that line lies in, and so on; labels need only be unique within
        their parent group. May be None when p == 1 (one line).
    order: the axes (indices or names) varying at each level: ``order[0]`` along the lines,
        ``order[1]`` across the lines of a plane, ... Default: axis order.
    scalars: name -> (M, ...) per-example values (durations, displacements), lerped.
    tolerance: grid cells; a node at most this far outside a line's (plane's, ...) data is
        clamped or extrapolated by its axis's ``edge`` policy, farther raises ResampleError.
    Returns a :class:`ResampleResult` on ``grid``, in the positions' float dtype (>= float32).
    Each step brackets the node between the two neighbouring members along the level's
    axis (wrapping on a periodic axis) and interpolates all values and the members' other
    measured coordinates with that coefficient.
    """
    v = _check_values(params, positions, orientations, grid, scalars)
    tol = _check_tolerance(tolerance)
    p, m = grid.ndim, v.params.shape[0]
    levels = tuple(range(p)) if order is None else tuple(_axis_index(grid, a) for a in order)
    if sorted(levels) != list(range(p)):
        raise ValueError(f"Expected `order` to name every axis once, got {order}")
    if groups is None:
        if p != 1:
            raise ValueError(f"Expected `groups` of shape ({m}, {p - 1}) for a {p}-D grid")
        labels = np.zeros((m, 0), dtype=np.intp)
    else:
        labels = np.asarray(groups)
        if labels.shape != (m, p - 1) or labels.dtype.kind not in "iu":
            raise ValueError(f"Expected `groups` to be integers of shape ({m}, {p - 1}), "
                             f"got {labels.shape} {labels.dtype}")

    def resolve(members: NDArray[np.intp], level: int, where: str
                ) -> tuple[Arr, Arr, Arr, Arr]:
        # Returns the group's values at the nodes of axes levels[0..level]: (J, ...).
        if level == 0:
            parts = (v.params[members][:, None], v.pos[members][:, None],
                     v.ori[members][:, None], v.lin[members][:, None])
        else:
            subs = [resolve(members[labels[members, level - 1] == lab], level - 1,
                            f"{where} / group {int(lab)}")
                    for lab in np.unique(labels[members, level - 1])]
            parts = tuple(np.stack(x) for x in zip(*subs))  # type: ignore[assignment]
        out = _interp_axis(grid, levels[level], *parts, tol, levels[:level], where)
        flat = tuple(x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:]) for x in out)
        return flat  # type: ignore[return-value]

    _, pos, ori, lin = resolve(np.arange(m), p - 1, "the examples")
    # The nodes come out in level order (levels[0] slowest); bring them to axis order.
    shape_lv = tuple(grid.shape[a] for a in levels)
    back = tuple(int(i) for i in np.argsort(levels))

    def to_grid(x: Arr) -> Arr:
        y = x.reshape(shape_lv + x.shape[1:])
        return np.transpose(y, back + tuple(range(p, y.ndim)))

    return _finish(grid, v, to_grid(pos), to_grid(ori), to_grid(lin))


# --------------------------------------------------------------------------- search


def resample_search(params: ArrayLike, positions: ArrayLike, orientations: ArrayLike,
                    grid: Grid, scalars: Mapping[str, ArrayLike] | None = None,
                    scale: ArrayLike | None = None, tolerance: float = 0.5) -> ResampleResult:
    """Resample unstructured examples by exhaustive search for surrounding examples.

    params: (M, p) parameters of each example; positions (M, ..., S, 3) metres, model space;
    orientations (M, ..., S, 4) (x, y, z, w); scalars: name -> (M, ...) lerped alongside.
    scale: (p,) units per axis for the distance (default: the grid spacing, so distances
        are in cells); periodic axes measure the short way round.
    tolerance: grid cells. For every node the nearest example in each of the 2^p orthants
        around it is picked (an example on the node belongs to every orthant). An empty
        orthant is filled, on axes whose ``edge`` is not ``"error"``, by the nearest example
        at most ``tolerance`` cells on the wrong side (the node is clamped onto that data);
        otherwise ResampleError names the node index and parameter values.
    The picks are reduced by successive 1-D interpolations (axis 0 first), each bracketing
    the node between two partial results and carrying their other coordinates along, so
    data on the grid is returned exactly and affine fields are reproduced exactly.
    Returns a :class:`ResampleResult` on ``grid``.
    """
    v = _check_values(params, positions, orientations, grid, scalars)
    tol = _check_tolerance(tolerance)
    p, m = grid.ndim, v.params.shape[0]
    spacing = np.array([a.spacing for a in grid.axes])
    sc = spacing if scale is None else np.asarray(scale, dtype=np.float64)
    if sc.shape != (p,) or not np.all(np.isfinite(sc) & (sc > 0)):
        raise ValueError(f"Expected `scale` to be positive with shape ({p},), got {sc.shape}")
    periodic = np.array([a.periodic for a in grid.axes])
    periods = np.array([a.hi - a.lo for a in grid.axes])
    slack = np.where(periodic | np.array([a.edge == "error" for a in grid.axes]), 0.0,
                     tol * spacing)
    nodes = grid.nodes().reshape(-1, p)
    bits = ((np.arange(2 ** p)[:, None] >> np.arange(p - 1, -1, -1)) & 1).astype(bool)
    r, c = v.pos.shape[1], v.lin.shape[1]
    out_p = np.empty((nodes.shape[0], r, 3))
    out_q = np.empty((nodes.shape[0], r, 4))
    out_l = np.empty((nodes.shape[0], c))
    step = max(1, _CHUNK // max(1, m * p * 2 + (2 ** p) * (r * 7 + c + p)))
    for s in range(0, nodes.shape[0], step):
        nd = nodes[s:s + step]
        d = v.params[None] - nd[:, None]                                      # (Nc, M, p)
        d = np.where(periodic, _wrap(d, periods), d)
        dist = np.sum((d / sc) ** 2, axis=-1)
        picks = np.empty((nd.shape[0], 2 ** p), dtype=np.intp)
        for o in range(2 ** p):
            side = np.where(bits[o], d, -d)                                    # >= 0 inside
            inside = np.all(side >= 0.0, axis=-1)                              # (Nc, M)
            found = np.any(inside, axis=1)
            if not np.all(found):
                # Only nodes with an empty orthant fall back to clamping within the slack.
                relaxed = np.all(side >= -slack, axis=-1)
                inside = inside | (~found[:, None] & relaxed)
                found = np.any(inside, axis=1)
            if not np.all(found):
                i = int(np.flatnonzero(~found)[0])
                flat = s + i
                idx = tuple(int(x) for x in np.unravel_index(flat, grid.shape))
                orth = "".join("+" if b else "-" for b in bits[o])
                raise ResampleError(
                    f"No example surrounds grid node {idx} "
                    f"{_describe(grid, dict(enumerate(idx)))}: orthant ({orth}) of "
                    f"{grid.names} is empty within {tol:g} cells")
            picks[:, o] = np.argmin(np.where(inside, dist, np.inf), axis=1)
        # Successive 1-D interpolation: offsets to the node, values, one axis at a time.
        cd: Arr = np.take_along_axis(d, picks[..., None], axis=1)             # (Nc, 2^p, p)
        shp = (nd.shape[0],) + (2,) * p
        cd = cd.reshape(shp + (p,))
        cp = v.pos[picks].reshape(shp + (r, 3))
        cq = v.ori[picks].reshape(shp + (r, 4))
        cl = v.lin[picks].reshape(shp + (c,))
        for k in range(p):
            lo, hi = cd[:, 0, ..., k], cd[:, 1, ..., k]
            span = hi - lo
            u = np.clip(np.where(span > 0, -lo / np.where(span > 0, span, 1.0), 0.0), 0.0, 1.0)
            cd = _mix(cd[:, 0], cd[:, 1], u)
            cp = _mix(cp[:, 0], cp[:, 1], u[..., None])
            cq = quat.slerp(cq[:, 0], cq[:, 1], u[..., None])
            cl = _mix(cl[:, 0], cl[:, 1], u)
        out_p[s:s + step], out_q[s:s + step], out_l[s:s + step] = cp, cq, cl
    g = grid.shape
    return _finish(grid, v, out_p.reshape(g + (r, 3)), out_q.reshape(g + (r, 4)),
                   out_l.reshape(g + (c,)))
