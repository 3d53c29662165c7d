"""Tests for synthesis.constraints: limb-length enforcement."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from synthesis import quaternion as quat
from synthesis.constraints import enforce_limb_lengths, limb_length_error, limb_lengths
from synthesis.pose import Pose
from synthesis.skeleton import Skeleton

# A small figure with branches and a zero-length joint (hip_joint sits on the pelvis).
NAMES = ["pelvis", "spine", "neck", "shoulder", "elbow", "wrist", "hand",
         "hip_joint", "knee", "ankle"]
PARENTS = [-1, 0, 1, 2, 3, 4, 5, 0, 7, 8]
OFFSETS = [[0.0, 1.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.25, 0.0], [0.18, 0.0, 0.0],
           [0.3, 0.0, 0.0], [0.27, 0.0, 0.0], [0.08, 0.0, 0.0], [0.0, 0.0, 0.0],
           [0.0, -0.42, 0.0], [0.0, -0.4, 0.0]]
SKEL = Skeleton(NAMES, PARENTS, OFFSETS)


def forward(orientations: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Positions (..., S, 3) of a rigid pose: origin = parent origin + parent-rotated offset."""
    pos = np.zeros(orientations.shape[:-1] + (3,))
    pos[..., 0, :] = root
    for i in range(1, SKEL.size):
        p = SKEL.parents[i]
        pos[..., i, :] = pos[..., p, :] + quat.rotate(orientations[..., p, :], SKEL.offsets[i])
    return pos


def rigid_pose(shape: tuple[int, ...], seed: int) -> Pose:
    rng = np.random.default_rng(seed)
    q = quat.normalize(rng.normal(size=shape + (SKEL.size, 4)))
    return Pose(forward(q, rng.normal(size=shape + (3,))), q)


def perturbed(shape: tuple[int, ...], seed: int, scale: float = 0.05) -> Pose:
    pose = rigid_pose(shape, seed)
    noise = np.random.default_rng(seed + 1).normal(scale=scale, size=pose.positions.shape)
    return Pose(pose.positions + noise, pose.orientations)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), scale=st.floats(0.0, 0.2),
       batch=st.sampled_from([(), (4,), (2, 3)]))
def test_lengths_exact_after_enforcement(seed: int, scale: float,
                                         batch: tuple[int, ...]) -> None:
    pose = perturbed(batch, seed, scale)
    out = enforce_limb_lengths(SKEL, pose)
    assert out.positions.shape == pose.positions.shape
    assert np.all(limb_length_error(SKEL, out) < 1e-6)
    np.testing.assert_array_equal(out.orientations, pose.orientations)
    np.testing.assert_array_equal(out.positions[..., 0, :], pose.positions[..., 0, :])
    # Each limb keeps its interpolated direction (the origin moved along the line).
    par = np.maximum(SKEL.parents, 0)
    v_in = pose.positions - pose.positions[..., par, :]
    v_out = out.positions - out.positions[..., par, :]
    for i in SKEL.limbs:
        cross = np.cross(v_in[..., i, :], v_out[..., i, :])
        assert np.all(np.linalg.norm(cross, axis=-1) < 1e-9)
        assert np.all(np.sum(v_in[..., i, :] * v_out[..., i, :], axis=-1) > 0)


def test_float32_lengths_exact_to_1e_6() -> None:
    pose = perturbed((50,), 3).astype(np.float32)
    out = enforce_limb_lengths(SKEL, pose)
    assert out.positions.dtype == np.float32
    assert np.max(limb_length_error(SKEL, out)) < 1e-6


def test_identity_on_correct_poses() -> None:
    pose = rigid_pose((6,), 11)
    out = enforce_limb_lengths(SKEL, pose)
    np.testing.assert_allclose(out.positions, pose.positions, atol=1e-12)
    assert out.positions is not pose.positions


def test_subtree_moves_with_its_limb() -> None:
    # Stretch only the upper arm: move the elbow and everything below it by the same vector
    # along the upper arm. Enforcement must bring the whole arm back to the rigid pose.
    pose = rigid_pose((), 5)
    elbow, shoulder = SKEL.index("elbow"), SKEL.index("shoulder")
    sub = [elbow, elbow + 1, elbow + 2]
    stretch = 0.4 * (pose.positions[elbow] - pose.positions[shoulder])
    pos = pose.positions.copy()
    pos[sub] += stretch
    out = enforce_limb_lengths(SKEL, Pose(pos, pose.orientations))
    np.testing.assert_allclose(out.positions, pose.positions, atol=1e-12)


def test_does_not_mutate_input() -> None:
    pose = perturbed((3,), 9)
    before = pose.positions.copy()
    enforce_limb_lengths(SKEL, pose)
    np.testing.assert_array_equal(pose.positions, before)


def test_collapsed_limb_takes_rest_direction() -> None:
    pose = rigid_pose((), 7)
    wrist, elbow = SKEL.index("wrist"), SKEL.index("elbow")
    pos = pose.positions.copy()
    pos[wrist:wrist + 2] = pos[elbow]  # forearm and hand collapsed onto the elbow
    out = enforce_limb_lengths(SKEL, Pose(pos, pose.orientations))
    assert np.all(np.isfinite(out.positions))
    assert np.all(limb_length_error(SKEL, out) < 1e-9)
    expected = pos[elbow] + quat.rotate(pose.orientations[elbow], SKEL.offsets[wrist])
    np.testing.assert_allclose(out.positions[wrist], expected, atol=1e-12)


def test_only_selected_limbs_are_corrected() -> None:
    pose = perturbed((), 13)
    knee = SKEL.index("knee")
    out = enforce_limb_lengths(SKEL, pose, segments=[knee])
    err = limb_length_error(SKEL, out)
    assert err[knee] < 1e-9
    assert err[SKEL.index("elbow")] > 1e-4  # not selected, still as interpolated
    np.testing.assert_array_equal(out.positions[:knee], pose.positions[:knee])


def test_limb_lengths_of_rigid_pose_match_skeleton() -> None:
    np.testing.assert_allclose(limb_lengths(SKEL, rigid_pose((2,), 1)),
                               np.broadcast_to(SKEL.lengths, (2, SKEL.size)), atol=1e-12)


def test_bad_input_errors() -> None:
    pose = rigid_pose((), 1)
    with pytest.raises(ValueError, match=r"\(\.\.\., 10, 3\)"):
        enforce_limb_lengths(SKEL, Pose(pose.positions[:4], pose.orientations[:4]))
    with pytest.raises(TypeError, match="Skeleton"):
        enforce_limb_lengths("skeleton", pose)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Pose"):
        enforce_limb_lengths(SKEL, pose.positions)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="segments"):
        enforce_limb_lengths(SKEL, pose, segments=[12])
