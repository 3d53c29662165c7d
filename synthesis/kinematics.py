"""Joint rotations <-> the hybrid pose, and Euler angles <-> quaternions.

The paper's runtime pose is *hybrid* (absolute origins and absolute orientations per
segment); ordinary animation tools (BVH) store *local* joint rotations as Euler angles.
This module converts between them:

- ``forward``: local rotations (+ root position, + optional per-frame offsets) -> Pose.
- ``inverse``: Pose -> local rotations and root position.
- ``local_offsets``: Pose -> each origin in its parent's frame, so a hybrid pose whose limb
  lengths changed under interpolation still exports exactly.
- ``euler_to_quat`` / ``quat_to_euler``: BVH channel order, intrinsic rotations.

Quaternions are (x, y, z, w); ``multiply(a, b)`` applies ``b`` first. All functions are
batched over leading dimensions and validate their input here, at the public edge.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from .pose import Pose
from .skeleton import Skeleton

__all__ = [
    "EULER_ORDERS",
    "euler_to_quat",
    "forward",
    "inverse",
    "local_offsets",
    "quat_to_euler",
]

Array = NDArray[np.floating]

EULER_ORDERS: tuple[str, ...] = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")

# cos(middle angle) below this is treated as gimbal lock: the first and third axes coincide
# and only their sum (or difference) is defined, so the third angle is set to 0. Small
# enough that forcing it to 0 moves the composed rotation by < 1e-11 rad (cos_b * pi).
_GIMBAL_COS = 1e-12


# --------------------------------------------------------------------------- validation


def _float_array(x: ArrayLike, name: str, last: int, shape_text: str) -> Array:
    arr = np.asarray(x)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"Expected `{name}` to be numeric, got dtype {arr.dtype}")
    if arr.ndim == 0 or arr.shape[-1] != last:
        raise ValueError(f"Expected `{name}` to have shape {shape_text}, got {arr.shape}")
    if arr.dtype != np.float32:
        arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Expected `{name}` to be finite")
    return arr


def _segment_array(x: ArrayLike, name: str, last: int, segments: int) -> Array:
    arr = _float_array(x, name, last, f"(..., {segments}, {last})")
    if arr.ndim < 2 or arr.shape[-2] != segments:
        raise ValueError(
            f"Expected `{name}` to have shape (..., {segments}, {last}), got {arr.shape}")
    return arr


def _check_order(order: str) -> str:
    if not isinstance(order, str) or order.upper() not in EULER_ORDERS:
        raise ValueError(f"Expected `order` to be one of {EULER_ORDERS}, got {order!r}")
    return order.upper()


# --------------------------------------------------------------------------- Euler angles


def _axis_quat(axis: int, angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternions (..., 4) rotating by ``angle (...)`` about basis axis ``axis``."""
    q = np.zeros(angle.shape + (4,), dtype=angle.dtype)
    q[..., axis] = np.sin(0.5 * angle)
    q[..., 3] = np.cos(0.5 * angle)
    return q


def euler_to_quat(angles: ArrayLike, order: str) -> Array:
    """Quaternions from Euler angles in BVH channel order.

    angles: (..., 3) radians, ``angles[..., k]`` about axis ``order[k]``.
    order: one of ``EULER_ORDERS`` ("ZYX" for "Zrotation Yrotation Xrotation"), case
        ignored. Rotations are *intrinsic* and compose in the listed order, as in BVH and
        Blender: ``R = R_order[0](a0) @ R_order[1](a1) @ R_order[2](a2)`` (scipy's
        ``Rotation.from_euler(order.upper(), angles)``).
    Returns (..., 4) unit quaternions (x, y, z, w), float32 for float32 input else float64.
    """
    order = _check_order(order)
    a = _float_array(angles, "angles", 3, "(..., 3)")
    a64 = a.astype(np.float64)
    axes = ["XYZ".index(c) for c in order]
    q = quat.multiply(_axis_quat(axes[0], a64[..., 0]), _axis_quat(axes[1], a64[..., 1]))
    return quat.multiply(q, _axis_quat(axes[2], a64[..., 2])).astype(a.dtype)


def quat_to_euler(q: ArrayLike, order: str) -> Array:
    """Euler angles in BVH channel order from quaternions, the inverse of ``euler_to_quat``.

    q: (..., 4) quaternions (x, y, z, w), normalised here.
    order: one of ``EULER_ORDERS``, case ignored, intrinsic (see ``euler_to_quat``).
    Returns (..., 3) radians: first and third angles in [-pi, pi], middle in [-pi/2, pi/2].
    At gimbal lock (middle angle +-pi/2) the third angle is 0 and the first carries the
    whole rotation about the coinciding axes; ``euler_to_quat`` of the result is always the
    input rotation (up to sign).
    """
    order = _check_order(order)
    q_in = quat.as_quat(q, "q")
    q64 = quat.normalize(q_in.astype(np.float64))
    i, j, k = ("XYZ".index(c) for c in order)
    # +1 for cyclic orders (XYZ, YZX, ZXY), where e_i x e_j = +e_k; -1 otherwise.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    m = quat.as_matrix(q64)
    # R = R_i(a) R_j(b) R_k(c): row i of R is (cos b cos c, -s cos b sin c, s sin b) in
    # (i, j, k) columns, so b comes from an atan2 (accurate everywhere, unlike asin).
    cos_b = np.hypot(m[..., i, i], m[..., i, j])
    b = np.arctan2(sign * m[..., i, k], cos_b)
    locked = cos_b < _GIMBAL_COS
    c = np.where(locked, 0.0, np.arctan2(-sign * m[..., i, j], m[..., i, i]))
    # The first angle is read from the residual R_i(a) = R R_k(c)^-1 R_j(b)^-1, which stays
    # exact near gimbal lock where the matrix entries for a are ~0 / ~0.
    r = quat.multiply(q64, quat.conjugate(_axis_quat(k, c)))
    r = quat.multiply(r, quat.conjugate(_axis_quat(j, b)))
    a = 2.0 * np.arctan2(r[..., i], r[..., 3])
    # 2 * atan2 spans (-2pi, 2pi]; bring it into [-pi, pi].
    a = np.where(a > np.pi, a - 2.0 * np.pi, np.where(a < -np.pi, a + 2.0 * np.pi, a))
    return np.stack((a, b, c), axis=-1).astype(q_in.dtype)


# --------------------------------------------------------------------------- hierarchy


@lru_cache(maxsize=64)
def _levels(parents_bytes: bytes) -> tuple[tuple[NDArray[np.intp], NDArray[np.intp]], ...]:
    """(children, their parents) index arrays per depth level 1, 2, ...; cached per skeleton."""
    parents = np.frombuffer(parents_bytes, dtype=np.intp)
    depth = np.zeros(parents.shape[0], dtype=np.intp)
    for i in range(1, parents.shape[0]):  # depth-first: the parent's depth is already known
        depth[i] = depth[parents[i]] + 1
    out = []
    for d in range(1, int(depth.max()) + 1):
        idx = np.flatnonzero(depth == d)
        idx.setflags(write=False)
        par = parents[idx].copy()
        par.setflags(write=False)
        out.append((idx, par))
    return tuple(out)


def forward(skeleton: Skeleton, local_rotations: ArrayLike, root_position: ArrayLike,
            offsets: ArrayLike | None = None) -> Pose:
    """Forward kinematics: local joint rotations -> hybrid pose in model space.

    local_rotations: (..., S, 4) unit quaternions (x, y, z, w), each segment's rotation
        relative to its parent's frame (the root's is its absolute orientation); normalised.
    root_position: (..., 3) metres, model space, the root segment's origin.
    offsets: optional (..., S, 3) metres, each origin in its parent's frame, replacing
        ``skeleton.offsets`` (per frame, e.g. BVH position channels on non-root joints);
        row 0 is ignored (the root is placed by ``root_position``).
    Returns a Pose with positions (B, S, 3) and orientations (B, S, 4), B the broadcast of
    the leading shapes, in the dtype of ``local_rotations`` (float32 stays float32, anything
    else becomes float64).

    Segment i: orientation = orient[parent] * local[i]; origin = pos[parent] +
    rotate(orient[parent], offset[i]). Segments of one tree depth are done together
    (a Python loop over depth levels only).
    """
    s = skeleton.size
    local = _segment_array(local_rotations, "local_rotations", 4, s)
    dtype = local.dtype
    root = _float_array(root_position, "root_position", 3, "(..., 3)").astype(dtype)
    if offsets is None:
        off: Array = skeleton.offsets.astype(dtype)
    else:
        off = _segment_array(offsets, "offsets", 3, s).astype(dtype)
    batch = np.broadcast_shapes(local.shape[:-2], root.shape[:-1], off.shape[:-2])

    # Work segment-first, (S, *batch, C): gathering a level's parents then copies whole
    # contiguous blocks, ~1.5x faster than gathering along axis -2 for large batches.
    local_sf = np.moveaxis(local.reshape((1,) * (len(batch) + 2 - local.ndim) + local.shape),
                           -2, 0)
    off_sf = np.moveaxis(off.reshape((1,) * (len(batch) + 2 - off.ndim) + off.shape), -2, 0)
    norm = np.sqrt(np.sum(local_sf * local_sf, axis=-1, keepdims=True))
    if np.any(norm < 1e-12):
        raise ValueError("Expected `local_rotations` to have non-zero norm")
    # orient starts as the normalised local rotations and is turned absolute level by
    # level: a level's parents are final before the level itself is touched.
    orient = np.empty((s,) + batch + (4,), dtype=dtype)
    np.divide(local_sf, norm, out=orient)
    pos = np.empty((s,) + batch + (3,), dtype=dtype)
    pos[0] = root
    for idx, par in _levels(skeleton.parents.tobytes()):
        parent_orient = orient[par]
        pos[idx] = pos[par] + quat.rotate(parent_orient, off_sf[idx])
        orient[idx] = quat.multiply(parent_orient, orient[idx])
    pos = np.ascontiguousarray(np.moveaxis(pos, 0, -2))
    orient = np.ascontiguousarray(np.moveaxis(orient, 0, -2))
    return Pose(pos, orient)


def _checked_pose(skeleton: Skeleton, pose: Pose) -> tuple[Array, Array]:
    if not isinstance(pose, Pose):
        raise TypeError(f"Expected `pose` to be a Pose, got {type(pose).__name__}")
    s = skeleton.size
    pos = _segment_array(pose.positions, "pose.positions", 3, s)
    orient = _segment_array(pose.orientations, "pose.orientations", 4, s)
    return pos, orient


def _parent_index(skeleton: Skeleton) -> NDArray[np.intp]:
    """Parents with the root pointing at itself, so gathers need no special case."""
    par = np.array(skeleton.parents, dtype=np.intp)
    par[0] = 0
    return par


def inverse(skeleton: Skeleton, pose: Pose) -> tuple[Array, Array]:
    """Inverse kinematics of the hierarchy: hybrid pose -> local joint rotations.

    pose: positions (..., S, 3) metres and orientations (..., S, 4) (x, y, z, w), model
        space (the Pose's own dtype is kept).
    Returns ``(local_rotations (..., S, 4), root_position (..., 3))``:
    local[i] = conj(orient[parent]) * orient[i], local[0] = orient[0]; root_position metres,
    model space. ``forward(skeleton, *inverse(skeleton, pose))`` gives back the orientations
    exactly, and the positions when the pose's limb offsets match the skeleton (otherwise
    pass ``offsets=local_offsets(skeleton, pose)``).
    """
    pos, orient = _checked_pose(skeleton, pose)
    par = _parent_index(skeleton)
    local = quat.multiply(quat.conjugate(orient[..., par, :]), orient)
    local[..., 0, :] = orient[..., 0, :]
    return local, pos[..., 0, :].copy()


def local_offsets(skeleton: Skeleton, pose: Pose) -> Array:
    """Each segment's origin in its parent's frame, read from a hybrid pose.

    pose: positions (..., S, 3) metres and orientations (..., S, 4), model space.
    Returns (..., S, 3) metres: row i (i > 0) is rotate(conj(orient[parent]), pos[i] -
    pos[parent]), in the parent's frame; row 0 is the root's model-space position (the
    skeleton's convention for the root offset). With these, ``forward(skeleton,
    *inverse(skeleton, pose), offsets=local_offsets(skeleton, pose))`` reproduces the pose
    even after interpolation changed its limb lengths.
    """
    pos, orient = _checked_pose(skeleton, pose)
    par = _parent_index(skeleton)
    out = quat.rotate(quat.conjugate(orient[..., par, :]), pos - pos[..., par, :])
    out[..., 0, :] = pos[..., 0, :]
    return out
