"""The procedural demo actor: the "motion capture" behind marionet's built-in database.

An actor of our own (1.75 m, 24 segments, facing +Z at the origin, Y up, metres, radians)
performs the paper's demonstrations and is "captured": whole-body analytic poses built as
local rotations + root position through ``synthesis.kinematics.forward``, then per-segment
capture noise (~2 mm, ~0.3 deg; seeded, deterministic) and irregular sampling, so the
examples are scattered and the builder's resampling has real work to do.

Recordings (plain frozen data, float64 arrays, model space):

- :func:`record_hand_planes` - hand placement: lines of hand positions in 4 depth planes.
- :func:`record_pedaling` - both feet on rings around a pedal axis (cylindrical params).
- :func:`record_walks` - one walk cycle per ground slope, irregular times.
- :func:`record_reaches` - rest -> goal -> rest to 2 planes of 9 goals (segmented).
- :func:`record_alphabet` - single-stroke letters written on a board.

Every recorder takes ``seed`` and ``noise`` (False gives the exact rigid poses with the
same sampling). :func:`record_demo` makes all of them at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from synthesis import quaternion as quat
from synthesis.pose import Pose

from .actor_capture import capture
from .actor_ik import LimbGoal, place_limbs
from .actor_moves import (
    BOARD_ORIGIN,
    LETTER_HEIGHT,
    LetterRecording,
    ReachRecording,
    board_to_world,
    record_alphabet,
    record_reaches,
)
from .actor_reach import reach_pose, rest_pose, skeleton
from .actor_skeleton import (
    ACTOR_FOOT,
    ACTOR_HAND,
    ACTOR_HEAD,
    ACTOR_HEIGHT,
    ACTOR_LEFT_FOOT,
    ACTOR_LEFT_HAND,
    actor_skeleton,
    ankle_to_ball,
    arm,
    euler_yxz,
    leg,
    rot,
)
from .actor_walk import WalkRecording, record_walks
from .alphabet import advance, letter_strokes

__all__ = [
    "ACTOR_FOOT",
    "ACTOR_HAND",
    "ACTOR_HEAD",
    "ACTOR_HEIGHT",
    "ACTOR_LEFT_FOOT",
    "ACTOR_LEFT_HAND",
    "BOARD_ORIGIN",
    "HAND_DEPTHS",
    "HAND_HEIGHTS",
    "LETTER_HEIGHT",
    "PEDAL_AXIS",
    "PEDAL_RADII",
    "PEDAL_ROWS",
    "DemoRecordings",
    "HandRecording",
    "LetterRecording",
    "PedalRecording",
    "ReachRecording",
    "WalkRecording",
    "actor_skeleton",
    "advance",
    "board_to_world",
    "letter_strokes",
    "reach_pose",
    "record_alphabet",
    "record_demo",
    "record_hand_planes",
    "record_pedaling",
    "record_reaches",
    "record_walks",
    "rest_pose",
]

Array = NDArray[np.floating]

HAND_DEPTHS = (0.25, 0.35, 0.45, 0.55)  # metres, z of the four hand planes
HAND_HEIGHTS = (0.6, 0.85, 1.1, 1.35, 1.6)  # metres, y of the five lines in each plane
# Lines overshoot the nominal x range [-0.3, 0.4] a little so a grid over it is covered.
_HAND_X = (-0.33, 0.43)
_LINE_SAMPLES = 10

PEDAL_AXIS = (0.25, 0.38)  # (y, z) metres of the pedal axis, which runs along X
PEDAL_ROWS = (-0.16, -0.11, -0.06)  # metres, x of the right foot's pedal plane
PEDAL_RADII = (0.12, 0.17, 0.22)  # metres
_PEDAL_STEPS = 8
_SADDLE = (0.0, 0.90, -0.05)  # metres, where the Hips sit
_GRIPS = ((0.22, 1.0, 0.55), (-0.22, 1.0, 0.55))  # left, right handlebar grips


@dataclass(frozen=True, eq=False)
class HandRecording:
    """Hand placement: the right fingertip traced along horizontal lines in 4 planes.

    params: (M, 3) metres, model space, the fingertip position *measured* in each noisy
        pose (as the paper read parameters from the data).
    targets: (M, 3) metres, the commanded fingertip positions.
    poses: Pose (M, S), static poses (no timing).
    plane: (M,) int, index into ``depths`` (z); line: (M,) int, index into ``heights`` (y).
        Samples are ordered by plane, then line, then increasing x, with irregular x steps.
    depths: (4,) metres; heights: (5,) metres.
    """

    params: Array
    targets: Array
    poses: Pose
    plane: NDArray[np.intp]
    line: NDArray[np.intp]
    depths: Array
    heights: Array


@dataclass(frozen=True, eq=False)
class PedalRecording:
    """Pedaling: both feet on concentric rings around the pedal axis (along X).

    params: (M, 3) measured (x metres, r metres, angle radians in [0, 2 pi)) of the right
        foot's ball (ToeBase) about the axis at ``axis``; angle 0 = crank straight up,
        pi / 2 = forward (+Z): position = (x, y_a + r cos angle, z_a + r sin angle).
    left: (M, 3) the same measured for the left foot (x mirrored, angle + pi).
    poses: Pose (M, S).
    row: (M,) int into ``rows`` (x), ring: (M,) int into ``radii``, step: (M,) int, the
        angular sample on the ring (8 per ring, angles jittered around 2 pi step / 8).
    axis: (2,) metres, (y, z) of the pedal axis; rows (3,), radii (3,) metres.
    """

    params: Array
    left: Array
    poses: Pose
    row: NDArray[np.intp]
    ring: NDArray[np.intp]
    step: NDArray[np.intp]
    axis: Array
    rows: Array
    radii: Array


@dataclass(frozen=True, eq=False)
class DemoRecordings:
    """Everything the actor records for the built-in demo database."""

    hand: HandRecording
    pedaling: PedalRecording
    walks: tuple[WalkRecording, ...]
    reaches: tuple[ReachRecording, ...]
    alphabet: dict[str, LetterRecording]


def record_hand_planes(seed: int = 0, noise: bool = True) -> HandRecording:
    """The right hand traces 5 horizontal lines in each of 4 vertical planes.

    Planes at z in ``HAND_DEPTHS``, lines at y in ``HAND_HEIGHTS``; each line sweeps x from
    -0.33 to 0.43 m with 10 samples at jittered positions (ends fixed). M = 200.
    """
    rng = np.random.default_rng(seed)
    n_p, n_l, n_s = len(HAND_DEPTHS), len(HAND_HEIGHTS), _LINE_SAMPLES
    u = np.linspace(0.0, 1.0, n_s)
    step = 1.0 / (n_s - 1)
    jitter = rng.uniform(-0.35 * step, 0.35 * step, (n_p, n_l, n_s))
    jitter[..., [0, -1]] = 0.0
    x = _HAND_X[0] + (_HAND_X[1] - _HAND_X[0]) * (u + jitter)
    plane, line, _ = np.meshgrid(np.arange(n_p), np.arange(n_l), np.arange(n_s), indexing="ij")
    targets = np.stack((x, np.asarray(HAND_HEIGHTS)[line], np.asarray(HAND_DEPTHS)[plane]),
                       axis=-1).reshape(-1, 3)
    poses = capture(reach_pose(targets), rng, noise)
    hand = skeleton().index(ACTOR_HAND)
    return HandRecording(poses.positions[:, hand].copy(), targets, poses, plane.ravel(),
                         line.ravel(), np.array(HAND_DEPTHS), np.array(HAND_HEIGHTS))


def _cylindrical(points: Array, axis: Array) -> Array:
    """(x, r, angle in [0, 2 pi)) of points (M, 3) about the X-parallel axis at (y, z)."""
    dy, dz = points[:, 1] - axis[0], points[:, 2] - axis[1]
    angle = np.mod(np.arctan2(dz, dy), 2.0 * np.pi)
    return np.stack((points[:, 0], np.hypot(dy, dz), angle), axis=-1)


def _pedal_poses(balls: Array, angle: Array) -> Pose:
    """Seated poses with the balls of the feet on ``balls (M, 2, 3)`` (left, right)."""
    sk = skeleton()
    m = balls.shape[0]
    local = quat.identity((m, sk.size))
    local[:, 0] = euler_yxz(0.0, 0.35, 0.03 * np.sin(angle))  # pelvis rocks with the push
    local[:, sk.index("Spine")] = euler_yxz(0.0, 0.2, 0.0)
    local[:, sk.index("Spine1")] = euler_yxz(0.0, 0.15, 0.0)
    root = np.broadcast_to(np.array(_SADDLE), (m, 3))
    # Ankling: the toes point down most on the way down.
    pitch = np.stack((0.3 + 0.15 * np.cos(angle + np.pi), 0.3 + 0.15 * np.cos(angle)), axis=-1)
    goals = []
    for k, side in enumerate(("Left", "Right")):
        lb = leg(sk, side)
        foot = rot(0, pitch[:, k])
        ankle = balls[:, k] - quat.rotate(foot, ankle_to_ball())
        pole = np.broadcast_to(np.array([0.1 * lb.sign, 0.4, 1.0]), (m, 3))
        goals.append(LimbGoal(lb, ankle, pole, foot))
        hand = arm(sk, side)
        grip = np.broadcast_to(np.array(_GRIPS[k]), (m, 3))
        goals.append(LimbGoal(hand, grip, np.broadcast_to(
            np.array([0.6 * hand.sign, -0.3, -0.5]), (m, 3))))
    ahead = np.broadcast_to(np.array([0.0, 1.2, 4.0]), (m, 3))
    return place_limbs(sk, local, root, goals, look=(ahead, np.ones(m)))


def record_pedaling(seed: int = 0, noise: bool = True) -> PedalRecording:
    """Seated pedaling poses: 3 rows x 3 rings x 8 angles, both feet pi apart. M = 72.

    The right foot's ball is on the ring of radius ``PEDAL_RADII[ring]`` in the plane
    x = ``PEDAL_ROWS[row]``, at angle 2 pi step / 8 plus up to +-0.06 rad of jitter; the
    left foot on the mirrored ring (x negated) half a turn away.
    """
    rng = np.random.default_rng(seed)
    rows, radii = np.asarray(PEDAL_ROWS), np.asarray(PEDAL_RADII)
    row, ring, step = (a.ravel() for a in np.meshgrid(
        np.arange(rows.size), np.arange(radii.size), np.arange(_PEDAL_STEPS), indexing="ij"))
    angle = 2.0 * np.pi * step / _PEDAL_STEPS + rng.uniform(-0.06, 0.06, step.shape)
    axis = np.asarray(PEDAL_AXIS)
    r = radii[ring]
    right = np.stack((rows[row], axis[0] + r * np.cos(angle), axis[1] + r * np.sin(angle)), -1)
    left = np.stack((-rows[row], axis[0] - r * np.cos(angle), axis[1] - r * np.sin(angle)), -1)
    poses = capture(_pedal_poses(np.stack((left, right), axis=1), angle), rng, noise)
    sk = skeleton()
    measured_r = _cylindrical(poses.positions[:, sk.index(ACTOR_FOOT)], axis)
    measured_l = _cylindrical(poses.positions[:, sk.index(ACTOR_LEFT_FOOT)], axis)
    return PedalRecording(measured_r, measured_l, poses, row, ring, step, axis, rows, radii)


def record_demo(seed: int = 0, noise: bool = True) -> DemoRecordings:
    """All the demo recordings, each with its own generator derived from ``seed``."""
    seeds = np.random.SeedSequence(seed).generate_state(5)
    return DemoRecordings(
        hand=record_hand_planes(int(seeds[0]), noise),
        pedaling=record_pedaling(int(seeds[1]), noise),
        walks=record_walks(seed=int(seeds[2]), noise=noise),
        reaches=record_reaches(int(seeds[3]), noise),
        alphabet=record_alphabet(int(seeds[4]), noise),
    )
