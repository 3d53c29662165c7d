"""The procedural demo actor's body: a 24-segment humanoid and small rotation helpers.

The actor stands at the origin facing +Z, Y up, so its *left* is +X and its right -X
(right-handed axes, as in CMU's captures). It is 1.75 m tall; at rest (every local rotation
the identity) the arms hang straight down and the balls of the feet touch y = 0.

Segment names follow CMU's captures ("RightArm" is the upper arm, "RightLeg" the shin,
"RightShoulder" the clavicle, "Spine1" the chest), plus end sites "HeadEnd" and
"<Side>HandEnd" (the fingertip, the hand's effector). "<Side>ToeBase" is the ball of the
foot, the foot's effector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from synthesis import quaternion as quat
from synthesis.skeleton import Skeleton

__all__ = [
    "ACTOR_FOOT",
    "ACTOR_HAND",
    "ACTOR_HEAD",
    "ACTOR_HEIGHT",
    "ACTOR_LEFT_FOOT",
    "ACTOR_LEFT_HAND",
    "actor_skeleton",
]

ACTOR_HAND = "RightHandEnd"
ACTOR_LEFT_HAND = "LeftHandEnd"
ACTOR_FOOT = "RightToeBase"
ACTOR_LEFT_FOOT = "LeftToeBase"
ACTOR_HEAD = "HeadEnd"
ACTOR_HEIGHT = 1.75

Array = NDArray[np.floating]

# Rest root (Hips) height; the hip joints are 5 cm below it and the legs 0.85 m long to the
# ankle, which sits 8 cm above the ball of the foot: 0.98 - 0.05 - 0.85 - 0.08 = 0.
_ROOT_HEIGHT = 0.98
_HIP_DX, _HIP_DY = 0.09, -0.05
_THIGH, _SHIN = 0.44, 0.41
_ANKLE_TO_BALL = (0.0, -0.08, 0.13)
_CLAVICLE = (0.03, 0.16, 0.0)
_SHOULDER_DX = 0.15
_UPPER_ARM, _FOREARM, _HAND = 0.29, 0.26, 0.18

# (name, parent name, offset in the parent's frame); x is given for the left side and
# mirrored for the right. Depth-first: torso and head, left arm, right arm, left leg, right leg.
_TORSO: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("Hips", None, (0.0, _ROOT_HEIGHT, 0.0)),
    ("Spine", "Hips", (0.0, 0.10, 0.0)),
    ("Spine1", "Spine", (0.0, 0.18, 0.0)),
    ("Neck", "Spine1", (0.0, 0.20, 0.0)),
    ("Head", "Neck", (0.0, 0.10, 0.0)),
    ("HeadEnd", "Head", (0.0, 0.19, 0.0)),
)
_ARM = (
    ("Shoulder", "Spine1", _CLAVICLE),
    ("Arm", "Shoulder", (_SHOULDER_DX, 0.0, 0.0)),
    ("ForeArm", "Arm", (0.0, -_UPPER_ARM, 0.0)),
    ("Hand", "ForeArm", (0.0, -_FOREARM, 0.0)),
    ("HandEnd", "Hand", (0.0, -_HAND, 0.0)),
)
_LEG = (
    ("UpLeg", "Hips", (_HIP_DX, _HIP_DY, 0.0)),
    ("Leg", "UpLeg", (0.0, -_THIGH, 0.0)),
    ("Foot", "Leg", (0.0, -_SHIN, 0.0)),
    ("ToeBase", "Foot", _ANKLE_TO_BALL),
)


def _side_rows(rows: tuple[tuple[str, str, tuple[float, float, float]], ...], side: str,
               sign: float) -> list[tuple[str, str, tuple[float, float, float]]]:
    out = []
    for name, parent, (x, y, z) in rows:
        par = parent if parent in ("Spine1", "Hips") else side + parent
        out.append((side + name, par, (sign * x, y, z)))
    return out


def _rows() -> list[tuple[str, str | None, tuple[float, float, float]]]:
    rows: list[tuple[str, str | None, tuple[float, float, float]]] = list(_TORSO)
    rows += _side_rows(_ARM, "Left", 1.0) + _side_rows(_ARM, "Right", -1.0)
    rows += _side_rows(_LEG, "Left", 1.0) + _side_rows(_LEG, "Right", -1.0)
    return rows


def actor_skeleton() -> Skeleton:
    """The demo actor: 24 segments, depth-first, offsets (S, 3) metres in the parent frame.

    Root "Hips" at (0, 0.98, 0) model space; 1.75 m to the top of the head ("HeadEnd");
    right side at -X, facing +Z.
    """
    rows = _rows()
    names = [r[0] for r in rows]
    parents = [-1 if r[1] is None else names.index(r[1]) for r in rows]
    return Skeleton(names, parents, [r[2] for r in rows])


@dataclass(frozen=True)
class Limb:
    """Indices and rest geometry of one two-bone limb (arm or leg) of one side.

    sign: +1 for the left side (+X), -1 for the right.
    base: the segment above the limb (clavicle for an arm, Hips for a leg).
    upper, lower, end: segments of the upper bone, lower bone and the lower bone's end
        joint (Hand for an arm: the hand is kept straight in line with the forearm).
    effector: the segment whose origin the limb places (HandEnd, or the Foot's ankle).
    lengths: (upper, lower) metres; the arm's lower bone runs from elbow to fingertip.
    hinge: (3,) rest hinge axis in the upper bone's frame (elbows fold the forearm forward
        about -X, knees fold the shin back about +X).
    """

    sign: float
    base: int
    upper: int
    lower: int
    end: int
    effector: int
    lengths: tuple[float, float]
    hinge: tuple[float, float, float]


def arm(skeleton: Skeleton, side: str) -> Limb:
    """The arm of ``side`` ("Left" or "Right") of the actor skeleton."""
    ix = skeleton.index
    return Limb(1.0 if side == "Left" else -1.0, ix(side + "Shoulder"), ix(side + "Arm"),
                ix(side + "ForeArm"), ix(side + "Hand"), ix(side + "HandEnd"),
                (_UPPER_ARM, _FOREARM + _HAND), (-1.0, 0.0, 0.0))


def leg(skeleton: Skeleton, side: str) -> Limb:
    """The leg of ``side`` ("Left" or "Right"); its effector is the ankle (Foot origin)."""
    ix = skeleton.index
    return Limb(1.0 if side == "Left" else -1.0, 0, ix(side + "UpLeg"), ix(side + "Leg"),
                ix(side + "Foot"), ix(side + "Foot"), (_THIGH, _SHIN), (1.0, 0.0, 0.0))


def ankle_to_ball() -> Array:
    """(3,) metres: the ball of the foot (ToeBase origin) in the Foot frame."""
    return np.array(_ANKLE_TO_BALL)


def rest_root_height() -> float:
    """Root height (metres) of the identity pose, balls of the feet on y = 0."""
    return _ROOT_HEIGHT


def rot(axis: int, angle: NDArray[np.floating] | float) -> Array:
    """Quaternions (..., 4) rotating by ``angle (...)`` radians about basis axis 0, 1 or 2."""
    a = np.asarray(angle, dtype=np.float64)
    q = np.zeros(a.shape + (4,))
    q[..., axis] = np.sin(0.5 * a)
    q[..., 3] = np.cos(0.5 * a)
    return q


def compose(*qs: Array) -> Array:
    """Product ``qs[0] * qs[1] * ...`` (the last applied first), broadcasting, (..., 4)."""
    out = qs[0]
    for q in qs[1:]:
        out = quat.multiply(out, q)
    return out


def euler_yxz(yaw: NDArray[np.floating] | float, pitch: NDArray[np.floating] | float,
              roll: NDArray[np.floating] | float) -> Array:
    """``Ry(yaw) Rx(pitch) Rz(roll)``, (..., 4): turn toward +X, tip forward, bend to -X."""
    return compose(rot(1, yaw), rot(0, pitch), rot(2, roll))
