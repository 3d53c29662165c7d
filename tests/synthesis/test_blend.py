"""The interpolation tree and the fast weighted blend over grid windows."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp  # type: ignore[import-untyped]

from synthesis.bench import random_motion
from synthesis.blend import (
    blend_exact,
    blend_exact_orientations,
    blend_fast,
    corner_weights,
    reduction_order,
    synthesize_pose,
    window_indices,
)
from synthesis.grid import Axis, Grid
from synthesis.motion import MotionType
from synthesis.pose import Pose
from synthesis.quaternion import slerp
from synthesis.spline import catmull_rom_quat

TAU = 2 * np.pi


def _grid(p: int) -> Grid:
    counts = [3, 4, 2, 3][:p]
    return Grid(tuple(Axis(f"a{k}", -1.0 + k, 2.0 + k, c) for k, c in enumerate(counts)))


CYLINDER = Grid((Axis("x", 0.0, 1.0, 2), Axis("r", 0.2, 0.6, 2),
                 Axis("angle", 0.0, TAU, 6, periodic=True)))
CUBIC_LINEAR = Grid((Axis("a", 0.0, 1.0, 4, interpolation="cubic"), Axis("b", 0.0, 2.0, 3)))
# p = 5 with a periodic axis (window 2^4 * 4 = 64) and p = 6 all linear (window 64).
P5 = Grid((Axis("a", 0.0, 1.0, 2), Axis("b", -1.0, 1.0, 3),
           Axis("angle", 0.0, TAU, 4, periodic=True), Axis("c", 0.0, 2.0, 2),
           Axis("d", 1.0, 2.0, 3)))
P6 = Grid(tuple(Axis(f"a{k}", -1.0 + k, 1.0 + k, c) for k, c in enumerate([2, 3, 2, 2, 3, 2])))
GRIDS = [_grid(1), _grid(2), _grid(3), _grid(4), CYLINDER, CUBIC_LINEAR, P5, P6]


def _nodes(m: MotionType) -> tuple[np.ndarray, Pose]:
    nodes = m.grid.nodes().reshape(-1, m.params)
    s = m.segments
    return nodes, Pose(m.positions.reshape(-1, s, 3), m.orientations.reshape(-1, s, 4))


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: "x".join(map(str, g.shape)))
@pytest.mark.parametrize("mode", ["exact", "fast"])
def test_exact_at_every_node(grid: Grid, mode: str) -> None:
    m = random_motion(grid, segments=5, seed=grid.ndim)
    nodes, want = _nodes(m)
    got = synthesize_pose(m, nodes, mode)  # type: ignore[arg-type]
    assert got.positions.dtype == np.float32 and got.orientations.dtype == np.float32
    assert got.positions.shape == (nodes.shape[0], 5, 3)
    assert got.allclose(want, atol=1e-6)


def test_window_wraps_on_periodic_and_clamps_cubic_linear() -> None:
    idx, _ = window_indices(Grid((CYLINDER.axes[2],)), np.array([[0.1], [TAU - 0.1]]))
    np.testing.assert_array_equal(idx, [[5, 0, 1, 2], [4, 5, 0, 1]])
    idx, _ = window_indices(Grid((CUBIC_LINEAR.axes[0],)), np.array([[0.1], [0.9]]))
    np.testing.assert_array_equal(idx, [[0, 0, 1, 2], [1, 2, 3, 3]])
    assert CYLINDER.shape == (2, 2, 6)
    assert reduction_order(Grid((CYLINDER.axes[2], CYLINDER.axes[0]))) == (1, 0)


@given(st.integers(0, len(GRIDS) - 1), st.integers(0, 2**31 - 1))
@settings(max_examples=30, deadline=None)
def test_corner_weights_sum_to_one(g: int, seed: int) -> None:
    grid = GRIDS[g]
    rng = np.random.default_rng(seed)
    lo = np.array([a.lo for a in grid.axes])
    hi = np.array([a.hi for a in grid.axes])
    prm = rng.uniform(lo, hi, size=(8, grid.ndim))
    _, u = window_indices(grid, prm)
    w = corner_weights(grid, u)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)


def test_exact_p1_matches_scipy_slerp() -> None:
    m = random_motion(Grid((Axis("t", 0.0, 2.0, 3),)), segments=4, seed=1)
    u = np.linspace(0.0, 1.0, 9)
    got = synthesize_pose(m, (1.0 + u)[:, None], "exact")        # cell 1 .. 2
    q = m.orientations[:, 0].astype(np.float64)                    # (3, S, 4)
    for s in range(4):
        ref = Slerp([0.0, 1.0], Rotation.from_quat(q[1:3, s]))(u).as_quat()
        np.testing.assert_allclose(np.abs(np.sum(ref * got.orientations[:, s], -1)), 1, atol=1e-6)
    p = m.positions[:, 0]
    want = p[1] + u[:, None, None] * (p[2] - p[1])
    np.testing.assert_allclose(got.positions, want, atol=1e-6)


def test_exact_p2_is_a_lerp_of_lerps() -> None:
    grid = Grid((Axis("a", 0.0, 1.0, 2), Axis("b", 0.0, 1.0, 2)))
    m = random_motion(grid, segments=6, seed=2)
    rng = np.random.default_rng(0)
    uv = rng.uniform(size=(10, 2))
    got = synthesize_pose(m, uv, "exact")
    q = m.orientations[:, :, 0].astype(np.float64)              # (2, 2, S, 4)
    p = m.positions[:, :, 0].astype(np.float64)
    a, b = uv[:, 0, None], uv[:, 1, None]
    # Axis 0 first (the tree's order for all-linear grids), then axis 1.
    q0 = slerp(q[0, 0][None], q[1, 0][None], a)
    q1 = slerp(q[0, 1][None], q[1, 1][None], a)
    want_q = slerp(q0, q1, b)
    want_p = (1 - b[..., None]) * ((1 - a[..., None]) * p[0, 0] + a[..., None] * p[1, 0]) \
        + b[..., None] * ((1 - a[..., None]) * p[0, 1] + a[..., None] * p[1, 1])
    assert got.allclose(Pose(want_p, want_q), atol=2e-6)


def _reference_tree(grid: Grid, m: MotionType, prm: np.ndarray) -> Pose:
    """Independent float64 reference of the exact tree on an all-linear grid.

    Finds each point's cell by hand (no ``Grid.locate``), then reduces the 2^p corners one
    axis at a time, axis 0 first: plain lerp for positions, scipy ``Slerp`` for
    orientations. prm: (N, p). Returns a Pose (N, S, ...) float64.
    """
    p = grid.ndim
    pos = m.positions[..., 0, :, :].astype(np.float64)              # (*G, S, 3)
    ori = m.orientations[..., 0, :, :].astype(np.float64)           # (*G, S, 4)
    out_p, out_q = [], []
    for x in prm:
        lower, u = [], []
        for a, v in zip(grid.axes, x, strict=True):
            i = min(int(np.floor((v - a.lo) / a.spacing)), a.count - 2)
            lower.append(i)
            u.append((v - (a.lo + i * a.spacing)) / a.spacing)
        cell = tuple(slice(i, i + 2) for i in lower)
        cp, cq = pos[cell], ori[cell]                                # (2,)*p + (S, C)
        for k in range(p):
            cp = (1.0 - u[k]) * cp[0] + u[k] * cp[1]
            q0 = cq[0].reshape(-1, 4)
            q1 = cq[1].reshape(-1, 4)
            q = [Slerp([0.0, 1.0], Rotation.from_quat(np.stack((a, b))))(u[k]).as_quat()
                 for a, b in zip(q0, q1, strict=True)]
            cq = np.reshape(q, cq.shape[1:])
        out_p.append(cp)
        out_q.append(cq)
    return Pose(np.array(out_p), np.array(out_q))


@pytest.mark.parametrize("counts", [(3, 2), (2, 3, 3)], ids=["p2", "p3"])
def test_exact_tree_matches_an_independent_axis_by_axis_reference(counts: tuple[int, ...]) -> None:
    grid = Grid(tuple(Axis(f"a{k}", 0.5 * k, 1.0 + k, c) for k, c in enumerate(counts)))
    m = random_motion(grid, segments=5, seed=sum(counts), spread=0.6)
    rng = np.random.default_rng(len(counts))
    lo = np.array([a.lo for a in grid.axes])
    hi = np.array([a.hi for a in grid.axes])
    prm = rng.uniform(lo, hi, size=(24, grid.ndim))
    got = synthesize_pose(m, prm, "exact")
    want = _reference_tree(grid, m, prm)
    np.testing.assert_allclose(got.positions, want.positions, atol=2e-6)
    # Rotation angle between result and reference, radians (sign-free).
    err = (Rotation.from_quat(got.orientations.reshape(-1, 4).astype(np.float64)).inv()
           * Rotation.from_quat(want.orientations.reshape(-1, 4))).magnitude()
    assert err.max() < 2e-6, err.max()
    # The order matters for orientations: reducing the last axis first is measurably different.
    swapped = Grid(grid.axes[::-1])
    mt = MotionType(name="t", kind="pose", grid=swapped,
                    positions=np.ascontiguousarray(np.moveaxis(m.positions, range(grid.ndim),
                                                               range(grid.ndim)[::-1])),
                    orientations=np.ascontiguousarray(np.moveaxis(
                        m.orientations, range(grid.ndim), range(grid.ndim)[::-1])),
                    durations=np.zeros(swapped.shape + (0,), np.float32), boundaries=(0,),
                    displacement=np.zeros(swapped.shape + (3,), np.float32))
    other = synthesize_pose(mt, prm[:, ::-1], "exact")
    np.testing.assert_allclose(other.positions, want.positions, atol=2e-6)
    diff = (Rotation.from_quat(other.orientations.reshape(-1, 4).astype(np.float64)).inv()
            * Rotation.from_quat(want.orientations.reshape(-1, 4))).magnitude()
    assert diff.max() > 1e2 * err.max(), (diff.max(), err.max())


def test_symmetric_at_cell_centres() -> None:
    # Mirroring the data along an axis and evaluating at the mirrored point (the centre
    # is its own mirror) must not change the result: slerp(a, b, 1/2) == slerp(b, a, 1/2).
    grid = Grid((Axis("a", 0.0, 1.0, 2), Axis("b", 0.0, 1.0, 2), Axis("c", 0.0, 1.0, 2)))
    m = random_motion(grid, segments=5, seed=4)
    centre = np.full((1, 3), 0.5)
    base = synthesize_pose(m, centre, "exact")
    for axis in range(3):
        flipped = MotionType(
            name="f", kind="pose", grid=grid, positions=np.flip(m.positions, axis),
            orientations=np.flip(m.orientations, axis), durations=m.durations,
            boundaries=m.boundaries, displacement=m.displacement)
        assert synthesize_pose(flipped, centre, "exact").allclose(base, atol=1e-6)
    np.testing.assert_allclose(base.positions[0], m.positions.mean(axis=(0, 1, 2))[0], atol=1e-6)


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: "x".join(map(str, g.shape)))
@pytest.mark.parametrize("mode", ["exact", "fast"])
def test_continuous_across_cell_boundaries(grid: Grid, mode: str) -> None:
    m = random_motion(grid, segments=4, seed=7)
    nodes, _ = _nodes(m)
    eps = 1e-5
    for k in range(grid.ndim):
        step = np.zeros(grid.ndim)
        step[k] = eps * grid.axes[k].spacing
        below = synthesize_pose(m, nodes - step, mode)  # type: ignore[arg-type]
        above = synthesize_pose(m, nodes + step, mode)  # type: ignore[arg-type]
        assert below.allclose(above, atol=1e-3)


def _angle_curve(grid: Grid, m: MotionType, angles: np.ndarray, mode: str) -> np.ndarray:
    prm = np.concatenate([np.full((angles.size, grid.ndim - 1), 0.3), angles[:, None]], axis=1)
    pose = synthesize_pose(m, prm, mode)  # type: ignore[arg-type]
    return np.concatenate([pose.positions.reshape(angles.size, -1),
                           pose.orientations.reshape(angles.size, -1)], axis=1)


def _velocity_jump(grid: Grid, m: MotionType, at: float, mode: str) -> float:
    """Relative jump between the one-sided velocities at ``at`` (second-order stencils)."""
    h = 1e-2 * grid.axes[-1].spacing
    x = _angle_curve(grid, m, (at + h * np.arange(-2, 3)) % TAU, mode).astype(np.float64)
    left = (3 * x[2] - 4 * x[1] + x[0]) / (2 * h)
    right = (-3 * x[2] + 4 * x[3] - x[4]) / (2 * h)
    return float(np.linalg.norm(left - right) / np.linalg.norm(left + right))


@pytest.mark.parametrize("mode", ["exact", "fast"])
def test_periodic_axis_is_c1_at_nodes_and_across_the_seam(mode: str) -> None:
    m = random_motion(CYLINDER, segments=3, seed=11, spread=0.2)
    spacing = CYLINDER.axes[2].spacing
    for at in (spacing, 2 * spacing, 0.0):           # interior nodes and the 0 / 2 pi seam
        assert _velocity_jump(CYLINDER, m, at, mode) < 2e-2
    # The same data on a linear angle axis (lerp between nodes) has kinks: the test can fail.
    linear = Grid(CYLINDER.axes[:2] + (Axis("angle", 0.0, 5 * spacing, 6),))
    ml = MotionType(name="l", kind="pose", grid=linear, positions=m.positions,
                    orientations=m.orientations, durations=m.durations,
                    boundaries=m.boundaries, displacement=m.displacement)
    assert _velocity_jump(linear, ml, 2 * spacing, mode) > 0.1


def test_tree_cubic_step_is_the_spherical_catmull_rom() -> None:
    grid = Grid((CYLINDER.axes[2],))
    m = random_motion(grid, segments=4, seed=3)
    u = np.linspace(0.0, 1.0, 7)
    got = synthesize_pose(m, (2 + u)[:, None] * grid.axes[0].spacing, "exact")
    q = m.orientations[:, 0].astype(np.float64)
    want = catmull_rom_quat(q[1][None], q[2][None], q[3][None], q[4][None], u[:, None])
    np.testing.assert_allclose(np.abs(np.sum(want * got.orientations, -1)), 1, atol=2e-6)


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: "x".join(map(str, g.shape)))
def test_fast_and_exact_agree_at_nodes_and_are_close_elsewhere(grid: Grid) -> None:
    m = random_motion(grid, segments=6, seed=5, spread=0.3)
    rng = np.random.default_rng(2)
    lo = np.array([a.lo for a in grid.axes])
    hi = np.array([a.hi for a in grid.axes])
    prm = rng.uniform(lo, hi, size=(64, grid.ndim))
    exact = synthesize_pose(m, prm, "exact")
    fast = synthesize_pose(m, prm, "fast")
    np.testing.assert_allclose(exact.positions, fast.positions, atol=1e-5)
    cos_half = np.abs(np.sum(exact.orientations * fast.orientations, -1))
    angle = 2 * np.arccos(np.minimum(cos_half, 1.0))                     # radians
    assert angle.max() < 0.1 and np.median(angle) < 0.02, (angle.max(), np.median(angle))
    np.testing.assert_allclose(np.linalg.norm(fast.orientations, axis=-1), 1.0, atol=1e-6)


def test_kernels_keep_dtype_and_do_not_mutate() -> None:
    grid = CYLINDER
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(3, 16, 5, 3)).astype(np.float32)
    ori = rng.normal(size=(3, 16, 5, 4)).astype(np.float32)
    ori /= np.linalg.norm(ori, axis=-1, keepdims=True)
    u = rng.uniform(size=(3, 3)).astype(np.float32)
    before = pos.copy(), ori.copy()
    for kernel in (blend_exact, blend_fast):
        p, q = kernel(grid, pos, ori, u)
        assert p.dtype == np.float32 and q.dtype == np.float32
        assert p.shape == (3, 5, 3) and q.shape == (3, 5, 4)
    np.testing.assert_array_equal(pos, before[0])
    np.testing.assert_array_equal(ori, before[1])
    q = blend_exact_orientations(grid, ori, u)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-6)


def test_edge_policies_and_validation() -> None:
    grid = Grid((Axis("a", 0.0, 1.0, 3, edge="error"),))
    m = random_motion(grid, segments=2)
    with pytest.raises(ValueError, match="outside"):
        synthesize_pose(m, [[1.5]])
    clamp = random_motion(Grid((Axis("a", 0.0, 1.0, 3),)), segments=2)
    assert synthesize_pose(clamp, [[5.0]]).allclose(synthesize_pose(clamp, [[1.0]]))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 1\)"):
        synthesize_pose(clamp, [[0.1, 0.2]])
    with pytest.raises(ValueError, match="finite"):
        synthesize_pose(clamp, [[np.nan]])
    with pytest.raises(ValueError, match="mode"):
        synthesize_pose(clamp, [[0.1]], "slow")  # type: ignore[arg-type]
    single = synthesize_pose(clamp, [0.25])
    assert single.positions.shape == (2, 3)
