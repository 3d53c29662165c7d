"""Uniform Catmull-Rom cubics over a 4-sample window, for vectors and for quaternions.

The window is ``[p_{-1}, p0, p1, p2]`` at knots ``-1, 0, 1, 2``; the curve runs from ``p0``
(``u = 0``) to ``p1`` (``u = 1``) with tangent ``(p1 - p_{-1}) / 2`` at ``p0`` and
``(p2 - p0) / 2`` at ``p1``, so consecutive windows join with C1 continuity. This is the
cubic the paper uses along a periodic parameter (the angle of its cylindrical example).

Vectors use the cubic basis weights directly. Quaternions use the Barry-Goldman pyramid
with slerps in place of lerps (the spherical analogue of the same recursion, which on
vectors reproduces the uniform Catmull-Rom exactly); the window is first aligned to the
hemisphere of ``p0`` and the result is exact at both ends.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .quaternion import slerp

__all__ = ["catmull_rom", "catmull_rom_quat", "catmull_rom_weights"]

Array = NDArray[np.floating]


def catmull_rom_weights(u: Array) -> Array:
    """Basis weights ``(..., 4)`` of ``[p_{-1}, p0, p1, p2]`` at ``u (...)``.

    They sum to one for every ``u``; at ``u = 0`` they are ``(0, 1, 0, 0)`` and at
    ``u = 1`` ``(0, 0, 1, 0)`` exactly. The dtype follows ``u`` (float32 stays float32).
    """
    u = np.asarray(u)
    if u.dtype.kind != "f":
        u = u.astype(np.float64)
    u2 = u * u
    u3 = u2 * u
    w = np.empty(u.shape + (4,), dtype=u.dtype)
    w[..., 0] = 0.5 * (-u3 + 2.0 * u2 - u)
    w[..., 1] = 0.5 * (3.0 * u3 - 5.0 * u2 + 2.0)
    w[..., 2] = 0.5 * (-3.0 * u3 + 4.0 * u2 + u)
    w[..., 3] = 0.5 * (u3 - u2)
    return w


def catmull_rom(p_m1: Array, p0: Array, p1: Array, p2: Array, u: Array) -> Array:
    """Catmull-Rom point ``(..., C)`` of the window at ``u (...)``.

    p_m1, p0, p1, p2: (..., C) any float arrays (positions in metres, scalars with C = 1...),
    broadcasting against each other; ``u`` broadcasts over the leading dimensions ``...``.
    Returns ``p0`` at ``u = 0`` and ``p1`` at ``u = 1`` exactly (the other weights are
    exactly zero there).
    """
    w = catmull_rom_weights(np.asarray(u))[..., None, :]
    return (w[..., 0] * p_m1 + w[..., 1] * p0) + (w[..., 2] * p1 + w[..., 3] * p2)


def catmull_rom_quat(q_m1: Array, q0: Array, q1: Array, q2: Array, u: Array) -> Array:
    """Spherical Catmull-Rom of unit quaternions (x, y, z, w) at ``u (...)``.

    q_m1, q0, q1, q2: (..., 4), broadcasting; u: (...). The neighbours are first aligned
    to the hemisphere of their neighbour towards ``q0`` (``q1`` and ``q_m1`` to ``q0``,
    ``q2`` to ``q1``), so ``q`` and ``-q`` in the input give the same curve. The
    Barry-Goldman pyramid with uniform knots (-1, 0, 1, 2) then evaluates, with slerps:

        A1 = slerp(q_m1, q0, u + 1)   A2 = slerp(q0, q1, u)   A3 = slerp(q1, q2, u - 1)
        B1 = slerp(A1, A2, (u + 1)/2) B2 = slerp(A2, A3, u/2)
        C  = slerp(B1, B2, u)

    Returns unit quaternions (..., 4) equal to ``q0`` at ``u = 0`` and to the aligned
    ``q1`` at ``u = 1``.
    """
    u = np.asarray(u, dtype=np.result_type(q0.dtype, np.float32))
    q_m1, q0, q1, q2 = np.broadcast_arrays(q_m1, q0, q1, q2)
    q1 = _align(q1, q0)
    q_m1 = _align(q_m1, q0)
    q2 = _align(q2, q1)
    a1 = slerp(q_m1, q0, u + 1.0)
    a2 = slerp(q0, q1, u)
    a3 = slerp(q1, q2, u - 1.0)
    b1 = slerp(a1, a2, 0.5 * (u + 1.0))
    b2 = slerp(a2, a3, 0.5 * u)
    c = slerp(b1, b2, u)
    # The pyramid reproduces the ends only up to rounding; pin them exactly.
    c = np.where((u == 0)[..., None], q0, c)
    return np.where((u == 1)[..., None], q1, c)


def _align(q: Array, ref: Array) -> Array:
    d = np.sum(q * ref, axis=-1, keepdims=True)
    return np.where(d < 0, -q, q)
