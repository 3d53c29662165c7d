"""What a capture session does to the actor's perfect poses: marker noise, irregular clocks.

Real optical capture reconstructs each segment on its own, so every segment origin and
orientation carries independent jitter (here ~2 mm RMS in position and ~0.3 deg RMS in
rotation, Gaussian, from a seeded generator) and the limbs are rigid only to within that
noise. The capture clock is nominally 120 Hz but each frame's time stamp jitters and a few
frames drop out, so recordings are never on a uniform time base.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from synthesis import quaternion as quat
from synthesis.pose import Pose

__all__ = ["POSITION_NOISE", "RATE", "ROTATION_NOISE", "capture", "irregular_times"]

Array = NDArray[np.floating]

POSITION_NOISE = 0.002  # metres, RMS of the 3-D position error per segment
ROTATION_NOISE = np.deg2rad(0.3)  # radians, RMS rotation error per segment
RATE = 120.0  # Hz, nominal capture rate

_JITTER = 0.3  # time stamps move by up to this fraction of a frame
_DROP = 0.03  # fraction of interior frames lost


def capture(pose: Pose, rng: np.random.Generator, noise: bool = True) -> Pose:
    """A noisy capture of exact poses.

    pose: positions (..., S, 3) metres, orientations (..., S, 4), model space.
    rng: the session's generator (consumed even when ``noise`` is False, so switching
        noise off changes nothing else in a recording).
    Returns a new Pose, float64: positions plus N(0, (2 mm)^2 / 3) per axis, orientations
    times a random rotation of RMS angle 0.3 deg; orientations made continuous along the
    first axis (time) so consecutive samples never flip sign.
    """
    shape = pose.positions.shape
    dp = rng.normal(0.0, POSITION_NOISE / np.sqrt(3.0), shape)
    dr = rng.normal(0.0, ROTATION_NOISE / np.sqrt(3.0), shape)
    pos: Array = np.asarray(pose.positions, dtype=np.float64)
    ori: Array = np.asarray(pose.orientations, dtype=np.float64)
    if noise:
        pos = pos + dp
        ori = quat.normalize(quat.multiply(quat.from_rotvec(dr), ori))
    if ori.ndim > 2 and ori.shape[0] > 1:
        ori = quat.make_continuous(ori, axis=0)
    return Pose(pos, ori)


def irregular_times(rng: np.random.Generator, duration: float,
                    start_exact: bool = True, end_exact: bool = True) -> Array:
    """Capture time stamps over ``[0, duration]`` seconds: (T,), strictly increasing.

    Frames at nominally ``i / RATE``, each shifted by up to 30 % of a frame, about 3 % of
    the interior frames dropped. ``start_exact`` / ``end_exact`` pin the first / last stamp
    to 0 / ``duration`` (a take trimmed at a known event), otherwise they jitter too.
    """
    n = int(np.ceil(duration * RATE)) + 1
    t = (np.arange(n) + rng.uniform(-_JITTER, _JITTER, n)) / RATE
    keep = rng.random(n) >= _DROP
    keep[[0, -1]] = True
    t = np.clip(t[keep], 0.0, duration)
    if start_exact:
        t[0] = 0.0
    if end_exact:
        t[-1] = duration
    # Jitter below half a frame keeps the order; clipping may tie the ends, so drop ties.
    return t[np.concatenate(([True], np.diff(t) > 1e-6))]
