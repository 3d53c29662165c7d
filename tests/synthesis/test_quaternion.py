"""synthesis.quaternion against scipy.spatial.transform (an independent reference)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import NDArray

from synthesis import quaternion as Q

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation
Slerp = pytest.importorskip("scipy.spatial.transform").Slerp

N = 500
DTYPES = [np.float64, np.float32]
# Tolerances per dtype: float32 keeps ~7 digits.
TOL = {np.float64: 1e-12, np.float32: 2e-6}


def random_quats(n: int, seed: int, dtype: type = np.float64) -> NDArray[np.floating]:
    """n random unit quaternions with random signs (so w < 0 occurs)."""
    rng = np.random.default_rng(seed)
    q = Rotation.random(n, random_state=seed).as_quat()
    q *= rng.choice([-1.0, 1.0], size=(n, 1))
    return q.astype(dtype)


def same_rotation(a: NDArray[np.floating], b: NDArray[np.floating], tol: float) -> bool:
    """True when a and b are the same rotations (q and -q are one rotation)."""
    dots = np.abs(np.sum(np.asarray(a, np.float64) * np.asarray(b, np.float64), axis=-1))
    return bool(np.all(np.abs(dots - 1.0) < tol))


def angle_between(a: NDArray[np.floating], b: NDArray[np.floating]) -> NDArray[np.float64]:
    """Rotation angle (radians) taking a to b."""
    a64 = np.asarray(a, np.float64)
    b64 = np.asarray(b, np.float64)
    return (Rotation.from_quat(a64).inv() * Rotation.from_quat(b64)).magnitude()


# --------------------------------------------------------------------------- basic ops


@pytest.mark.parametrize("dtype", DTYPES)
def test_multiply_matches_scipy_composition(dtype: type) -> None:
    a, b = random_quats(N, 1, dtype), random_quats(N, 2, dtype)
    ours = Q.multiply(a, b)
    ref = (Rotation.from_quat(a.astype(np.float64)) * Rotation.from_quat(b.astype(np.float64)))
    assert ours.dtype == dtype
    assert same_rotation(ours, ref.as_quat(), TOL[dtype])
    # The Hamilton product of unit quaternions is the product itself, sign included.
    np.testing.assert_allclose(np.linalg.norm(ours, axis=-1), 1.0, atol=TOL[dtype] * 10)


def test_multiply_sign_is_the_hamilton_product() -> None:
    i, j, k = np.eye(4)[:3]
    np.testing.assert_array_equal(Q.multiply(i, j), k)
    np.testing.assert_array_equal(Q.multiply(j, i), -k)
    np.testing.assert_array_equal(Q.multiply(i, i), [0, 0, 0, -1])


def test_multiply_broadcasts() -> None:
    a = random_quats(5, 3).reshape(5, 1, 4)
    b = random_quats(7, 4).reshape(1, 7, 4)
    out = Q.multiply(a, b)
    assert out.shape == (5, 7, 4)
    np.testing.assert_allclose(out[2, 3], Q.multiply(a[2, 0], b[0, 3]), atol=1e-15)


@pytest.mark.parametrize("dtype", DTYPES)
def test_rotate_matches_scipy_apply(dtype: type) -> None:
    q = random_quats(N, 5, dtype)
    v = np.random.default_rng(6).normal(size=(N, 3)).astype(dtype)
    ours = Q.rotate(q, v)
    ref = Rotation.from_quat(q.astype(np.float64)).apply(v.astype(np.float64))
    assert ours.dtype == dtype
    np.testing.assert_allclose(ours, ref, atol=TOL[dtype] * 10)


def test_rotate_broadcasts_one_rotation_over_many_vectors() -> None:
    q = random_quats(1, 7)[0]
    v = np.random.default_rng(8).normal(size=(4, 6, 3))
    np.testing.assert_allclose(Q.rotate(q, v), Rotation.from_quat(q).apply(v.reshape(-1, 3))
                               .reshape(4, 6, 3), atol=1e-12)


@pytest.mark.parametrize("dtype", DTYPES)
def test_as_matrix_matches_scipy(dtype: type) -> None:
    q = random_quats(N, 9, dtype)
    m = Q.as_matrix(q)
    assert m.shape == (N, 3, 3) and m.dtype == dtype
    np.testing.assert_allclose(m, Rotation.from_quat(q.astype(np.float64)).as_matrix(),
                               atol=TOL[dtype] * 10)


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_matrix_matches_scipy_and_has_w_nonnegative(dtype: type) -> None:
    m = Rotation.random(N, random_state=10).as_matrix()
    # Include the hard cases of Shepperd's method: 180-degree turns about each axis and
    # about diagonals (trace = -1, w = 0) and the identity.
    special = Rotation.from_rotvec(np.pi * np.array(
        [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1], [1, 1, 1]]
        / np.linalg.norm([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1],
                          [1, 1, 1]], axis=1, keepdims=True))).as_matrix()
    m = np.concatenate((m, special, np.eye(3)[None])).astype(dtype)
    q = Q.from_matrix(m)
    assert q.dtype == dtype and q.shape == (len(m), 4)
    assert np.all(q[..., 3] >= 0)
    assert same_rotation(q, Rotation.from_matrix(m.astype(np.float64)).as_quat(),
                         TOL[dtype] * 10)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=TOL[dtype])


def test_matrix_round_trip() -> None:
    q = random_quats(N, 11)
    assert same_rotation(Q.from_matrix(Q.as_matrix(q)), q, 1e-14)


@pytest.mark.parametrize("dtype", DTYPES)
def test_rotvec_matches_scipy_both_ways(dtype: type) -> None:
    q = random_quats(N, 12, dtype)
    rv = Q.as_rotvec(q)
    assert rv.dtype == dtype
    np.testing.assert_allclose(rv, Rotation.from_quat(q.astype(np.float64)).as_rotvec(),
                               atol=TOL[dtype] * 10)
    assert np.all(np.linalg.norm(rv, axis=-1) <= np.pi + 1e-6)
    rv_ref = Rotation.random(N, random_state=13).as_rotvec().astype(dtype)
    assert same_rotation(Q.from_rotvec(rv_ref), Rotation.from_rotvec(
        rv_ref.astype(np.float64)).as_quat(), TOL[dtype] * 10)


def test_rotvec_tiny_angles_are_exact() -> None:
    rv = np.array([[1e-12, 0, 0], [0, -3e-9, 0], [0, 0, 0], [1e-7, 2e-7, -1e-7]])
    q = Q.from_rotvec(rv)
    np.testing.assert_allclose(q, Rotation.from_rotvec(rv).as_quat(), rtol=1e-15, atol=1e-22)
    np.testing.assert_allclose(Q.as_rotvec(q), rv, rtol=1e-12, atol=1e-22)


@pytest.mark.parametrize("dtype", DTYPES)
def test_log_exp_round_trip_including_negative_w(dtype: type) -> None:
    q = random_quats(N, 14, dtype)
    assert np.any(q[:, 3] < 0)
    back = Q.exp(Q.log(q))
    assert back.dtype == dtype
    # exp(log(q)) is q itself, not just the same rotation.
    np.testing.assert_allclose(back, q, atol=TOL[dtype] * 10)
    v = Q.log(q).astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1) * 2,
                               2 * np.arctan2(np.linalg.norm(q[:, :3], axis=-1), q[:, 3]),
                               atol=TOL[dtype] * 10)


def test_log_near_plus_and_minus_identity() -> None:
    eps = np.array([1e-9, -2e-8, 3e-12])
    plus = Q.normalize(np.array([*eps, 1.0]))
    minus = Q.normalize(np.array([*eps, -1.0]))
    np.testing.assert_allclose(Q.exp(Q.log(plus)), plus, atol=1e-15)
    np.testing.assert_allclose(Q.exp(Q.log(minus)), minus, atol=1e-15)
    # -identity exactly: the axis is undefined but exp must give -identity back.
    np.testing.assert_allclose(Q.exp(Q.log(np.array([0.0, 0, 0, -1]))), [0, 0, 0, -1],
                               atol=1e-15)
    np.testing.assert_array_equal(Q.log(np.array([0.0, 0, 0, 1])), [0, 0, 0])
    # |v|^2 underflows to subnormals here (found by hypothesis): still exp(log(q)) == q.
    tiny = np.array([[1.356e-161, 0, 0, -1.0], [5e-324, 0, 0, -1.0], [3e-170, -4e-170, 0, -1.0]])
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        np.testing.assert_allclose(Q.exp(Q.log(tiny)), tiny, atol=1e-15)
        tiny32 = np.array([[1e-25, 0, 0, -1], [0, 3e-38, 4e-38, -1]], np.float32)
        # float32 rounding of an angle near pi is ~3e-7 rad.
        np.testing.assert_allclose(Q.exp(Q.log(tiny32)), tiny32, atol=5e-7)
    # The axis survives even where |v| underflows to 0 in float32.
    np.testing.assert_allclose(Q.log(tiny32)[1], [0, 0.6 * np.pi, 0.8 * np.pi], rtol=1e-6)
    np.testing.assert_allclose(Q.log(tiny)[2], [0.6 * np.pi, -0.8 * np.pi, 0], rtol=1e-12)


def test_exp_of_rotvec_halves_is_scipy_from_rotvec() -> None:
    rv = Rotation.random(N, random_state=15).as_rotvec()
    np.testing.assert_allclose(Q.exp(rv / 2), Rotation.from_rotvec(rv).as_quat(), atol=1e-14)


def test_from_axis_angle_matches_scipy_and_broadcasts() -> None:
    rng = np.random.default_rng(16)
    axis = rng.normal(size=(N, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = rng.uniform(-4, 4, size=N)
    q = Q.from_axis_angle(axis, angle)
    assert same_rotation(q, Rotation.from_rotvec(axis * angle[:, None]).as_quat(), 1e-14)
    # Angles past pi give w < 0: the sign follows the angle, not a canonical hemisphere.
    np.testing.assert_allclose(q[:, 3], np.cos(angle / 2), atol=1e-15)
    assert Q.from_axis_angle(np.eye(3, dtype=np.float32), 0.5).dtype == np.float32
    assert Q.from_axis_angle(np.eye(3), 0.5).shape == (3, 4)
    assert Q.from_axis_angle([0.0, 1.0, 0.0], np.zeros((2, 5))).shape == (2, 5, 4)


def test_identity_normalize_conjugate() -> None:
    e = Q.identity((2, 3), np.float32)
    assert e.shape == (2, 3, 4) and e.dtype == np.float32
    np.testing.assert_array_equal(e[..., 3], 1)
    q = random_quats(N, 17)
    np.testing.assert_allclose(Q.normalize(3.0 * q), q, atol=1e-15)
    np.testing.assert_allclose(Q.multiply(q, Q.conjugate(q)), Q.identity((N,)), atol=1e-15)
    assert same_rotation(Q.conjugate(q), Rotation.from_quat(q).inv().as_quat(), 1e-14)


def test_kernels_do_not_mutate_inputs() -> None:
    q = random_quats(20, 18)
    r = random_quats(20, 19)
    q0, r0 = q.copy(), r.copy()
    for out in (Q.multiply(q, r), Q.rotate(q, r[:, :3]), Q.as_matrix(q), Q.log(q),
                Q.as_rotvec(q), Q.align_hemisphere(q, r), Q.make_continuous(q),
                Q.slerp(q, r, np.full(20, 0.3)), Q.conjugate(q), Q.normalize(q)):
        assert not np.shares_memory(out, q)
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(r, r0)


# --------------------------------------------------------------------------- signs


def test_align_hemisphere() -> None:
    q = random_quats(N, 20)
    ref = random_quats(N, 21)
    out = Q.align_hemisphere(q, ref)
    assert np.all(np.sum(out * ref, axis=-1) >= 0)
    assert same_rotation(out, q, 1e-15)
    flipped = np.sum(q * ref, axis=-1) < 0
    np.testing.assert_array_equal(out[flipped], -q[flipped])
    np.testing.assert_array_equal(out[~flipped], q[~flipped])
    # One reference broadcast over a batch.
    assert np.all(np.sum(Q.align_hemisphere(q, ref[0]) * ref[0], axis=-1) >= 0)


@pytest.mark.parametrize("axis", [0, 1, -3])
def test_make_continuous(axis: int) -> None:
    # A smooth rotation path (T, 3) sampled with random signs: T along `axis`.
    t = np.linspace(0, 6, 40)
    path = Rotation.from_rotvec(np.stack([t, 0.5 * t, np.sin(t)], -1)).as_quat()  # (40, 4)
    batch = np.stack([path, path[::-1], -path], axis=1)  # (40, 3, 4)
    signs = np.random.default_rng(22).choice([-1.0, 1.0], size=batch.shape[:-1] + (1,))
    noisy = batch * signs
    if axis == 1:
        noisy = np.swapaxes(noisy, 0, 1)
    out = Q.make_continuous(noisy, axis=axis)
    assert out.shape == noisy.shape
    assert same_rotation(out, noisy, 1e-15)
    moved = np.moveaxis(out, 1 if axis == 1 else 0, 0)
    assert np.all(np.sum(moved[1:] * moved[:-1], axis=-1) > 0)
    # The first sample keeps its sign.
    np.testing.assert_array_equal(moved[0], np.moveaxis(noisy, 1 if axis == 1 else 0, 0)[0])


def test_make_continuous_rejects_component_axis_and_keeps_dtype() -> None:
    q = random_quats(10, 23, np.float32)
    with pytest.raises(ValueError, match="axis"):
        Q.make_continuous(q, axis=-1)
    assert Q.make_continuous(q).dtype == np.float32
    assert Q.make_continuous(q[:1]).shape == (1, 4)


# --------------------------------------------------------------------------- slerp


def scipy_slerp(q0: NDArray[np.floating], q1: NDArray[np.floating],
                u: NDArray[np.floating]) -> NDArray[np.float64]:
    """Reference: scipy's Slerp, one pair at a time (a test may loop)."""
    out = [Slerp([0.0, 1.0], Rotation.from_quat(np.stack([a, b]).astype(np.float64)))(
        float(t)).as_quat() for a, b, t in zip(q0, q1, u)]
    return np.array(out)


@pytest.mark.parametrize("dtype", DTYPES)
def test_slerp_matches_scipy_on_random_pairs(dtype: type) -> None:
    q0, q1 = random_quats(300, 24, dtype), random_quats(300, 25, dtype)
    u = np.random.default_rng(26).uniform(0, 1, 300).astype(dtype)
    ours = Q.slerp(q0, q1, u)
    assert ours.dtype == dtype
    tol = {np.float64: 1e-12, np.float32: 1e-5}[dtype]
    assert np.max(angle_between(ours, scipy_slerp(q0, q1, u))) < tol
    np.testing.assert_allclose(np.linalg.norm(ours, axis=-1), 1.0, atol=TOL[dtype])


def test_slerp_antipodal_and_near_antipodal() -> None:
    q0 = random_quats(100, 27)
    u = np.random.default_rng(28).uniform(0, 1, 100)
    # q1 = -q0 is the same rotation: the result is that rotation for every u.
    out = Q.slerp(q0, -q0, u)
    assert np.all(np.isfinite(out))
    assert same_rotation(out, q0, 1e-14)
    # Rotations nearly pi apart (quaternion dot ~ 0): still the shortest path, like scipy.
    axis = np.random.default_rng(29).normal(size=(100, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    far = Q.multiply(q0, Q.from_axis_angle(axis, np.pi - 1e-7))
    out = Q.slerp(q0, far, u)
    assert np.max(angle_between(out, scipy_slerp(q0, far, u))) < 1e-9
    np.testing.assert_allclose(angle_between(q0, out), u * (np.pi - 1e-7), atol=1e-9)


def test_slerp_identical_and_nearly_identical_pairs() -> None:
    q0 = random_quats(100, 30)
    u = np.random.default_rng(31).uniform(-0.5, 1.5, 100)
    same = Q.slerp(q0, q0, u)
    np.testing.assert_allclose(same, q0, atol=1e-15)
    axis = np.random.default_rng(32).normal(size=(100, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    near = Q.multiply(q0, Q.from_axis_angle(axis, 1e-9))
    out = Q.slerp(q0, near, u)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-15)
    # The interpolant is q0 rotated by u * 1e-9 about the same axis.
    expected = Q.multiply(q0, Q.from_axis_angle(axis, u * 1e-9))
    np.testing.assert_allclose(out, expected, atol=1e-15)


@pytest.mark.parametrize("dtype", DTYPES)
def test_slerp_endpoints_exact(dtype: type) -> None:
    q0, q1 = random_quats(200, 33, dtype), random_quats(200, 34, dtype)
    np.testing.assert_array_equal(Q.slerp(q0, q1, np.zeros(200)), q0)
    aligned = Q.align_hemisphere(q1, q0)
    np.testing.assert_array_equal(Q.slerp(q0, q1, np.ones(200)), aligned)


def test_slerp_broadcasts_leading_dims() -> None:
    q0 = random_quats(5, 35).reshape(5, 1, 4)
    q1 = random_quats(7, 36).reshape(1, 7, 4)
    u = np.random.default_rng(37).uniform(0, 1, (5, 7))
    out = Q.slerp(q0, q1, u)
    assert out.shape == (5, 7, 4)
    for i, j in [(0, 0), (4, 6), (2, 3)]:
        np.testing.assert_allclose(out[i, j], Q.slerp(q0[i, 0], q1[0, j], u[i, j]), atol=1e-15)
    ref = scipy_slerp(np.broadcast_to(q0, (5, 7, 4)).reshape(-1, 4),
                      np.broadcast_to(q1, (5, 7, 4)).reshape(-1, 4), u.reshape(-1))
    assert np.max(angle_between(out.reshape(-1, 4), ref)) < 1e-12
    # A scalar u applies to the whole batch.
    assert Q.slerp(q0, q1, 0.25).shape == (5, 7, 4)


def test_slerp_angle_is_linear_in_u() -> None:
    q0, q1 = random_quats(50, 38), random_quats(50, 39)
    total = angle_between(q0, q1)
    for u in (0.1, 0.5, 0.9):
        out = Q.slerp(q0, q1, np.full(50, u))
        np.testing.assert_allclose(angle_between(q0, out), u * total, atol=1e-12)
        np.testing.assert_allclose(angle_between(out, q1), (1 - u) * total, atol=1e-12)


def test_lerp() -> None:
    a = np.zeros((4, 3))
    b = np.arange(12.0).reshape(4, 3)
    np.testing.assert_array_equal(Q.lerp(a, b, np.array([0, 0.5, 1, 2])),
                                  b * np.array([0, 0.5, 1, 2])[:, None])


# --------------------------------------------------------------------------- as_quat


def test_as_quat_validation_messages() -> None:
    with pytest.raises(ValueError, match=r"Expected `quat` to have shape \(\.\.\., 4\), got \(3,\)"):
        Q.as_quat(np.zeros(3))
    with pytest.raises(ValueError, match="`q0`.*shape"):
        Q.as_quat(np.zeros((2, 5)), "q0")
    with pytest.raises(ValueError, match="finite"):
        Q.as_quat([0.0, 0.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="non-zero"):
        Q.as_quat([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(TypeError, match="numeric"):
        Q.as_quat(np.array(["a", "b", "c", "d"]))
    assert Q.as_quat(np.zeros((2, 4), np.float32) + 0.5).dtype == np.float32
    assert Q.as_quat([0, 0, 0, 1]).dtype == np.float64


# --------------------------------------------------------------------------- properties

unit_quats = hnp.arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(
    lambda q: np.linalg.norm(q) > 1e-3).map(lambda q: q / np.linalg.norm(q))
coefficient = st.floats(0.0, 1.0)


@settings(max_examples=300, deadline=None)
@given(unit_quats, unit_quats, coefficient)
def test_property_slerp_unit_norm(a: NDArray[np.float64], b: NDArray[np.float64],
                                  u: float) -> None:
    assert abs(np.linalg.norm(Q.slerp(a, b, u)) - 1.0) < 1e-14


@settings(max_examples=300, deadline=None)
@given(unit_quats, coefficient)
def test_property_slerp_of_equal_pair_is_itself(q: NDArray[np.float64], u: float) -> None:
    np.testing.assert_allclose(Q.slerp(q, q, u), q, atol=1e-15)


@settings(max_examples=300, deadline=None)
@given(unit_quats, unit_quats, coefficient)
def test_property_slerp_symmetric(a: NDArray[np.float64], b: NDArray[np.float64],
                                  u: float) -> None:
    assert same_rotation(Q.slerp(a, b, u), Q.slerp(b, a, 1.0 - u), 1e-12)


@settings(max_examples=300, deadline=None)
@given(unit_quats, unit_quats)
def test_property_product_is_unit_and_matrix_consistent(a: NDArray[np.float64],
                                                        b: NDArray[np.float64]) -> None:
    ab = Q.multiply(a, b)
    assert abs(np.linalg.norm(ab) - 1.0) < 1e-14
    np.testing.assert_allclose(Q.as_matrix(ab), Q.as_matrix(a) @ Q.as_matrix(b), atol=1e-14)


@settings(max_examples=300, deadline=None)
@given(unit_quats)
def test_property_log_exp_and_matrix_round_trips(q: NDArray[np.float64]) -> None:
    np.testing.assert_allclose(Q.exp(Q.log(q)), q, atol=1e-14)
    assert same_rotation(Q.from_matrix(Q.as_matrix(q)), q, 1e-14)
    assert same_rotation(Q.from_rotvec(Q.as_rotvec(q)), q, 1e-14)
