"""Analytic inverse kinematics for the demo actor: two-bone limbs and a looking head.

Every pose the actor records is built as local joint rotations plus a root position and
then run through ``synthesis.kinematics.forward``, so it is an exact rigid hierarchy with
the skeleton's limb lengths. The limbs (arms, legs) are solved in closed form here:
law of cosines for the hinge, a pole vector for the swivel of the elbow or knee.

A fixed pole degenerates wherever the limb points along it (the bend plane turns half a
turn for a millimetre of goal travel), so an arm that reaches over a wide range of
directions takes its pole from :func:`carried_pole`: a bend direction set once for a
reference direction and carried along with the limb by the shortest rotation, which is a
smooth function of the limb's direction everywhere except exactly opposite the reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from synthesis import kinematics
from synthesis import quaternion as quat
from synthesis.pose import Pose
from synthesis.skeleton import Skeleton

from .actor_skeleton import Limb, compose, rot

__all__ = ["LimbGoal", "carried_pole", "look_locals", "place_limbs", "two_bone"]

Array = NDArray[np.floating]

_DOWN = np.array([0.0, -1.0, 0.0])  # rest direction of every limb bone
# A fully straight limb has no hinge plane; stopping a hair short keeps the solve smooth.
_STRAIGHT = 1.0 - 1e-9


def _unit(v: Array) -> Array:
    return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def two_bone(root: Array, target: Array, lengths: tuple[float, float],
             pole: Array) -> tuple[Array, Array, Array]:
    """Closed-form two-bone IK.

    root, target: (N, 3) metres, model space: the limb's proximal joint and the goal of its
        distal end. Goals out of reach are clamped to the nearest reachable distance along
        the same direction.
    lengths: (upper, lower) bone lengths, metres.
    pole: (N, 3) direction the middle joint (elbow, knee) should bend toward; only its
        part perpendicular to root->target matters.
    Returns (u, v, h), each (N, 3) unit vectors, model space: the upper and lower bone
    directions and the hinge axis ``h = n x d`` (n the bend direction, d root->target),
    so that the lower bone is the upper one turned by a positive angle about ``h``.
    """
    l1, l2 = lengths
    d = target - root
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    dhat = d / np.maximum(dist, 1e-12)
    dc = np.clip(dist, abs(l1 - l2) + 1e-6, (l1 + l2) * _STRAIGHT)
    cos_a = np.clip((l1 * l1 + dc * dc - l2 * l2) / (2.0 * l1 * dc), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    n = pole - np.sum(pole * dhat, axis=-1, keepdims=True) * dhat
    # A pole parallel to the limb gives no plane: fall back to "bend toward +Z or +Y".
    weak = np.linalg.norm(n, axis=-1, keepdims=True) < 1e-6
    alt = np.where(np.abs(dhat[..., 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]),
                   np.array([0.0, 1.0, 0.0]))
    alt = alt - np.sum(alt * dhat, axis=-1, keepdims=True) * dhat
    n = _unit(np.where(weak, alt, n))
    u = cos_a * dhat + sin_a * n
    v = _unit(dc * dhat - l1 * u)
    h = _unit(np.cross(n, dhat))
    return u, v, h


def carried_pole(direction: Array, reference: Array, bend: Array, side: Array,
                 swivel: Array) -> Array:
    """Smooth bend directions (N, 3) for a limb pointing along ``direction``.

    direction: (N, 3) model space, root -> goal of the limb (any length but not zero).
    reference: (3,) unit, a limb direction where the bend is known; keep it well away from
        minus every ``direction`` (the one place this is singular).
    bend, side: (3,) unit, perpendicular to ``reference`` and to each other: the bend at
        the reference for swivel 0 and for swivel pi / 2.
    swivel: (N,) radians, the turn of the bend from ``bend`` toward ``side``.
    Returns unit vectors (N, 3), model space, perpendicular to ``direction``: the swivelled
    reference bend carried along by the shortest rotation taking ``reference`` to
    ``direction`` (C-infinity in both ``direction`` and ``swivel``).
    """
    d = _unit(direction)
    c = np.sum(d * reference, axis=-1, keepdims=True)
    k = np.cross(reference, d)
    p = np.cos(swivel)[:, None] * bend + np.sin(swivel)[:, None] * side
    # Rodrigues' formula for the minimal rotation, with sin and 1 - cos folded into k.
    kp = np.sum(k * p, axis=-1, keepdims=True)
    carried = c * p + np.cross(k, p) + k * kp / (1.0 + c)
    return _unit(carried)


def _frame_rotation(axis: Array, hinge: Array, rest_hinge: Array) -> Array:
    """World rotations (N, 4) taking the rest frame (down, rest_hinge) to (axis, hinge)."""
    rest = np.stack((_DOWN, rest_hinge, np.cross(_DOWN, rest_hinge)), axis=-1)
    world = np.stack((axis, hinge, np.cross(axis, hinge)), axis=-1)
    return quat.from_matrix(world @ rest.T)


@dataclass(frozen=True)
class LimbGoal:
    """What ``place_limbs`` should do with one limb.

    limb: the limb's indices and geometry.
    target: (N, 3) metres, model space, where the limb's effector goes.
    pole: (N, 3) bend direction of the middle joint, model space.
    end: optional (N, 4) world orientation of the limb's end segment (a foot); None keeps
        the end segment straight in line with the lower bone (a hand).
    """

    limb: Limb
    target: Array
    pole: Array
    end: Array | None = None


def look_locals(chest: Array, head: Array, target: Array,
                weight: Array) -> tuple[Array, Array]:
    """Neck and head local rotations (N, 4) that turn the face (+Z) toward ``target``.

    chest: (N, 4) world orientation of Spine1 (the neck's parent).
    head: (N, 3) metres, model space, the head joint (its position before the neck turns).
    target: (N, 3) metres, model space, the point to look at.
    weight: (N,) in [0, 1], 0 looks straight ahead, 1 at the target. The neck takes 40 %
        of the turn and the head the rest, the whole head aimed at the target.
    """
    d = quat.rotate(quat.conjugate(chest), target - head)
    yaw = np.clip(np.arctan2(d[..., 0], d[..., 2]), -1.2, 1.2) * weight
    pitch = np.clip(np.arctan2(-d[..., 1], np.hypot(d[..., 0], d[..., 2])), -0.8, 1.1) * weight
    neck = compose(rot(1, 0.4 * yaw), rot(0, 0.4 * pitch))
    aim = compose(rot(1, yaw), rot(0, pitch))
    return neck, quat.multiply(quat.conjugate(neck), aim)


def place_limbs(skeleton: Skeleton, local: Array, root: Array, goals: list[LimbGoal],
                look: tuple[Array, Array] | None = None) -> Pose:
    """Solve limbs and head on top of given torso rotations, then forward kinematics.

    local: (N, S, 4) local rotations of the actor; the torso, clavicles and any limb not in
        ``goals`` are used as given (not modified: a copy is filled in).
    root: (N, 3) metres, model space, the Hips origin.
    goals: limbs to solve; each effector lands exactly on its target when reachable.
    look: optional (target (N, 3) metres, weight (N,)) for the head.
    Returns the Pose (N, S), float64, model space.
    """
    local = local.copy()
    first = kinematics.forward(skeleton, local, root)
    pos, ori = first.positions, first.orientations
    if look is not None:
        neck, head = skeleton.index("Neck"), skeleton.index("Head")
        local[:, neck], local[:, head] = look_locals(
            ori[:, skeleton.parents[neck]], pos[:, head], look[0], look[1])
    for g in goals:
        lb = g.limb
        u, v, h = two_bone(pos[:, lb.upper], g.target, lb.lengths, g.pole)
        hinge = np.array(lb.hinge)
        upper = _frame_rotation(u, h, hinge)
        lower = _frame_rotation(v, h, hinge)
        # The limb's base is upstream of the limb, so its first-pass orientation is final.
        local[:, lb.upper] = quat.multiply(quat.conjugate(ori[:, lb.base]), upper)
        local[:, lb.lower] = quat.multiply(quat.conjugate(upper), lower)
        if g.end is not None:
            local[:, lb.end] = quat.multiply(quat.conjugate(lower), g.end)
        else:
            local[:, lb.end] = quat.identity((local.shape[0],))
    return kinematics.forward(skeleton, local, root)
