"""Unit quaternions in the (x, y, z, w) convention, batched over leading dimensions.

Every function takes arrays of shape ``(..., 4)`` (and ``(..., 3)`` for vectors) and
broadcasts over the leading dimensions. These are kernels: they assume valid input and
never mutate it. Validation happens once at the public edge (``synthesis.slerp`` and the
other re-exports in ``synthesis/__init__.py`` go through ``as_quat``).

The convention is named once, here: a quaternion is ``[x, y, z, w]`` with ``w`` the scalar
part, as in scipy.spatial.transform and glTF. ``rotate(q, v)`` is ``q v q*``; ``multiply(a,
b)`` applies ``b`` first, then ``a`` (matrix order).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "XYZW",
    "align_hemisphere",
    "as_matrix",
    "as_quat",
    "as_rotvec",
    "conjugate",
    "exp",
    "from_axis_angle",
    "from_matrix",
    "from_rotvec",
    "identity",
    "lerp",
    "log",
    "make_continuous",
    "multiply",
    "normalize",
    "rotate",
    "slerp",
]

XYZW = "xyzw"

Array = NDArray[np.floating]

# Below this angle (radians) slerp's sin(theta) in the denominator loses all precision;
# the normalised lerp agrees with slerp to O(theta^3) there, i.e. far below float64 eps.
_SMALL_ANGLE = 1e-6


def as_quat(quat: ArrayLike, name: str = "quat") -> Array:
    """Validate ``quat`` as an array of shape ``(..., 4)`` of finite floats.

    Returns a float array (float32 stays float32, everything else becomes float64).
    """
    arr = np.asarray(quat)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"Expected `{name}` to be numeric, got dtype {arr.dtype}")
    if arr.dtype != np.float32:
        arr = arr.astype(np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise ValueError(f"Expected `{name}` to have shape (..., 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Expected `{name}` to be finite")
    norms = np.linalg.norm(arr, axis=-1)
    if np.any(norms < 1e-12):
        raise ValueError(f"Expected `{name}` to have non-zero norm")
    return arr


def identity(shape: tuple[int, ...] = (), dtype: type = np.float64) -> Array:
    """Identity quaternions of shape ``shape + (4,)``."""
    q: Array = np.zeros(shape + (4,), dtype=dtype)
    q[..., 3] = 1.0
    return q


def normalize(q: Array) -> Array:
    """Unit quaternions ``(..., 4)``."""
    out: Array = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out


def conjugate(q: Array) -> Array:
    """Conjugate (the inverse for unit quaternions), ``(..., 4)``."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0], dtype=q.dtype)


def multiply(a: Array, b: Array) -> Array:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``), broadcasting, ``(..., 4)``."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ),
        axis=-1,
    )


def rotate(q: Array, v: Array) -> Array:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``: ``q v q*``.

    Uses ``v + 2w (u x v) + 2 u x (u x v)`` with ``u`` the vector part: two cross
    products instead of two quaternion products.
    """
    # Written out per component: np.cross casts and moves axes, ~1.5x slower on batches.
    x, y, z, w = np.moveaxis(q, -1, 0)
    vx, vy, vz = np.moveaxis(v, -1, 0)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return np.stack(
        (
            vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx),
        ),
        axis=-1,
    )


def as_matrix(q: Array) -> Array:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)``."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        (
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ),
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def from_matrix(m: Array) -> Array:
    """Unit quaternions ``(..., 4)`` (``w >= 0``) from rotation matrices ``(..., 3, 3)``.

    Shepperd's method: pick the largest of the four diagonal combinations as the pivot,
    so the division is always by a number >= 1/2 and the result is accurate everywhere.
    """
    m = np.asarray(m)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cand = np.stack((m00, m11, m22, trace), axis=-1)
    pivot = np.argmax(cand, axis=-1)
    q = np.empty(m.shape[:-2] + (4,), dtype=np.result_type(m.dtype, np.float32))

    # w is the pivot
    s = np.sqrt(np.maximum(1.0 + trace, 0.0)) * 2.0
    qw = np.stack(
        (
            (m[..., 2, 1] - m[..., 1, 2]),
            (m[..., 0, 2] - m[..., 2, 0]),
            (m[..., 1, 0] - m[..., 0, 1]),
            0.25 * s * s,
        ),
        axis=-1,
    )
    # x, y, z pivots
    sx = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 0.0)) * 2.0
    qx = np.stack(
        (0.25 * sx * sx, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0],
         m[..., 2, 1] - m[..., 1, 2]),
        axis=-1,
    )
    sy = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 0.0)) * 2.0
    qy = np.stack(
        (m[..., 0, 1] + m[..., 1, 0], 0.25 * sy * sy, m[..., 1, 2] + m[..., 2, 1],
         m[..., 0, 2] - m[..., 2, 0]),
        axis=-1,
    )
    sz = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 0.0)) * 2.0
    qz = np.stack(
        (m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 0.25 * sz * sz,
         m[..., 1, 0] - m[..., 0, 1]),
        axis=-1,
    )
    q[...] = np.where((pivot == 3)[..., None], qw, 0)
    q += np.where((pivot == 0)[..., None], qx, 0)
    q += np.where((pivot == 1)[..., None], qy, 0)
    q += np.where((pivot == 2)[..., None], qz, 0)
    q = normalize(q)
    return np.where(q[..., 3:4] < 0, -q, q)


def from_axis_angle(axis: Array, angle: Array) -> Array:
    """Quaternions ``(..., 4)`` rotating by ``angle (...)`` radians about unit ``axis (..., 3)``.

    ``axis`` and ``angle`` broadcast against each other. The dtype follows ``axis`` and ``angle`` (a Python float angle keeps float32 axes float32).
    """
    axis = np.asarray(axis)
    # Python scalars stay "weak" in result_type (NEP 50); arrays promote as usual.
    weak = angle if isinstance(angle, (int, float)) else np.asarray(angle)
    dtype = np.result_type(axis, weak, np.float32)
    half = 0.5 * np.asarray(angle, dtype=dtype)[..., None]
    xyz = axis.astype(dtype) * np.sin(half)
    w = np.broadcast_to(np.cos(half), xyz.shape[:-1] + (1,))
    return np.concatenate((xyz, w), axis=-1)


def from_rotvec(rotvec: Array) -> Array:
    """Quaternions ``(..., 4)`` from rotation vectors ``(..., 3)`` (axis times angle, radians)."""
    return exp(0.5 * np.asarray(rotvec))


def as_rotvec(q: Array) -> Array:
    """Rotation vectors ``(..., 3)`` (angle in [0, pi]) of unit quaternions ``(..., 4)``."""
    q = np.where(q[..., 3:4] < 0, -q, q)
    return 2.0 * log(q)


def log(q: Array) -> Array:
    """Logarithm of unit quaternions: the vector ``axis * theta / 2``, ``(..., 3)``.

    ``exp(log(q)) == q`` for every unit ``q``, including ``w < 0`` (half-angles in
    ``[0, pi]``). Exact near identity: ``atan2(|v|, w) / |v|`` tends to ``1 / w``. Near
    ``-identity`` the half-angle tends to ``pi`` and the axis ``v / |v|`` stays accurate; at
    exactly ``(0, 0, 0, -1)`` the axis is undefined and x is chosen.
    """
    v = q[..., :3]
    w = q[..., 3]
    n = np.linalg.norm(v, axis=-1)
    half = np.arctan2(n, w)
    # The 1/w limit only holds near +identity; near -identity half -> pi, not 0.
    small = (n < _SMALL_ANGLE) & (w > 0)
    # (v / |v|) * half rather than v * (half / |v|): the latter overflows for subnormal |v|.
    axis = v / np.where(n > 0, n, 1.0)[..., None]
    # Below sqrt(finfo.tiny) (1.5e-154 float64, 1.1e-19 float32) |v|^2 is subnormal.
    tiny = (n < 1e3 * np.sqrt(np.finfo(q.dtype).tiny)) & (w < 0)
    if np.any(tiny):
        # There v / |v| (the axis, which matters near -identity) loses its digits; scaling v
        # by its largest component first keeps them.
        big = np.max(np.abs(v), axis=-1, keepdims=True)
        scaled = v / np.where(big > 0, big, 1.0)
        norm = np.linalg.norm(scaled, axis=-1, keepdims=True)
        axis = np.where(tiny[..., None], scaled / np.where(norm > 0, norm, 1.0), axis)
    out = np.where(small[..., None], v / np.where(small, w, 1.0)[..., None],
                   axis * half[..., None])
    minus_one = (np.all(v == 0, axis=-1) & (w < 0))[..., None]
    if np.any(minus_one):
        out = np.where(minus_one, np.array([np.pi, 0.0, 0.0], dtype=out.dtype), out)
    return out


def exp(v: Array) -> Array:
    """Exponential of pure quaternions ``v (..., 3)`` -> unit quaternions ``(..., 4)``.

    ``sin(|v|) / |v|`` is replaced by its Taylor series near zero (no division by ~0).
    """
    v = np.asarray(v)
    n = np.linalg.norm(v, axis=-1)
    small = n < _SMALL_ANGLE
    sinc = np.where(small, 1.0 - n * n / 6.0, np.sin(n) / np.where(small, 1.0, n))
    return np.concatenate((v * sinc[..., None], np.cos(n)[..., None]), axis=-1)


def align_hemisphere(q: Array, ref: Array) -> Array:
    """Flip the signs of ``q`` so that ``dot(q, ref) >= 0`` (same rotation, nearer sign)."""
    d = np.sum(q * ref, axis=-1, keepdims=True)
    return np.where(d < 0, -q, q)


def make_continuous(q: Array, axis: int = 0) -> Array:
    """Choose signs along ``axis`` so that consecutive quaternions have ``dot >= 0``.

    ``q (..., 4)`` with ``axis`` indexing a leading dimension (e.g. time). Returns the same
    rotations with no sign flips between neighbours, as cubic blends and filters need.
    """
    if axis < 0:
        axis += q.ndim
    if axis == q.ndim - 1:
        raise ValueError("`axis` must index a leading dimension, not the components")
    qm = np.moveaxis(q, axis, 0)
    if qm.shape[0] < 2:
        return q.copy()
    d = np.sum(qm[1:] * qm[:-1], axis=-1)
    flips = np.cumsum(d < 0, axis=0) % 2
    sign = np.concatenate((np.ones((1,) + flips.shape[1:]), 1.0 - 2.0 * flips), axis=0)
    return np.moveaxis(qm * sign[..., None].astype(q.dtype), 0, axis)


def lerp(a: Array, b: Array, u: Array) -> Array:
    """Linear interpolation ``a + u (b - a)`` (eq. 1), ``u (...)`` broadcast over components."""
    u = np.asarray(u)[..., None]
    return a + u * (b - a)


def slerp(q0: Array, q1: Array, u: Array) -> Array:
    """Shortest-path spherical linear interpolation (eq. 2) of unit quaternions.

    ``q0, q1 (..., 4)``, ``u (...)`` broadcasting. Exact at ``u = 0`` and ``u = 1`` (returns
    ``q0`` and the hemisphere-aligned ``q1``), unit output, and no division by ~0 near identity:
    under ``_SMALL_ANGLE`` the normalised lerp is used, which matches slerp to O(theta^3).
    """
    u = np.asarray(u, dtype=q0.dtype)[..., None]
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.minimum(d, 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(small, u, np.sin(u * theta) / safe)
    out = normalize(w0 * q0 + w1 * q1)
    # Exact endpoints regardless of rounding in the weights.
    out = np.where(u == 0, q0, out)
    return np.where(u == 1, q1, out)
