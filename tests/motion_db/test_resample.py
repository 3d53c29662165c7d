"""Scattered examples -> regular grid: exactness on the grid, convergence, wrap, refusal."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.interpolate import RegularGridInterpolator  # type: ignore[import-untyped]

from motion_db.errors import MotionDbError
from motion_db.resample import ResampleError, resample_lines, resample_search
from synthesis import quaternion as Q
from synthesis.grid import Axis, Grid

F64 = NDArray[np.float64]
Floats = NDArray[np.floating]


def field(prm: F64) -> tuple[F64, Floats]:
    """A smooth known pose field over (x, y[, z]): positions (..., 2, 3), rotations (..., 2, 4)."""
    x, y = prm[..., 0], prm[..., 1]
    z = prm[..., 2] if prm.shape[-1] > 2 else 0.0 * x
    p0 = np.stack([np.sin(2 * x) + y, np.cos(y) * x + z, x * y - 0.5 * z * z], -1)
    pos = np.stack([p0, 0.5 * p0 + 1.0], -2)
    rv = np.stack([0.8 * x, 0.6 * np.sin(2 * y), 0.3 * x * y + 0.5 * z], -1)
    ori = Q.from_rotvec(np.stack([rv, -0.5 * rv], -2))
    return pos, ori


def cylinder(prm: F64) -> tuple[F64, Floats]:
    """A field over (x, r, angle) that is periodic in the angle: a point on a cylinder."""
    x, r, a = prm[..., 0], prm[..., 1], prm[..., 2]
    pos = np.stack([x, r * np.cos(a), r * np.sin(a)], -1)[..., None, :]
    ori = Q.from_axis_angle(np.array([1.0, 0.0, 0.0]), a)[..., None, :]
    return pos, ori


def rot_err(a: Floats, b: Floats) -> float:
    return float(2 * np.arccos(np.clip(np.abs(np.sum(a * b, -1)), 0, 1)).max())


GRID2 = Grid((Axis("x", 0.0, 1.0, 5), Axis("y", 0.0, 1.0, 4)))
GRID3 = Grid((Axis("x", 0.0, 1.0, 3), Axis("y", -0.5, 0.5, 4), Axis("z", 0.0, 2.0, 3)))


def jittered(grid: Grid, n: int, rng: np.random.Generator, jitter: float = 0.3,
             margin: float = 0.05) -> tuple[F64, NDArray[np.intp]]:
    """n^p examples on a lattice a bit wider than the grid, each moved by up to
    ``jitter`` lattice cells; returns params (M, p) and (M, p - 1) line/plane labels
    (lines along axis 0, labelled by their indices along the other axes)."""
    axes = [np.linspace(a.lo - margin, a.hi + margin, n) for a in grid.axes]
    cell = np.array([(a.hi - a.lo + 2 * margin) / (n - 1) for a in grid.axes])
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, grid.ndim)
    idx = np.stack(np.meshgrid(*[np.arange(n)] * grid.ndim, indexing="ij"), -1)
    idx = idx.reshape(-1, grid.ndim)
    params = mesh + rng.uniform(-jitter, jitter, mesh.shape) * cell
    return params, idx[:, 1:]


# --------------------------------------------------------------------------- on the grid


@pytest.mark.parametrize("grid", [GRID2, GRID3], ids=["2d", "3d"])
@pytest.mark.parametrize("method", ["search", "lines"])
def test_data_on_the_grid_comes_back_exactly(grid: Grid, method: str) -> None:
    rng = np.random.default_rng(1)
    nodes = grid.nodes().reshape(-1, grid.ndim)
    idx = np.stack(np.meshgrid(*[np.arange(c) for c in grid.shape], indexing="ij"), -1)
    idx = idx.reshape(-1, grid.ndim)
    perm = rng.permutation(nodes.shape[0])  # scattered order must not matter
    pos, ori = field(nodes[perm])
    # Motions: 3 time samples per example, and random quaternion signs to align.
    pos_t = np.stack([pos, pos + 0.1, pos * 2], 1)
    ori_t = np.stack([ori, ori, ori], 1) * rng.choice([-1.0, 1.0], (len(perm), 3, 2, 1))
    durations = nodes[perm, :1] * 2 + 1
    before = (pos_t.copy(), ori_t.copy())
    if method == "search":
        r = resample_search(nodes[perm], pos_t, ori_t, grid, scalars={"durations": durations})
    else:
        r = resample_lines(nodes[perm], pos_t, ori_t, grid, groups=idx[perm, 1:],
                           scalars={"durations": durations})
    gp, gq = field(grid.nodes())
    assert r.positions.shape == grid.shape + (3, 2, 3)
    np.testing.assert_array_equal(r.positions[..., 0, :, :], gp)
    np.testing.assert_array_equal(r.positions[..., 2, :, :], gp * 2)
    q1 = r.orientations[..., 1, :, :]
    sign = np.sign(np.sum(q1 * gq, -1, keepdims=True))
    np.testing.assert_allclose(q1, sign * gq, rtol=0, atol=1e-15)  # same rotation, unit norm
    np.testing.assert_array_equal(r.scalars["durations"], grid.nodes()[..., :1] * 2 + 1)
    # The runtime's lerp (a + u (b - a)) is exact only up to rounding at u = 1.
    assert r.residual.position_max <= 1e-12 and r.residual.outside == 0
    # Hemisphere-aligned across the grid, inputs untouched, outputs read-only.
    ref = r.orientations[(0,) * grid.ndim]
    assert np.all(np.sum(r.orientations * ref, -1) >= 0)
    np.testing.assert_array_equal(before[0], pos_t)
    np.testing.assert_array_equal(before[1], ori_t)
    assert not r.positions.flags.writeable and not r.scalars["durations"].flags.writeable


def test_float32_in_float32_out() -> None:
    nodes = GRID2.nodes().reshape(-1, 2)
    pos, ori = field(nodes)
    r = resample_search(nodes, pos.astype(np.float32), ori.astype(np.float32), GRID2)
    assert r.positions.dtype == np.float32 and r.orientations.dtype == np.float32
    np.testing.assert_array_equal(r.positions, field(GRID2.nodes())[0].astype(np.float32))


# --------------------------------------------------------------------------- convergence


@pytest.mark.parametrize("grid", [GRID2, GRID3], ids=["2d", "3d"])
@pytest.mark.parametrize("method", ["search", "lines"])
def test_smooth_field_recovered_better_with_density(grid: Grid, method: str) -> None:
    rng = np.random.default_rng(7)
    gp, gq = field(grid.nodes())
    errors = []
    for n in ((5, 17) if grid.ndim == 2 else (4, 11)):
        params, groups = jittered(grid, n, rng)
        pos, ori = field(params)
        if method == "search":
            r = resample_search(params, pos, ori, grid)
        else:
            r = resample_lines(params, pos, ori, grid, groups=groups)
        errors.append((np.abs(r.positions - gp).max(), rot_err(r.orientations, gq)))
    (coarse_p, coarse_q), (fine_p, fine_q) = errors
    # Measured: coarse 0.03-0.26 m, fine 0.003-0.016 m (about quadratic in the spacing).
    assert fine_p < coarse_p / 5 and fine_q < coarse_q / 5
    assert fine_p < 0.02 and fine_q < 0.01          # metres, radians


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), jitter=st.floats(0.0, 0.45))
def test_affine_field_is_reproduced_exactly(seed: int, jitter: float) -> None:
    # Successive 1-D interpolation carries the coordinates along: affine data is exact.
    rng = np.random.default_rng(seed)
    params, groups = jittered(GRID2, 6, rng, jitter, margin=0.12)  # data beyond every edge
    a = rng.normal(size=(2, 3))
    pos = (params @ a + 0.3)[:, None, :]
    ori = Q.identity((params.shape[0], 1))
    expected = (GRID2.nodes() @ a + 0.3)[..., None, :]
    for r in (resample_search(params, pos, ori, GRID2),
              resample_lines(params, pos, ori, GRID2, groups=groups)):
        np.testing.assert_allclose(r.positions, expected, atol=1e-12)


def test_residual_matches_an_independent_multilinear_evaluation() -> None:
    rng = np.random.default_rng(3)
    grid = GRID3
    params, _ = jittered(grid, 6, rng, margin=-0.15)   # all inside the grid
    pos, ori = field(params)
    r = resample_search(params, pos, ori, grid, tolerance=1.0)
    axes = [a.values for a in grid.axes]
    interp = RegularGridInterpolator(axes, r.positions.reshape(grid.shape + (-1,)))
    synth = interp(params).reshape(pos.shape)
    err = np.linalg.norm(synth - pos, axis=-1)
    assert r.residual.outside == 0
    assert r.residual.position_max == pytest.approx(err.max(), abs=1e-12)
    assert r.residual.position_mean == pytest.approx(err.mean(), abs=1e-12)
    np.testing.assert_allclose(r.residual.per_example, err.max(axis=1), atol=1e-12)
    # A coarse 3 x 4 x 3 grid of a curved field: the residual is the grid's own error.
    assert r.residual.position_max > 0.05 and r.residual.orientation_max > 0.05


def test_residual_leaves_out_examples_beyond_the_grid() -> None:
    rng = np.random.default_rng(4)
    params, _ = jittered(GRID2, 6, rng, margin=0.1, jitter=0.0)
    pos, ori = field(params)
    r = resample_search(params, pos, ori, GRID2)
    outside = np.any((params < 0) | (params > 1), axis=1)
    assert r.residual.outside == int(outside.sum()) > 0
    assert np.all(np.isnan(r.residual.per_example[outside]))
    assert np.all(np.isfinite(r.residual.per_example[~outside]))


# --------------------------------------------------------------------------- cylindrical

CYL = Grid((Axis("x", 0.0, 1.0, 3), Axis("r", 0.5, 1.0, 3),
            Axis("angle", 0.0, 2 * np.pi, 8, periodic=True, unit="rad")))


def cylinder_examples(rng: np.random.Generator, per_line: int) -> tuple[F64, NDArray[np.intp]]:
    """Lines around the circle at jittered (x, r); no sample near angle 0, so node 0 of
    the angle can only be reached by wrapping from the last sample to the first."""
    params, groups = [], []
    for i, x in enumerate(np.linspace(-0.05, 1.05, 4)):
        for j, r in enumerate(np.linspace(0.45, 1.05, 4)):
            a = np.linspace(0.15, 2 * np.pi - 0.15, per_line) + rng.uniform(-0.05, 0.05, per_line)
            xr = np.array([x, r]) + rng.uniform(-0.02, 0.02, (per_line, 2))
            params.append(np.column_stack([xr, a]))
            groups.append(np.tile([j, i], (per_line, 1)))
    return np.concatenate(params), np.concatenate(groups)


@pytest.mark.parametrize("order", [("angle", "r", "x"), ("x", "angle", "r")])
def test_cylindrical_lines_wrap_around_the_angle(order: tuple[str, ...]) -> None:
    rng = np.random.default_rng(11)
    params, groups = cylinder_examples(rng, 24)
    gp, gq = cylinder(CYL.nodes())
    if order[0] == "angle":
        r = resample_lines(params, *cylinder(params), CYL, groups=groups, order=order)
    else:
        # Lines along x at fixed (angle, r): regroup the same kind of data.
        a = np.linspace(0.15, 2 * np.pi - 0.15, 24)
        pts = np.stack(np.meshgrid(np.linspace(-0.05, 1.05, 5), a, np.linspace(0.45, 1.05, 4),
                                   indexing="ij"), -1).reshape(-1, 3)
        pts = pts + rng.uniform(-0.01, 0.01, pts.shape)
        lab = np.stack(np.meshgrid(np.arange(5), np.arange(24), np.arange(4),
                                   indexing="ij"), -1).reshape(-1, 3)
        params = pts[:, [0, 2, 1]]
        r = resample_lines(params, *cylinder(params), CYL, groups=lab[:, 1:], order=order)
    node0 = np.abs(r.positions[..., 0, :, :] - gp[..., 0, :, :]).max()
    assert node0 < 0.03 and np.abs(r.positions - gp).max() < 0.03
    assert rot_err(r.orientations, gq) < 0.02


def test_cylindrical_search_wraps_around_the_angle() -> None:
    rng = np.random.default_rng(12)
    params, _ = cylinder_examples(rng, 40)
    r = resample_search(params, *cylinder(params), CYL)
    gp, gq = cylinder(CYL.nodes())
    assert np.abs(r.positions - gp).max() < 0.03 and rot_err(r.orientations, gq) < 0.02
    # The periodic distance: the examples near 2 pi surround angle node 0 from below.
    # The residual is the runtime's Catmull-Rom along the angle, which follows the circle far
    # better than a chord between 8 nodes (that misses it by 1 - cos(pi / 8) = 0.076 m).
    assert r.residual.outside > 0 and 0.0 < r.residual.position_max < 0.03


def test_residual_on_a_periodic_axis_is_the_runtime_cubic() -> None:
    """The residual uses the Catmull-Rom the clients run on a periodic axis, not a lerp."""
    axis = Axis("angle", 0.0, 2 * np.pi, 6, periodic=True, unit="rad")
    grid = Grid((axis,))
    between = np.array([0.3, 1.5, 2.9, 4.0, 5.9])  # off the nodes, one near the wrap
    angles = np.concatenate((axis.values, between))
    pos = np.stack([np.cos(angles), np.sin(angles), 0 * angles], -1)[:, None, :]
    ori = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), angles)[:, None, :]
    r = resample_lines(angles[:, None], pos, ori, grid)
    nodes = np.stack([np.cos(axis.values), np.sin(axis.values), 0 * axis.values], -1)
    # Independent references at the off-node examples: uniform Catmull-Rom and the chord.
    s = between / axis.spacing
    i = np.floor(s).astype(int)
    u = (s - i)[:, None]
    p_m1, p0, p1, p2 = (nodes[(i + k) % axis.count] for k in (-1, 0, 1, 2))
    cubic = 0.5 * (2 * p0 + (p1 - p_m1) * u + (2 * p_m1 - 5 * p0 + 4 * p1 - p2) * u ** 2
                   + (3 * p0 - p_m1 - 3 * p1 + p2) * u ** 3)
    chord = (1 - u) * p0 + u * p1
    want = np.linalg.norm(cubic - pos[6:, 0], axis=-1)
    lerp_err = np.linalg.norm(chord - pos[6:, 0], axis=-1)
    assert lerp_err.max() > 0.05 > want.max()  # the two residuals really differ here
    np.testing.assert_allclose(r.residual.per_example[6:], want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.residual.per_example[:6], 0.0, atol=1e-12)
    assert r.residual.position_max == pytest.approx(want.max(), abs=1e-9)
    assert r.residual.orientation_max < 1e-6  # one axis, even nodes: exact in angle


# --------------------------------------------------------------------------- refusal


def test_search_refuses_a_node_without_surrounding_data() -> None:
    nodes = GRID2.nodes().reshape(-1, 2)
    keep = ~((nodes[:, 0] > 0.9) & (nodes[:, 1] > 0.9))   # a hole at the corner (1, 1)
    params = nodes[keep] + 0.01
    with pytest.raises(ResampleError, match=r"grid node \(4, 3\).*x\[4\]=1.*y\[3\]=1") as e:
        resample_search(params, *field(params), GRID2)
    assert isinstance(e.value, MotionDbError)


def test_search_clamps_within_tolerance_only_where_the_edge_allows() -> None:
    nodes = GRID2.nodes().reshape(-1, 2)
    params = 0.04 + 0.92 * nodes          # data stops 0.16 cells short of every edge
    pos, ori = field(params)
    r = resample_search(params, pos, ori, GRID2, tolerance=0.25)
    np.testing.assert_array_equal(r.positions[0, 0], pos[0])   # clamped onto the corner
    with pytest.raises(ResampleError, match=r"grid node \(0, 0\)"):
        resample_search(params, pos, ori, GRID2, tolerance=0.1)
    strict = Grid((Axis("x", 0.0, 1.0, 5, edge="error"), GRID2.axes[1]))
    with pytest.raises(ResampleError, match=r"grid node \(0, 0\)"):
        resample_search(params, pos, ori, strict, tolerance=0.25)


def test_lines_refuse_a_line_that_stops_short() -> None:
    xs = np.array([0.0, 0.3, 0.55])                 # the grid's x runs to 1 (nodes 0.75, 1)
    params = np.array([[x, y] for y in (0.0, 1.0) for x in xs])
    grid = Grid((Axis("x", 0.0, 1.0, 5), Axis("y", 0.0, 1.0, 2)))
    with pytest.raises(ResampleError, match=r"x\[3\]=0.75.*group 0"):
        resample_lines(params, *field(params), grid, groups=(params[:, 1:] > 0.5).astype(int))


def test_lines_extrapolate_or_clamp_within_tolerance() -> None:
    x = np.array([[0.1], [0.4], [0.9]])              # 0.4 cells short of node 0 and 0.4 of 4
    slope, offset = np.array([1.0, 2.0, 3.0]), np.array([0.7, -0.2, 0.4])
    pos = (x * slope + offset)[:, None]
    ori = Q.identity((3, 1))
    extra = Grid((Axis("x", 0.0, 1.0, 5, edge="extrapolate"),))
    r = resample_lines(x, pos, ori, extra)
    np.testing.assert_allclose(r.positions[:, 0], extra.nodes() * slope + offset, atol=1e-12)
    clamp = Grid((Axis("x", 0.0, 1.0, 5),))
    r = resample_lines(x, pos, ori, clamp)
    np.testing.assert_array_equal(r.positions[0, 0], pos[0, 0])
    np.testing.assert_array_equal(r.positions[4, 0], pos[2, 0])
    with pytest.raises(ResampleError, match=r"x\[0\]=0\).*0.4 cells away"):
        resample_lines(x, pos, ori, clamp, tolerance=0.3)
    strict = Grid((Axis("x", 0.0, 1.0, 5, edge="error"),))
    with pytest.raises(ResampleError, match=r"edge='error'"):
        resample_lines(x, pos, ori, strict)


# --------------------------------------------------------------------------- validation


def test_public_edge_validates_shapes() -> None:
    nodes = GRID2.nodes().reshape(-1, 2)
    pos, ori = field(nodes)
    with pytest.raises(ValueError, match=r"Expected `params` to have shape \(\.\.\., 2\)"):
        resample_search(nodes[:, :1], pos, ori, GRID2)
    with pytest.raises(ValueError, match=r"Expected `orientations` to have shape"):
        resample_search(nodes, pos, ori[..., :1, :], GRID2)
    with pytest.raises(ValueError, match=r"Expected `groups`"):
        resample_lines(nodes, pos, ori, GRID2)
    with pytest.raises(ValueError, match=r"Expected scalar `d`"):
        resample_search(nodes, pos, ori, GRID2, scalars={"d": np.ones(3)})
    with pytest.raises(ValueError, match=r"`order`"):
        resample_lines(nodes, pos, ori, GRID2, groups=np.zeros((20, 1), int), order=("x", "x"))
