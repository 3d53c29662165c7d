"""Timed hand movements of the actor: reaches to goals and letters written on a board.

Both are a fingertip path in time plus the whole-body reaching posture (``actor_reach``):
the path follows a minimum-jerk profile (zero velocity and acceleration at its ends, as
human point-to-point movements do), and every sample of every take is solved in one
batched call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from synthesis.pose import Pose

from .actor_capture import capture, irregular_times
from .actor_reach import rest_pose, skeleton, weighted_reach
from .actor_skeleton import ACTOR_HAND
from .alphabet import letter_strokes

__all__ = [
    "BOARD_ORIGIN",
    "LETTER_HEIGHT",
    "REACH_DEPTHS",
    "REACH_X",
    "REACH_Y",
    "LetterRecording",
    "ReachRecording",
    "board_to_world",
    "reach_durations",
    "record_alphabet",
    "record_reaches",
]

Array = NDArray[np.floating]

REACH_DEPTHS = (0.30, 0.55)  # metres, z of the two goal planes
REACH_X = (-0.40, -0.10, 0.20)  # metres
REACH_Y = (0.80, 1.15, 1.50)  # metres
BOARD_ORIGIN = (-0.02, 1.12, 0.45)  # metres, model space: where a letter's em (0, 0) is
LETTER_HEIGHT = 0.12  # metres per em
_WRITING_SPEED = 0.3  # metres per second of chalk along the stroke (mean)
_FITTS_W = 0.02  # metres, the goal's tolerance in Fitts' index of difficulty


@dataclass(frozen=True, eq=False)
class ReachRecording:
    """One reach: rest -> goal (contact) -> rest, a two-segment motion.

    goal: (3,) metres, the commanded fingertip goal; params: (3,) the fingertip position
        measured at the contact sample.
    times: (T,) seconds, irregular, 0 and the total duration exactly at the ends.
    poses: Pose (T, S), model space.
    boundaries: (0, contact index, T - 1): the contact sample is the one nearest the
        moment of contact, where the hand is at the goal with ~zero velocity.
    durations: (2,) seconds the actor took out and back (Fitts-like in the distance).
    plane, row, column: indices into REACH_DEPTHS, REACH_Y and REACH_X.
    """

    goal: Array
    params: Array
    times: Array
    poses: Pose
    boundaries: tuple[int, int, int]
    durations: Array
    plane: int
    row: int
    column: int


@dataclass(frozen=True, eq=False)
class LetterRecording:
    """One letter written on the board in one stroke.

    times: (T,) seconds, irregular, 0 at pen down and the stroke's duration at pen up.
    positions: (T, 3) metres, model space, the fingertip measured in each noisy pose.
    path: (T, 3) metres, the commanded fingertip path (on the board plane z = 0.45).
    poses: Pose (T, S).
    origin: (3,) metres, model space, where the letter's em origin was on the board.
    """

    letter: str
    times: Array
    positions: Array
    path: Array
    poses: Pose
    origin: Array


def _min_jerk(s: Array) -> Array:
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def reach_durations(distance: ArrayLike) -> Array:
    """(..., 2) seconds (out, back) for reaches over ``distance (...)`` metres.

    Fitts-like: out = 0.3 + 0.1 log2(1 + d / 2 cm); the return to rest is unhurried,
    1.15 out + 0.05 s.
    """
    d = np.asarray(distance, dtype=np.float64)
    out = 0.3 + 0.1 * np.log2(1.0 + d / _FITTS_W)
    return np.stack((out, 1.15 * out + 0.05), axis=-1)


def record_reaches(seed: int = 0, noise: bool = True) -> tuple[ReachRecording, ...]:
    """Reaches from rest to 2 x 3 x 3 goals (plane z, row y, column x) and back.

    Returns 18 recordings ordered plane-major, then row, then column.
    """
    rng = np.random.default_rng(seed)
    hand = skeleton().index(ACTOR_HAND)
    rest = rest_pose().positions[hand]
    plane, row, col = (a.ravel() for a in np.meshgrid(
        np.arange(len(REACH_DEPTHS)), np.arange(len(REACH_Y)), np.arange(len(REACH_X)),
        indexing="ij"))
    goals = np.stack((np.asarray(REACH_X)[col], np.asarray(REACH_Y)[row],
                      np.asarray(REACH_DEPTHS)[plane]), axis=-1)
    dist = np.linalg.norm(goals - rest, axis=-1)
    durations = reach_durations(dist)
    takes = [irregular_times(rng, float(d.sum())) for d in durations]
    owner = np.concatenate([np.full(t.shape, i) for i, t in enumerate(takes)])
    t = np.concatenate(takes)
    d1, d2 = durations[owner, 0], durations[owner, 1]
    goal = goals[owner]
    out_m = _min_jerk(t / d1)
    back_m = _min_jerk((t - d1) / d2)
    going = t <= d1
    # Hand paths bow up on the way out and forward on the way back, as real ones do.
    bow = dist[owner, None] * np.where(going[:, None], [0.0, 0.08, 0.0], [0.0, -0.03, 0.05])
    m = np.where(going, out_m, 1.0 - back_m)
    bump = np.sin(np.pi * np.where(going, out_m, back_m)) ** 2
    path = rest + m[:, None] * (goal - rest) + bump[:, None] * bow
    poses = capture(weighted_reach(path, m, "Right"), rng, noise)

    out = []
    start = 0
    for i, times in enumerate(takes):
        stop = start + times.shape[0]
        take = poses[start:stop]
        contact = int(np.argmin(np.abs(times - durations[i, 0])))
        out.append(ReachRecording(goals[i], take.positions[contact, hand].copy(), times, take,
                                  (0, contact, times.shape[0] - 1), durations[i],
                                  int(plane[i]), int(row[i]), int(col[i])))
        start = stop
    return tuple(out)


def board_to_world(em: ArrayLike, origin: ArrayLike = BOARD_ORIGIN,
                   height: float = LETTER_HEIGHT) -> Array:
    """Board points (..., 3) metres, model space, of em coordinates ``em (..., 2)``.

    The board is the plane z = origin[2] facing the actor; em x runs to the actor's right
    (-X) and em y up (+Y), ``height`` metres per em.
    """
    e = np.asarray(em, dtype=np.float64)
    if e.ndim == 0 or e.shape[-1] != 2:
        raise ValueError(f"Expected `em` to have shape (..., 2), got {e.shape}")
    o = np.asarray(origin, dtype=np.float64)
    return np.stack((o[0] - height * e[..., 0], o[1] + height * e[..., 1],
                     np.broadcast_to(o[2], e.shape[:-1])), axis=-1)


def _along(stroke: Array, fraction: Array) -> Array:
    """Points (T, 2) at arc-length ``fraction (T,)`` in [0, 1] of a polyline (K, 2)."""
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(stroke, axis=0), axis=-1))))
    s = fraction * arc[-1]
    return np.stack([np.interp(s, arc, stroke[:, k]) for k in range(2)], axis=-1)


def record_alphabet(seed: int = 0, noise: bool = True) -> dict[str, LetterRecording]:
    """The actor writes each letter a-z at ``BOARD_ORIGIN``, one stroke per letter.

    Each stroke takes 0.2 s + its length / 0.3 m/s with a minimum-jerk progress along the
    stroke. Returns recordings keyed by letter, in alphabetical order.
    """
    rng = np.random.default_rng(seed)
    strokes = letter_strokes()
    letters = sorted(strokes)
    origin = np.asarray(BOARD_ORIGIN)
    lengths = [LETTER_HEIGHT * float(np.linalg.norm(np.diff(strokes[c], axis=0), axis=-1).sum())
               for c in letters]
    takes = [irregular_times(rng, 0.2 + n / _WRITING_SPEED) for n in lengths]
    paths = [board_to_world(_along(strokes[c], _min_jerk(t / t[-1])), origin)
             for c, t in zip(letters, takes, strict=True)]
    path = np.concatenate(paths)
    poses = capture(weighted_reach(path, np.ones(path.shape[0]), "Right"), rng, noise)
    hand = skeleton().index(ACTOR_HAND)
    out = {}
    start = 0
    for c, times, p in zip(letters, takes, paths, strict=True):
        stop = start + times.shape[0]
        take = poses[start:stop]
        out[c] = LetterRecording(c, times, take.positions[:, hand].copy(), p, take, origin)
        start = stop
    return out
