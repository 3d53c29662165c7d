"""Tests for synthesis.timing: resampling, sampling at times, motion interpolation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp  # type: ignore[import-untyped]

from synthesis import quaternion as quat
from synthesis.pose import Pose
from synthesis.timing import (
    SegmentedMotion,
    align_segments,
    blend_motions,
    blend_segmented,
    close_loop,
    cycle_displacement,
    interpolate_motions,
    resample,
    resample_to_rate,
    sample_at,
    sample_count,
    sample_times,
)

S = 3
AXIS = np.array([0.0, 0.0, 1.0])


def random_motion(t: int, seed: int = 0, dtype: type = np.float64) -> Pose:
    rng = np.random.default_rng(seed)
    q = quat.make_continuous(quat.normalize(rng.normal(size=(t, S, 4))), axis=0)
    return Pose(rng.normal(size=(t, S, 3)).astype(dtype), q.astype(dtype))


def linear_motion(t: int, end: NDArray[np.float64], angle: float) -> Pose:
    """Positions move linearly from 0 to ``end``, orientations turn uniformly by ``angle``."""
    s = np.linspace(0.0, 1.0, t)
    pos = s[:, None, None] * np.broadcast_to(end, (S, 3))
    ori = quat.from_axis_angle(np.broadcast_to(AXIS, (t, S, 3)),
                               (angle * s)[:, None] * np.ones(S))
    return Pose(pos, ori)


def angles_about_axis(q: NDArray[np.floating]) -> NDArray[np.float64]:
    q = np.where(q[..., 3:4] < 0, -q, q)
    return np.asarray(2.0 * np.arctan2(q[..., 2], q[..., 3]), np.float64)


# ------------------------------------------------------------------ resample / sample_at


@pytest.mark.parametrize("cyclic", [False, True])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_resample_identity_is_exact(cyclic: bool, dtype: type) -> None:
    m = random_motion(9, dtype=dtype)
    out = resample(m, 9, cyclic=cyclic, displacement=[1.0, 0.0, 2.0])
    assert out.positions.dtype == dtype and out.orientations.dtype == dtype
    np.testing.assert_array_equal(out.positions, m.positions)
    np.testing.assert_array_equal(out.orientations, m.orientations)


@pytest.mark.parametrize("n", [2, 5, 17, 40])
def test_resample_open_keeps_endpoints_exactly(n: int) -> None:
    m = random_motion(11)
    out = resample(m, n)
    assert out.positions.shape == (n, S, 3)
    np.testing.assert_array_equal(out.positions[[0, -1]], m.positions[[0, -1]])
    np.testing.assert_array_equal(out.orientations[[0, -1]], m.orientations[[0, -1]])


def test_resample_does_not_mutate_input() -> None:
    m = random_motion(6)
    before = (m.positions.copy(), m.orientations.copy())
    resample(m, 13, cyclic=True, displacement=[0.5, 0, 0])
    np.testing.assert_array_equal(m.positions, before[0])
    np.testing.assert_array_equal(m.orientations, before[1])


def test_resample_cyclic_wraps_with_displacement() -> None:
    m = random_motion(6)
    d = np.array([0.7, 0.0, -0.2])
    out = resample(m, 12, cyclic=True, displacement=d)
    np.testing.assert_allclose(out.positions[::2], m.positions, atol=1e-12)
    # The last new sample lies halfway between sample T - 1 and sample 0 of the next cycle.
    np.testing.assert_allclose(out.positions[-1], 0.5 * (m.positions[-1] + m.positions[0] + d))
    ref = Slerp([0.0, 1.0], Rotation.from_quat(m.orientations[[-1, 0], 1]))([0.5])
    assert Pose(out.positions[-1:, 1:2], out.orientations[-1:, 1:2]).allclose(
        Pose(out.positions[-1:, 1:2], ref.as_quat()[:, None]), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(t=st.integers(2, 12), n=st.integers(2, 30), seed=st.integers(0, 10_000))
def test_resample_matches_independent_references(t: int, n: int, seed: int) -> None:
    m = random_motion(t, seed)
    out = resample(m, n)
    src = np.linspace(0.0, 1.0, t)
    dst = np.linspace(0.0, 1.0, n)
    for s in range(S):
        for c in range(3):
            np.testing.assert_allclose(out.positions[:, s, c],
                                       np.interp(dst, src, m.positions[:, s, c]), atol=1e-9)
        ref = Slerp(src, Rotation.from_quat(m.orientations[:, s]))(np.clip(dst, 0, 1)).as_quat()
        dots = np.abs(np.sum(ref * out.orientations[:, s], axis=-1))
        assert np.all(dots > 1 - 1e-9)
    np.testing.assert_allclose(np.linalg.norm(out.orientations, axis=-1), 1.0, atol=1e-12)


def test_sample_times_semantics() -> None:
    np.testing.assert_allclose(sample_times(5, 2.0), [0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(sample_times(4, 2.0, cyclic=True), [0.0, 0.5, 1.0, 1.5])
    assert sample_count(2.0, 30.0) == 61
    assert sample_count(2.0, 30.0, cyclic=True) == 60


@pytest.mark.parametrize("cyclic", [False, True])
def test_sample_at_sample_times_recovers_samples(cyclic: bool) -> None:
    m = random_motion(8)
    out = sample_at(m, sample_times(8, 1.6, cyclic), 1.6, cyclic=cyclic)
    assert out.allclose(m, atol=1e-9)


def test_sample_at_cyclic_travels_whole_cycles() -> None:
    m = random_motion(8)
    d = np.array([1.2, 0.0, 0.3])
    t = np.array([0.13, 0.77])
    base = sample_at(m, t, 1.0, cyclic=True, displacement=d)
    later = sample_at(m, t + 3.0, 1.0, cyclic=True, displacement=d)
    earlier = sample_at(m, t - 2.0, 1.0, cyclic=True, displacement=d)
    np.testing.assert_allclose(later.positions, base.positions + 3 * d, atol=1e-9)
    np.testing.assert_allclose(earlier.positions, base.positions - 2 * d, atol=1e-9)
    assert later.allclose(Pose(later.positions, base.orientations), atol=1e-9)


def test_sample_at_open_holds_ends_and_keeps_time_shape() -> None:
    m = random_motion(5)
    out = sample_at(m, [[-1.0, 0.0], [2.0, 9.0]], 2.0)
    assert out.positions.shape == (2, 2, S, 3)
    np.testing.assert_array_equal(out.positions[0, 0], m.positions[0])
    np.testing.assert_array_equal(out.positions[1, 1], m.positions[-1])
    assert sample_at(m, 1.0, 2.0).positions.shape == (S, 3)


# ------------------------------------------------------------------ interpolation


@pytest.mark.parametrize("cyclic", [False, True])
def test_interpolation_at_0_and_1_recovers_examples_exactly(cyclic: bool) -> None:
    a, b = random_motion(7, 1, np.float32), random_motion(12, 2, np.float32)
    for u, (ex, dur) in ((0.0, (a, 0.8)), (1.0, (b, 1.9))):
        pose, duration = interpolate_motions([(a, 0.8), (b, 1.9)], u=u, fps=50.0, cyclic=cyclic)
        assert duration == dur
        np.testing.assert_array_equal(pose.positions, ex.positions)
        np.testing.assert_array_equal(pose.orientations, ex.orientations)
        assert pose.positions is not ex.positions
    pose, duration = interpolate_motions([(a, 0.8), (b, 1.9), (a, 3.0)], [0.0, 0.0, 1.0])
    assert duration == 3.0 and pose.positions.shape == a.positions.shape


@given(u=st.floats(0.0, 1.0), d0=st.floats(0.1, 5.0), d1=st.floats(0.1, 5.0))
@settings(max_examples=30, deadline=None)
def test_durations_interpolate_linearly(u: float, d0: float, d1: float) -> None:
    a, b = random_motion(5, 3), random_motion(9, 4)
    _, duration = interpolate_motions([(a, d0), (b, d1)], u=u)
    assert duration == pytest.approx((1 - u) * d0 + u * d1, rel=1e-12)


def test_interpolated_motion_is_resampled_to_its_duration() -> None:
    a = linear_motion(6, np.array([1.0, 0.0, 0.0]), 0.6)
    b = linear_motion(15, np.array([0.0, 2.0, 0.0]), 1.8)
    u = 0.25
    pose, duration = interpolate_motions([(a, 1.0), (b, 3.0)], u=u, fps=20.0)
    assert duration == pytest.approx(1.5)
    assert pose.positions.shape[0] == sample_count(1.5, 20.0) == 31
    # Linear data resamples exactly, so the blend is the blend of the two lines.
    s = np.linspace(0.0, 1.0, 31)[:, None]
    np.testing.assert_allclose(pose.positions[:, 0], s * [0.75, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(angles_about_axis(pose.orientations[:, 0]),
                               s[:, 0] * (0.75 * 0.6 + 0.25 * 1.8), atol=1e-9)


def test_blend_motions_is_the_two_example_case() -> None:
    a, b = random_motion(4, 5), random_motion(10, 6)
    p1, d1 = blend_motions((a, 1.0), (b, 2.0), 0.4)
    p2, d2 = interpolate_motions([(a, 1.0), (b, 2.0)], [0.6, 0.4])
    assert d1 == d2 == pytest.approx(1.4)
    assert p1.positions.shape == (10, S, 3) and p1.allclose(p2, atol=1e-12)


def test_three_way_weights_of_equal_examples_give_the_example() -> None:
    a = random_motion(6, 7)
    pose, duration = interpolate_motions([(a, 1.0), (a, 1.0), (a, 1.0)], [0.2, 0.3, 0.5])
    assert duration == pytest.approx(1.0) and pose.allclose(a, atol=1e-9)


def test_cyclic_interpolation_wraps_and_blends_displacement() -> None:
    # Two walk-like cycles: the root goes straight at constant speed, travel d per cycle.
    t0, t1 = 8, 12
    d0, d1 = np.array([1.0, 0, 0]), np.array([2.0, 0, 0])

    def cycle(t: int, d: NDArray[np.float64]) -> Pose:
        phase = np.arange(t)[:, None, None] / t
        pos = phase * d + np.zeros((1, S, 3))
        return Pose(pos, quat.identity((t, S)))

    pose, duration = interpolate_motions([(cycle(t0, d0), 1.0), (cycle(t1, d1), 1.0)], u=0.5,
                                         cyclic=True, displacements=[d0, d1], fps=10.0)
    assert duration == 1.0 and pose.positions.shape[0] == 10
    np.testing.assert_allclose(pose.positions[:, 0, 0], np.arange(10) / 10 * 1.5, atol=1e-12)


def test_resample_to_rate() -> None:
    m = random_motion(5)
    assert resample_to_rate(m, 2.0, 30.0).positions.shape[0] == 61
    assert resample_to_rate(m, 2.0, 30.0, cyclic=True).positions.shape[0] == 60


# ------------------------------------------------------------------ segmented


def reach(n_out: int, n_back: int, seed: int, durations: tuple[float, float]) -> SegmentedMotion:
    m = random_motion(n_out + n_back - 1, seed)
    out, back = m[:n_out], m[n_out - 1:]
    return SegmentedMotion.from_segments([out, back], durations)


def test_segmented_structure_and_sampling() -> None:
    r = reach(5, 8, 1, (0.6, 0.9))
    assert r.count == 2 and r.samples == 12 and r.boundaries == (0, 4, 11)
    assert r.segment_samples() == (5, 8) and r.duration == pytest.approx(1.5)
    np.testing.assert_array_equal(r.segment(0).positions[-1], r.segment(1).positions[0])
    out = r.sample([0.0, 0.6, 1.5, 7.0])
    np.testing.assert_allclose(out.positions[1], r.boundary_pose(1).positions)
    np.testing.assert_allclose(out.positions[2], r.boundary_pose(2).positions)
    np.testing.assert_allclose(out.positions[3], r.boundary_pose(2).positions)
    # Within a segment the open-motion time semantics apply.
    times = 0.6 + sample_times(8, 0.9)
    assert r.sample(times).allclose(r.segment(1), atol=1e-9)
    with pytest.raises(AttributeError):
        r.durations = np.ones(2)
    with pytest.raises(ValueError):
        r.durations[0] = 1.0


def test_from_segments_requires_shared_boundaries() -> None:
    a, b = random_motion(4, 1), random_motion(4, 2)
    with pytest.raises(ValueError, match="boundary pose"):
        SegmentedMotion.from_segments([a, b], [1.0, 1.0])


def test_align_and_blend_segmented() -> None:
    a, b = reach(5, 8, 1, (0.6, 0.9)), reach(9, 4, 2, (1.0, 0.5))
    aa, bb = align_segments([a, b])
    assert aa.boundaries == bb.boundaries == (0, 8, 15)
    np.testing.assert_array_equal(aa.boundary_pose(1).positions, a.boundary_pose(1).positions)
    np.testing.assert_array_equal(bb.boundary_pose(1).positions, b.boundary_pose(1).positions)
    assert blend_segmented(a, b, 0.0) is a and blend_segmented(a, b, 1.0) is b
    mid = blend_segmented(a, b, 0.25)
    np.testing.assert_allclose(mid.durations, [0.7, 0.8])
    np.testing.assert_allclose(mid.boundary_pose(1).positions,
                               0.75 * a.boundary_pose(1).positions
                               + 0.25 * b.boundary_pose(1).positions)


# ------------------------------------------------------------------ close_loop


def test_close_loop_of_a_seamless_cycle_only_drops_the_end() -> None:
    t = 10
    d = np.array([0.5, 0.0, 0.0])
    phase = np.arange(t)[:, None, None] / (t - 1)
    rng = np.random.default_rng(3)
    pos = phase * d + rng.normal(size=(1, S, 3))
    angle = 2 * np.pi * phase[..., 0] * np.ones(S)
    ori = quat.from_axis_angle(np.broadcast_to(AXIS, (t, S, 3)), angle)
    m = Pose(pos, ori)
    np.testing.assert_allclose(cycle_displacement(m), d, atol=1e-12)
    out = close_loop(m, 3)
    assert out.allclose(m[:-1], atol=1e-9)


def test_close_loop_removes_the_seam() -> None:
    m = random_motion(12, 4)
    d = np.array([0.3, 0.0, 0.1])
    out = close_loop(m, 4, d)
    assert out.positions.shape == (11, S, 3)
    mid = 0.5 * (m.positions[0] + m.positions[-1] - d)
    np.testing.assert_allclose(out.positions[0], mid, atol=1e-12)
    mid_q = Slerp([0.0, 1.0], Rotation.from_quat(m.orientations[[0, -1], 0]))([0.5]).as_quat()
    assert abs(np.dot(out.orientations[0, 0], mid_q[0])) > 1 - 1e-12
    # The seam is now no larger than the ordinary steps next to it: the dropped end sample
    # (the bent end, i.e. the start of the next cycle) is sample 0 again, moved by d.
    wrap = np.linalg.norm(out.positions[0] + d - out.positions[-1], axis=-1)
    before = np.linalg.norm(m.positions[0] + d - m.positions[-2], axis=-1)
    inner = np.linalg.norm(np.diff(out.positions, axis=0), axis=-1).max(axis=0)
    assert np.all(wrap <= np.maximum(before, inner) + 1e-12)
    np.testing.assert_array_equal(out.positions[4:8], m.positions[4:8])  # inner samples untouched
    np.testing.assert_array_equal(out.orientations[4:8], m.orientations[4:8])
    np.testing.assert_allclose(np.linalg.norm(out.orientations, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(close_loop(m, 0, d).positions, m.positions[:-1])


# ------------------------------------------------------------------ bad input


def test_bad_input_errors() -> None:
    m = random_motion(4)
    with pytest.raises(ValueError, match="n"):
        resample(m, 0)
    with pytest.raises(TypeError, match="Pose"):
        resample(m.positions, 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"\(T, \.\.\., S, 3\)"):
        resample(Pose(np.zeros((S, 3)), quat.identity((S,))), 3)
    with pytest.raises(ValueError, match="duration"):
        sample_at(m, [0.0], 0.0)
    with pytest.raises(ValueError, match="finite"):
        sample_at(m, [np.nan], 1.0)
    with pytest.raises(ValueError, match="displacement"):
        resample(m, 3, cyclic=True, displacement=[1.0, 2.0])
    with pytest.raises(ValueError, match="sum to 1"):
        interpolate_motions([(m, 1.0), (m, 1.0)], [0.5, 0.6])
    with pytest.raises(ValueError, match="exactly 2"):
        interpolate_motions([(m, 1.0)] * 3, u=0.5)
    with pytest.raises(ValueError, match="exactly one"):
        interpolate_motions([(m, 1.0)] * 2, [0.5, 0.5], u=0.5)
    with pytest.raises(ValueError, match="shape"):
        interpolate_motions([(m, 1.0), (random_motion(4)[:, :2], 1.0)], u=0.5)
    with pytest.raises(ValueError, match="duration"):
        interpolate_motions([(m, -1.0), (m, 1.0)], u=0.5)
    with pytest.raises(ValueError, match="boundaries"):
        SegmentedMotion(m, (0, 2), [1.0])
    with pytest.raises(ValueError, match="blend_samples"):
        close_loop(m, 3)


def test_motions_with_extra_batch_axes() -> None:
    # (T, B, S, ...): time first, then e.g. avatars; every avatar resampled the same way.
    m = random_motion(6 * 4, 8)
    batched = Pose(m.positions.reshape(6, 4, S, 3), m.orientations.reshape(6, 4, S, 4))
    d = np.array([0.5, 0.0, 0.0])
    out = resample(batched, 11, cyclic=True, displacement=d)
    assert out.positions.shape == (11, 4, S, 3)
    for b in range(4):
        single = resample(batched[:, b], 11, cyclic=True, displacement=d)
        np.testing.assert_allclose(out.positions[:, b], single.positions, atol=1e-12)
        np.testing.assert_allclose(out.orientations[:, b], single.orientations, atol=1e-12)
    at = sample_at(batched, [0.25, 1.75], 1.0, cyclic=True, displacement=d)
    assert at.positions.shape == (2, 4, S, 3)
    np.testing.assert_allclose(at.positions[1] - d, sample_at(batched, 0.75, 1.0, cyclic=True,
                                                              displacement=d).positions)
