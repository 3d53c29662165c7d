"""A small synthetic motion database for networked tests: fast to build, every motion kind.

The skeleton is a 6-segment arm-and-leg figure; each motion type's examples are smooth
functions of the grid parameters, so synthesized poses vary visibly with params and time.
"""

from __future__ import annotations

import functools

import numpy as np

from motion_db import Database, dumps
from synthesis import quaternion as Q
from synthesis.grid import Axis, Grid
from synthesis.motion import MotionType
from synthesis.skeleton import Skeleton

SKELETON = Skeleton(
    ["Hips", "Chest", "Shoulder", "Elbow", "Hand", "Knee"],
    [-1, 0, 1, 2, 3, 0],
    [[0, 1.0, 0], [0, 0.3, 0], [0.2, 0.2, 0], [0.3, 0, 0], [0.25, 0, 0], [0.1, -0.5, 0]],
)


def _field(nodes: np.ndarray, phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (..., T, S, 3) and orientations (..., T, S, 4) as smooth functions."""
    s = SKELETON.size
    base = np.cumsum(SKELETON.offsets, axis=0)
    k = nodes.sum(axis=-1)[..., None, None, None]
    wobble = 0.05 * np.sin(phase[:, None, None] + np.arange(s)[:, None] + k)
    pos = base + wobble + 0.02 * nodes[..., None, None, :1]
    angle = 0.3 * np.sin(phase[:, None] + np.arange(s)) + 0.2 * nodes.sum(axis=-1)[..., None, None]
    axis = np.array([0.0, 0.0, 1.0])
    ori = Q.from_axis_angle(np.broadcast_to(axis, angle.shape + (3,)), angle)
    return pos.astype(np.float32), ori.astype(np.float32)


def _motion(name: str, kind: str, axes: tuple[Axis, ...], samples: int,
            boundaries: tuple[int, ...], durations: float | tuple[float, ...]) -> MotionType:
    grid = Grid(axes)
    nodes = grid.nodes()
    if kind == "cyclic":
        phase = 2 * np.pi * np.arange(samples) / samples
    else:
        phase = np.linspace(0.0, np.pi, samples)
    pos, ori = _field(nodes, phase)
    k = {"pose": 0, "cyclic": 1}.get(kind, len(boundaries) - 1)
    dur = np.broadcast_to(np.asarray(durations, dtype=np.float32), grid.shape + (k,))
    dur = dur * (1.0 + 0.05 * nodes[..., :1])
    disp = np.zeros(grid.shape + (3,), dtype=np.float32)
    if kind == "cyclic":
        disp[..., 2] = 1.2 + 0.1 * nodes[..., 0]
        # The figure travels steadily through the cycle, so the wrap is no jump.
        travel = disp[..., None, None, :] * (np.arange(samples) / samples)[:, None, None]
        pos = pos + travel.astype(np.float32)
    return MotionType(name, kind, grid, pos, ori, dur, boundaries, disp,  # type: ignore[arg-type]
                      effectors=(4,), metadata={"source": "tests/worlds.py"})


def tiny_database() -> Database:
    """A Database with a pose family, a cyclic and a segmented motion type."""
    hand = _motion("hand", "pose", (
        Axis("x", -0.3, 0.3, 3, unit="m"), Axis("y", 0.8, 1.6, 3, unit="m"),
        Axis("z", 0.2, 0.6, 2, unit="m", edge="error")), 1, (0,), ())
    walk = _motion("walk", "cyclic", (Axis("slope", -10.0, 10.0, 5, unit="deg"),), 16,
                   (0, 16), (1.0,))
    pedal = _motion("pedal", "pose", (
        Axis("x", -0.1, 0.1, 2, unit="m"), Axis("r", 0.1, 0.2, 2, unit="m"),
        Axis("angle", 0.0, 2 * np.pi, 8, periodic=True, unit="rad")), 1, (0,), ())
    reach = _motion("reach", "segmented", (
        Axis("x", -0.3, 0.3, 3, unit="m"), Axis("y", 0.8, 1.4, 3, unit="m")), 21,
        (0, 10, 20), (0.6, 0.8))
    return Database(SKELETON, (hand, walk, pedal, reach), metadata={"title": "tests tiny world"})


@functools.cache
def tiny_database_bytes() -> bytes:
    """The archive bytes of ``tiny_database()`` (built once per test session)."""
    return dumps(tiny_database())
