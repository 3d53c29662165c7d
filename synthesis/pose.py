"""The hybrid pose of the paper: absolute segment origins and absolute orientations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Pose"]


@dataclass(frozen=True, eq=False)
class Pose:
    """One pose or a batch of poses in model space.

    positions: (..., S, 3) metres, each segment's origin.
    orientations: (..., S, 4) unit quaternions (x, y, z, w), each segment's absolute rotation.
    A motion is a Pose whose leading dimension is time: (T, S, 3) and (T, S, 4).
    """

    positions: NDArray[np.floating]
    orientations: NDArray[np.floating]

    def __init__(self, positions: ArrayLike, orientations: ArrayLike) -> None:
        p = np.asarray(positions)
        q = np.asarray(orientations)
        if p.ndim < 2 or p.shape[-1] != 3:
            raise ValueError(f"Expected `positions` to have shape (..., S, 3), got {p.shape}")
        if q.shape[:-1] != p.shape[:-1] or q.shape[-1] != 4:
            raise ValueError(
                f"Expected `orientations` to have shape {p.shape[:-1] + (4,)}, got {q.shape}")
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "orientations", q)

    @property
    def shape(self) -> tuple[int, ...]:
        """Leading batch shape (everything before S)."""
        return tuple(self.positions.shape[:-2])

    @property
    def segments(self) -> int:
        """Number of segments S."""
        return int(self.positions.shape[-2])

    def __getitem__(self, index: object) -> Pose:
        """Index the leading (batch or time) dimensions."""
        return Pose(self.positions[index], self.orientations[index])  # type: ignore[call-overload]

    def astype(self, dtype: type) -> Pose:
        """The same pose in another float dtype."""
        return Pose(self.positions.astype(dtype), self.orientations.astype(dtype))

    def allclose(self, other: Pose, atol: float = 1e-6) -> bool:
        """Same positions within ``atol`` metres and same rotations (up to quaternion sign)."""
        if self.positions.shape != other.positions.shape:
            return False
        dots = np.abs(np.sum(self.orientations * other.orientations, axis=-1))
        return bool(np.allclose(self.positions, other.positions, atol=atol)
                    and np.all(dots > 1.0 - atol))
