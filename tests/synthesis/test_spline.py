"""Catmull-Rom cubics: basis, exact ends, tangents, the spherical construction."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from synthesis.quaternion import from_axis_angle, normalize
from synthesis.spline import catmull_rom, catmull_rom_quat, catmull_rom_weights

unit = st.floats(0.0, 1.0, allow_nan=False)


@given(unit)
def test_weights_sum_to_one(u: float) -> None:
    w = catmull_rom_weights(np.array(u))
    assert abs(w.sum() - 1.0) < 1e-12


def test_weights_exact_at_ends() -> None:
    w = catmull_rom_weights(np.array([0.0, 1.0], dtype=np.float32))
    assert w.dtype == np.float32
    np.testing.assert_array_equal(w, [[0, 1, 0, 0], [0, 0, 1, 0]])


@given(st.integers(0, 2**31 - 1), unit)
@settings(max_examples=50)
def test_vector_matches_hermite_with_catmull_rom_tangents(seed: int, u: float) -> None:
    rng = np.random.default_rng(seed)
    pm1, p0, p1, p2 = rng.normal(size=(4, 5, 3))
    m0, m1 = (p1 - pm1) / 2, (p2 - p0) / 2
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    want = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
    got = catmull_rom(pm1, p0, p1, p2, np.full(5, u))
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_vector_exact_ends_and_reproduces_lines() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(4, 7, 3)).astype(np.float32)
    got = catmull_rom(pts[0], pts[1], pts[2], pts[3], np.zeros(7, np.float32))
    np.testing.assert_array_equal(got, pts[1])
    np.testing.assert_array_equal(catmull_rom(pts[0], pts[1], pts[2], pts[3], np.ones(7, np.float32)), pts[2])
    assert got.dtype == np.float32
    a, b = rng.normal(size=(2, 3))
    line = np.stack([a + k * b for k in (-1, 0, 1, 2)])
    u = np.linspace(0, 1, 11)
    lp = line[:, None, :]
    got = catmull_rom(lp[0], lp[1], lp[2], lp[3], u)
    np.testing.assert_allclose(got, a + u[:, None] * b, atol=1e-12)


def _about_axis(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    return from_axis_angle(np.broadcast_to(axis, angles.shape + (3,)), angles)


@given(st.integers(0, 2**31 - 1), unit)
@settings(max_examples=50)
def test_quat_on_one_axis_is_the_cubic_of_the_angle(seed: int, u: float) -> None:
    # Slerp along one great circle is a lerp of the angle, so the pyramid must give the
    # rotation by the scalar Catmull-Rom of the angles.
    rng = np.random.default_rng(seed)
    axis = normalize(rng.normal(size=3))
    angles = np.cumsum(rng.uniform(0.1, 0.8, size=4)) - 1.0
    q = _about_axis(axis, angles)
    got = catmull_rom_quat(q[0], q[1], q[2], q[3], np.array(u))
    ap = angles[:, None]
    want_angle = catmull_rom(ap[0], ap[1], ap[2], ap[3], np.array(u))[0]
    want = _about_axis(axis, np.array(want_angle))
    assert abs(abs(np.dot(got, want)) - 1.0) < 1e-10


@given(st.integers(0, 2**31 - 1), unit, st.lists(st.booleans(), min_size=4, max_size=4))
@settings(max_examples=50)
def test_quat_unit_and_sign_invariant(seed: int, u: float, flips: list[bool]) -> None:
    rng = np.random.default_rng(seed)
    q = normalize(np.array([0, 0, 0, 1.0]) + 0.5 * rng.normal(size=(4, 4)))
    got = catmull_rom_quat(q[0], q[1], q[2], q[3], np.array(u))
    signs = np.where(flips, -1.0, 1.0)[:, None]
    qf = q * signs
    flipped = catmull_rom_quat(qf[0], qf[1], qf[2], qf[3], np.array(u))
    assert abs(np.linalg.norm(got) - 1.0) < 1e-12
    assert abs(abs(np.dot(got, flipped)) - 1.0) < 1e-12


def test_quat_exact_at_ends_float32() -> None:
    rng = np.random.default_rng(3)
    q = normalize(rng.normal(size=(4, 6, 4))).astype(np.float32)
    u = np.array([0, 1, 0, 1, 0, 1], dtype=np.float32)
    got = catmull_rom_quat(q[0], q[1], q[2], q[3], u)
    assert got.dtype == np.float32
    want = np.where(u[:, None] == 0, q[1], q[2])
    np.testing.assert_allclose(np.abs(np.sum(got * want, axis=-1)), 1.0, atol=1e-6)
    np.testing.assert_array_equal(got[0::2], q[1][0::2])


def test_quat_is_c1_across_windows_and_a_lerp_chain_is_not() -> None:
    rng = np.random.default_rng(5)
    q = normalize(np.array([0, 0, 0, 1.0]) + 0.4 * rng.normal(size=(5, 4)))
    h = 1e-4

    def velocity_jump(f: object) -> float:
        left = f(q[0], q[1], q[2], q[3], np.array([1 - h, 1.0]))      # type: ignore[operator]
        right = f(q[1], q[2], q[3], q[4], np.array([0.0, h]))         # type: ignore[operator]
        v_left = (left[1] - left[0]) / h
        v_right = (right[1] - right[0]) / h
        return float(np.linalg.norm(v_left - v_right) / np.linalg.norm(v_right))

    def lerp_chain(a: object, b: np.ndarray, c: np.ndarray, d: object, u: np.ndarray) -> np.ndarray:
        return normalize(b + u[:, None] * (c - b))

    assert velocity_jump(catmull_rom_quat) < 1e-2
    assert velocity_jump(lerp_chain) > 0.2
