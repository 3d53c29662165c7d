"""synthesis.kinematics: Euler angles vs scipy, forward vs a naive 4x4 reference, inverse."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from synthesis import quaternion as Q
from synthesis.kinematics import (
    EULER_ORDERS,
    euler_to_quat,
    forward,
    inverse,
    local_offsets,
    quat_to_euler,
)
from synthesis.pose import Pose
from synthesis.skeleton import Skeleton

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation


def same_rotation(a: NDArray[np.floating], b: NDArray[np.floating], tol: float) -> bool:
    dots = np.abs(np.sum(np.asarray(a, np.float64) * np.asarray(b, np.float64), axis=-1))
    return bool(np.all(np.abs(dots - 1.0) < tol))


def rotation_angle(a: NDArray[np.floating], b: NDArray[np.floating]) -> NDArray[np.float64]:
    """Angle (radians) between the rotations a and b, accurate for tiny angles too."""
    d = np.linalg.norm(a - b, axis=-1)
    s = np.linalg.norm(a + b, axis=-1)
    return 4.0 * np.arctan2(np.minimum(d, s), np.maximum(d, s))


def wrapped(a: NDArray[np.floating]) -> NDArray[np.float64]:
    """Angles folded into (-pi, pi], to compare values that may differ by 2 pi."""
    return np.angle(np.exp(1j * np.asarray(a, np.float64)))


def random_skeleton(s: int = 31, seed: int = 0) -> Skeleton:
    """A random depth-first tree with chains and branches, offsets up to ~0.5 m."""
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(max(0, i - 4), i)) for i in range(1, s)]
    offsets = rng.normal(scale=0.2, size=(s, 3))
    offsets[3] = 0.0  # a zero-length joint, as in CMU hips
    return Skeleton([f"seg{i}" for i in range(s)], parents, offsets)


def naive_forward(skel: Skeleton, local: NDArray[np.float64], root: NDArray[np.float64],
                  offsets: NDArray[np.float64] | None = None
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Independent reference: one 4x4 matrix per joint, scipy for the rotations.

    local (S, 4), root (3,) -> positions (S, 3), rotation matrices (S, 3, 3).
    """
    off = skel.offsets if offsets is None else offsets
    world = np.zeros((skel.size, 4, 4))
    for i in range(skel.size):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(local[i]).as_matrix()
        if skel.parents[i] < 0:
            m[:3, 3] = root
            world[i] = m
        else:
            t = np.eye(4)
            t[:3, 3] = off[i]
            world[i] = world[skel.parents[i]] @ t @ m
    return world[:, :3, 3], world[:, :3, :3]


def random_local(shape: tuple[int, ...], seed: int) -> NDArray[np.float64]:
    n = int(np.prod(shape))
    return Rotation.random(n, random_state=seed).as_quat().reshape(shape + (4,))


# --------------------------------------------------------------------------- Euler


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_to_quat_matches_scipy_intrinsic(order: str) -> None:
    angles = np.random.default_rng(1).uniform(-np.pi, np.pi, (500, 3))
    q = euler_to_quat(angles, order)
    assert q.shape == (500, 4) and q.dtype == np.float64
    assert same_rotation(q, Rotation.from_euler(order, angles).as_quat(), 1e-14)
    # Lower-case letters name the same BVH (intrinsic) order here.
    np.testing.assert_array_equal(euler_to_quat(angles, order.lower()), q)


def test_euler_composes_in_listed_order() -> None:
    # "ZYX" with only the Y and X channels set: R = Ry(b) @ Rx(c), X applied first.
    b, c = 0.3, -1.1
    q = euler_to_quat([0.0, b, c], "ZYX")
    expected = Rotation.from_rotvec([0, b, 0]).as_matrix() @ Rotation.from_rotvec(
        [c, 0, 0]).as_matrix()
    np.testing.assert_allclose(Q.as_matrix(q), expected, atol=1e-15)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_quat_to_euler_round_trip_and_scipy(order: str) -> None:
    q = Rotation.random(1000, random_state=2).as_quat()
    e = quat_to_euler(q, order)
    assert e.shape == (1000, 3)
    assert np.all(np.abs(e[:, [0, 2]]) <= np.pi) and np.all(np.abs(e[:, 1]) <= np.pi / 2)
    assert same_rotation(euler_to_quat(e, order), q, 1e-14)
    np.testing.assert_allclose(wrapped(e - Rotation.from_quat(q).as_euler(order)), 0,
                               atol=1e-10)
    # Angles in the canonical ranges come back unchanged.
    angles = np.random.default_rng(3).uniform(-np.pi, np.pi, (1000, 3))
    angles[:, 1] /= 2.0001
    np.testing.assert_allclose(quat_to_euler(euler_to_quat(angles, order), order), angles,
                               atol=1e-9)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_quat_to_euler_gimbal_lock(order: str) -> None:
    rng = np.random.default_rng(4)
    angles = rng.uniform(-np.pi, np.pi, (400, 3))
    angles[:, 1] = np.pi / 2 * rng.choice([-1.0, 1.0], 400)
    angles[100:200, 1] -= np.sign(angles[100:200, 1]) * 1e-9   # near lock
    angles[200:300, 1] -= np.sign(angles[200:300, 1]) * 1e-5
    q = euler_to_quat(angles, order)
    e = quat_to_euler(q, order)
    assert np.all(np.isfinite(e))
    # Angles may differ from the input, but the rotation they compose is the same.
    assert np.max(rotation_angle(euler_to_quat(e, order), q)) < 1e-11
    np.testing.assert_allclose(np.abs(e[:100, 1]), np.pi / 2, atol=1e-7)
    # Exact lock: the third angle is set to 0, the first carries the rotation.
    np.testing.assert_array_equal(e[:100, 2], 0.0)


def test_euler_float32_and_batch_shapes() -> None:
    angles = np.random.default_rng(5).uniform(-3, 3, (4, 6, 3)).astype(np.float32)
    q = euler_to_quat(angles, "ZXY")
    assert q.shape == (4, 6, 4) and q.dtype == np.float32
    e = quat_to_euler(q, "ZXY")
    assert e.shape == (4, 6, 3) and e.dtype == np.float32
    assert same_rotation(euler_to_quat(e, "ZXY"), q, 1e-6)
    assert euler_to_quat(np.zeros(3), "XYZ").shape == (4,)


def test_euler_bad_input() -> None:
    with pytest.raises(ValueError, match=r"Expected `angles` to have shape \(\.\.\., 3\)"):
        euler_to_quat(np.zeros((2, 4)), "XYZ")
    with pytest.raises(ValueError, match="`order`"):
        euler_to_quat(np.zeros(3), "XYX")
    with pytest.raises(ValueError, match="`order`"):
        quat_to_euler([0, 0, 0, 1.0], "XY")
    with pytest.raises(ValueError, match=r"Expected `q` to have shape \(\.\.\., 4\), got \(3,\)"):
        quat_to_euler(np.zeros(3), "XYZ")
    with pytest.raises(ValueError, match="finite"):
        euler_to_quat([0.0, np.inf, 0.0], "XYZ")


# --------------------------------------------------------------------------- forward


def test_forward_matches_naive_matrix_reference() -> None:
    skel = random_skeleton()
    local = random_local((8, skel.size), seed=6)
    root = np.random.default_rng(7).normal(size=(8, 3))
    pose = forward(skel, local, root)
    assert pose.positions.shape == (8, skel.size, 3)
    assert pose.orientations.shape == (8, skel.size, 4)
    for b in range(8):
        pos, mats = naive_forward(skel, local[b], root[b])
        np.testing.assert_allclose(pose.positions[b], pos, atol=1e-12)
        np.testing.assert_allclose(Q.as_matrix(pose.orientations[b]), mats, atol=1e-12)


def test_forward_with_per_frame_offsets_and_broadcasting() -> None:
    skel = random_skeleton(seed=8)
    rng = np.random.default_rng(9)
    local = random_local((3, 1, skel.size), seed=10)            # (3, 1, S, 4)
    offsets = rng.normal(scale=0.3, size=(1, 5, skel.size, 3))  # (1, 5, S, 3)
    root = rng.normal(size=(3))                                 # one root for all
    pose = forward(skel, local, root, offsets=offsets)
    assert pose.shape == (3, 5)
    for a, b in [(0, 0), (2, 4), (1, 2)]:
        pos, mats = naive_forward(skel, local[a, 0], root, offsets[0, b])
        np.testing.assert_allclose(pose.positions[a, b], pos, atol=1e-12)
        np.testing.assert_allclose(Q.as_matrix(pose.orientations[a, b]), mats, atol=1e-12)


def test_forward_identity_rotations_give_rest_pose() -> None:
    skel = random_skeleton(seed=11)
    pose = forward(skel, Q.identity((skel.size,)), np.zeros(3))
    # With no rotation, each origin is the sum of the offsets along its chain.
    for i in range(1, skel.size):
        expected = skel.offsets[list(skel.chain(i))[1:]].sum(axis=0)
        np.testing.assert_allclose(pose.positions[i], expected, atol=1e-14)


def test_forward_float32_preserved_and_inputs_untouched() -> None:
    skel = random_skeleton(seed=12)
    local = random_local((4, skel.size), seed=13).astype(np.float32)
    root = np.ones((4, 3), np.float32)
    local0, root0 = local.copy(), root.copy()
    pose = forward(skel, local, root)
    assert pose.positions.dtype == np.float32 and pose.orientations.dtype == np.float32
    np.testing.assert_array_equal(local, local0)
    np.testing.assert_array_equal(root, root0)
    ref = forward(skel, local.astype(np.float64), root.astype(np.float64))
    np.testing.assert_allclose(pose.positions, ref.positions, atol=1e-5)
    # Un-normalised input rotations are normalised at the edge.
    scaled = forward(skel, 2.0 * local.astype(np.float64), root)
    np.testing.assert_allclose(scaled.orientations, ref.orientations, atol=1e-14)


def test_forward_bad_shapes_name_the_argument() -> None:
    skel = random_skeleton(seed=14)
    s = skel.size
    with pytest.raises(ValueError, match=rf"`local_rotations` to have shape \(\.\.\., {s}, 4\)"):
        forward(skel, np.zeros((s - 1, 4)) + [0, 0, 0, 1], np.zeros(3))
    with pytest.raises(ValueError, match="`local_rotations`"):
        forward(skel, np.zeros((s, 3)), np.zeros(3))
    with pytest.raises(ValueError, match=r"`root_position` to have shape \(\.\.\., 3\)"):
        forward(skel, Q.identity((s,)), np.zeros(2))
    with pytest.raises(ValueError, match=rf"`offsets` to have shape \(\.\.\., {s}, 3\)"):
        forward(skel, Q.identity((s,)), np.zeros(3), offsets=np.zeros((s, 2)))
    with pytest.raises(ValueError, match="`local_rotations`.*non-zero"):
        forward(skel, np.zeros((s, 4)), np.zeros(3))
    with pytest.raises(ValueError, match="broadcast"):
        forward(skel, Q.identity((2, s)), np.zeros((3, 3)))


# --------------------------------------------------------------------------- inverse


def test_inverse_of_forward_is_identity() -> None:
    skel = random_skeleton(seed=15)
    local = random_local((6, skel.size), seed=16)
    root = np.random.default_rng(17).normal(size=(6, 3))
    local_back, root_back = inverse(skel, forward(skel, local, root))
    assert local_back.shape == local.shape and root_back.shape == root.shape
    assert same_rotation(local_back, local, 1e-13)
    np.testing.assert_allclose(root_back, root, atol=0)


def test_forward_of_inverse_reproduces_the_pose() -> None:
    skel = random_skeleton(seed=18)
    pose = forward(skel, random_local((5, skel.size), seed=19),
                   np.random.default_rng(20).normal(size=(5, 3)))
    # Flip some signs: inverse/forward must keep each orientation's own sign.
    signs = np.random.default_rng(21).choice([-1.0, 1.0], size=(5, skel.size, 1))
    pose = Pose(pose.positions, pose.orientations * signs)
    again = forward(skel, *inverse(skel, pose))
    np.testing.assert_allclose(again.orientations, pose.orientations, atol=1e-14)
    np.testing.assert_allclose(again.positions, pose.positions, atol=1e-13)


def test_local_offsets_export_a_pose_with_changed_limb_lengths() -> None:
    skel = random_skeleton(seed=22)
    rng = np.random.default_rng(23)
    pose = forward(skel, random_local((4, skel.size), seed=24), rng.normal(size=(4, 3)))
    # Interpolation moved the origins: limb lengths no longer match the skeleton.
    moved = Pose(pose.positions + rng.normal(scale=0.05, size=pose.positions.shape),
                 pose.orientations)
    local, root = inverse(skel, moved)
    assert not forward(skel, local, root).allclose(moved, atol=1e-3)
    offsets = local_offsets(skel, moved)
    assert offsets.shape == (4, skel.size, 3)
    np.testing.assert_allclose(offsets[:, 0], moved.positions[:, 0])
    again = forward(skel, local, root, offsets=offsets)
    np.testing.assert_allclose(again.positions, moved.positions, atol=1e-13)
    np.testing.assert_allclose(again.orientations, moved.orientations, atol=1e-14)
    # On a pose that does match the skeleton the local offsets are the skeleton's.
    np.testing.assert_allclose(local_offsets(skel, pose)[:, 1:],
                               np.broadcast_to(skel.offsets[1:], (4, skel.size - 1, 3)),
                               atol=1e-13)


def test_inverse_float32_and_errors() -> None:
    skel = random_skeleton(seed=25)
    pose = forward(skel, random_local((3, skel.size), seed=26).astype(np.float32),
                   np.zeros(3, np.float32))
    local, root = inverse(skel, pose)
    assert local.dtype == np.float32 and root.dtype == np.float32
    assert local_offsets(skel, pose).dtype == np.float32
    small = Skeleton(["a", "b"], [-1, 0], [[0, 0, 0], [0, 1, 0]])
    with pytest.raises(ValueError, match=r"`pose.positions` to have shape \(\.\.\., 2, 3\)"):
        inverse(small, pose)
    with pytest.raises(ValueError, match="`pose.positions`"):
        local_offsets(small, pose)
    with pytest.raises(TypeError, match="Pose"):
        inverse(skel, pose.positions)  # type: ignore[arg-type]


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 12), st.integers(0, 2**32 - 1))
def test_property_inverse_forward_on_random_trees(s: int, seed: int) -> None:
    skel = random_skeleton(s + 4, seed=seed % 1000)
    local = random_local((2, skel.size), seed=seed)
    root = np.random.default_rng(seed).normal(size=3)
    pose = forward(skel, local, root)
    back, root_back = inverse(skel, pose)
    assert same_rotation(back, local, 1e-12)
    np.testing.assert_allclose(forward(skel, back, root_back).positions, pose.positions,
                               atol=1e-12)
