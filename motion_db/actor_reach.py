"""The actor's whole-body reaching posture: where to put the body so the hand gets there.

A reach is more than an arm: for a low target the knees bend (feet stay planted), the
hips drop and move back and the spine flexes forward; for a far target the chest leans
and turns toward it and the clavicle protracts; the other arm swings back and out for
balance, and the head looks at the target. These are smooth heuristics of the target
(what a person does), followed by exact two-bone IK of the arm, so the fingertip lands on
the target within float precision whenever the arm can reach it. The elbow's swivel is a
smooth function of the target (``actor_ik.carried_pole``: down and back for a low hand,
turning out as the hand rises), so neighbouring targets give neighbouring poses.

Every posture term is scaled by a weight in [0, 1]: 0 is the rest pose (standing, arms
hanging with relaxed elbows), 1 the full reaching posture. Reach motions blend it in time.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from synthesis import kinematics
from synthesis import quaternion as quat
from synthesis.pose import Pose
from synthesis.skeleton import Skeleton

from .actor_ik import LimbGoal, carried_pole, place_limbs
from .actor_skeleton import actor_skeleton, arm, compose, euler_yxz, leg, rest_root_height, rot

__all__ = ["reach_pose", "rest_pose", "skeleton", "weighted_reach"]

Array = NDArray[np.floating]

_REST_ELBOW = 0.3  # radians of elbow flexion when the arms hang relaxed
_REST_KNEE_DROP = 0.006  # metres the hips sit below straight-leg height: soft knees
# Lean further forward until the target is within this fraction of the arm's length, so the
# elbow never has to lock; chosen above the relaxed rest arm (0.722 of 0.73 m).
_COMFORT = 0.992
# The arm's swivel (carried_pole): at the reference direction, forward and 30 deg down (in
# the sagittal plane, so the rest arm's bend stays exactly there), the elbow bends straight
# back and down; every shoulder -> hand direction of the hand box and the reaches is within
# 90 deg of it, far from the singular opposite (up and back).
_ARM_REFERENCE = np.array([0.0, -0.5, np.sqrt(0.75)])
_ARM_BEND = np.array([0.0, -np.sqrt(0.75), -0.5])
# Swivel out, radians per metre of target height (times the posture weight): the elbow
# turns further out as the hand rises, as a person's does (0.36 rad at 0.6 m, 0.96 at 1.6).
_SWIVEL_RISE = 0.6
_ANKLES = np.array([[0.09, 0.08, 0.0], [-0.09, 0.08, 0.0]])  # left, right; model space


@lru_cache(maxsize=1)
def skeleton() -> Skeleton:
    """The actor skeleton, built once."""
    return actor_skeleton()


def _check_side(side: str) -> str:
    if not isinstance(side, str) or side.lower() not in ("right", "left"):
        raise ValueError(f"Expected `side` to be 'right' or 'left', got {side!r}")
    return side.capitalize()


def _leg_goals(sk: Skeleton, n: int, hips: Array) -> list[LimbGoal]:
    """Both feet planted flat at their rest places, knees toward the pelvis' front."""
    front = quat.rotate(hips, np.array([0.0, 0.0, 1.0]))
    goals = []
    for ankle, side in zip(_ANKLES, ("Left", "Right"), strict=True):
        lb = leg(sk, side)
        pole = front + np.array([0.15 * lb.sign, 0.0, 0.0])
        goals.append(LimbGoal(lb, np.broadcast_to(ankle, (n, 3)), pole,
                              quat.identity((n,))))
    return goals


def _relaxed_arm(local: Array, sk: Skeleton, side: str, swing: Array) -> None:
    """Fill an arm's locals: hanging, elbow soft, swung back and out by ``swing (N,)``."""
    lb = arm(sk, side)
    local[:, lb.upper] = compose(rot(0, 0.5 * swing), rot(2, lb.sign * 0.35 * swing))
    local[:, lb.lower] = rot(0, -(_REST_ELBOW + 0.35 * swing))


def _posture(targets: Array, weight: Array, side: str) -> dict[str, Array]:
    """Heuristic posture terms (each (N,) radians or metres) for reaching ``targets``."""
    s = -1.0 if side == "Right" else 1.0
    tx, ty, tz = targets[:, 0], targets[:, 1], targets[:, 2]
    shoulder = np.array([0.18 * s, 1.42, 0.0])
    low = np.clip((1.05 - ty) / 0.45, 0.0, 1.0)
    far = np.clip((np.linalg.norm(targets - shoulder, axis=-1) - 0.55) / 0.3, 0.0, 1.2)
    # Turn the chest so the shoulder swings toward the target's direction.
    toward = np.arctan2(tx, np.maximum(tz, 0.05)) - np.arctan2(0.18 * s, np.maximum(tz, 0.15))
    yaw = np.clip(0.45 * toward, -0.6, 0.6) * weight
    outward = np.maximum(s * tx - 0.18, 0.0)
    return {
        "yaw": yaw,
        "flex": (0.45 * low + 0.2 * far) * weight,
        "bend": -s * np.clip(0.8 * outward, 0.0, 0.25) * weight,
        "drop": _REST_KNEE_DROP + 0.17 * low * weight,
        "back": 0.07 * low * weight,
        "elevate": np.clip((ty - 1.3) / 0.4, 0.0, 1.0) * 0.25 * weight,
        "protract": 0.15 * np.minimum(far, 1.0) * weight,
        "balance": np.clip(0.8 * low + 0.7 * far + 0.8 * np.abs(yaw), 0.0, 1.0) * weight,
    }


def _body(sk: Skeleton, p: dict[str, Array], flex: Array, side: str) -> tuple[Array, Array]:
    """Local rotations (N, S, 4) and root (N, 3) of the torso, clavicle and other arm."""
    n = flex.shape[0]
    s = -1.0 if side == "Right" else 1.0
    local = quat.identity((n, sk.size))
    yaw, bend = p["yaw"], p["bend"]
    local[:, 0] = euler_yxz(0.25 * yaw, 0.3 * flex, 0.3 * bend)
    local[:, sk.index("Spine")] = euler_yxz(0.35 * yaw, 0.35 * flex, 0.35 * bend)
    local[:, sk.index("Spine1")] = euler_yxz(0.4 * yaw, 0.35 * flex, 0.35 * bend)
    local[:, sk.index(side + "Shoulder")] = compose(rot(2, s * p["elevate"]),
                                                    rot(1, -s * p["protract"]))
    _relaxed_arm(local, sk, "Left" if side == "Right" else "Right", p["balance"])
    root = np.stack((np.zeros(n), rest_root_height() - p["drop"], -p["back"]), axis=-1)
    return local, root


def weighted_reach(targets: Array, weight: Array, side: str) -> Pose:
    """Whole-body poses (N, S), float64, model space, with the fingertip on ``targets``.

    targets: (N, 3) metres, model space (valid, unchecked: a kernel for the recorders).
    weight: (N,) posture weight in [0, 1]: 1 is ``reach_pose``'s full posture, 0 the rest
        posture (the arm alone still reaches the target); reach motions ramp it in time.
    side: "Right" or "Left".
    """
    sk = skeleton()
    n = targets.shape[0]
    s = -1.0 if side == "Right" else 1.0
    p = _posture(targets, weight, side)
    lb = arm(sk, side)
    reach = (lb.lengths[0] + lb.lengths[1]) * _COMFORT
    flex = p["flex"]
    # Lean further forward while the target is beyond a comfortable reach: a few damped
    # fixed-point steps (radians of lean per metre of excess ~ 1 / torso length).
    for _ in range(6):
        local, root = _body(sk, p, flex, side)
        shoulder = kinematics.forward(sk, local, root).positions[:, lb.upper]
        excess = np.linalg.norm(targets - shoulder, axis=-1) - reach
        flex = np.minimum(flex + np.clip(excess / 0.5, 0.0, 0.3), 1.3)
    local, root = _body(sk, p, flex, side)
    hips = local[:, 0]
    shoulder = kinematics.forward(sk, local, root).positions[:, lb.upper]
    swivel = weight * _SWIVEL_RISE * targets[:, 1]
    pole = carried_pole(targets - shoulder, _ARM_REFERENCE, _ARM_BEND,
                        np.array([s, 0.0, 0.0]), swivel)
    goals = [LimbGoal(lb, targets, pole)] + _leg_goals(sk, n, hips)
    return place_limbs(sk, local, root, goals, look=(targets, weight))


def rest_pose() -> Pose:
    """The actor standing at rest: Pose (S,), float64, model space.

    Feet flat with the balls of the feet on y = 0, soft knees, arms hanging with the
    elbows relaxed (0.3 rad), head level, facing +Z.
    """
    sk = skeleton()
    p = _posture(np.zeros((1, 3)), np.zeros(1), "Right")
    local, root = _body(sk, p, p["flex"], "Right")
    _relaxed_arm(local, sk, "Right", np.zeros(1))
    return place_limbs(sk, local, root, _leg_goals(sk, 1, local[:, 0]))[0]


def reach_pose(targets: ArrayLike, side: str = "right") -> Pose:
    """Whole-body reaching poses that put a fingertip on each target.

    targets: (..., 3) metres, model space (actor at the origin facing +Z, Y up).
    side: "right" (the effector "RightHandEnd") or "left" ("LeftHandEnd").
    Returns a Pose with positions (..., S, 3) and orientations (..., S, 4), float64, model
    space. The fingertip is on the target (to ~1e-9 m) whenever the target is within reach
    of the arm after the body's lean (up to ~1.3 rad forward flexion); otherwise it stops
    at the nearest point along the same direction.
    """
    name = _check_side(side)
    arr = np.asarray(targets)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"Expected `targets` to be numeric, got dtype {arr.dtype}")
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"Expected `targets` to have shape (..., 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("Expected `targets` to be finite")
    flat = arr.reshape(-1, 3).astype(np.float64)
    pose = weighted_reach(flat, np.ones(flat.shape[0]), name)
    lead = arr.shape[:-1]
    return Pose(pose.positions.reshape(lead + pose.positions.shape[-2:]),
                pose.orientations.reshape(lead + pose.orientations.shape[-2:]))
