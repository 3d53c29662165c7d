"""The skeleton: segment names, parents in depth-first order, rest offsets, limbs.

A segment is a rigid body with an origin (the joint that attaches it to its parent).
Limbs are the implied lines between a segment's origin and its parent's origin; their
lengths are what limb-length enforcement restores after interpolation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Skeleton"]

# Offsets shorter than this (metres) are joints at the same place as their parent
# (e.g. CMU's hip "LHipJoint" children); they imply no limb.
_MIN_LIMB = 1e-6


def _readonly(a: NDArray[np.generic]) -> NDArray[np.generic]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A frozen articulated figure.

    names: S segment names, unique.
    parents: (S,) int, ``parents[0] == -1`` and ``parents[i] < i`` (depth-first order).
    offsets: (S, 3) metres, each segment's rest origin relative to its parent's origin, in
        the parent's frame (the root's offset is its rest position in model space).
    """

    names: tuple[str, ...]
    parents: NDArray[np.intp]
    offsets: NDArray[np.float64]
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __init__(self, names: tuple[str, ...] | list[str], parents: ArrayLike,
                 offsets: ArrayLike) -> None:
        names = tuple(str(n) for n in names)
        par = np.asarray(parents, dtype=np.intp)
        off = np.asarray(offsets, dtype=np.float64)
        s = len(names)
        if s == 0:
            raise ValueError("A skeleton needs at least one segment")
        if len(set(names)) != s:
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"Segment names must be unique, repeated: {dup}")
        if par.shape != (s,):
            raise ValueError(f"Expected `parents` to have shape ({s},), got {par.shape}")
        if off.shape != (s, 3):
            raise ValueError(f"Expected `offsets` to have shape ({s}, 3), got {off.shape}")
        if par[0] != -1 or np.any(par[1:] < 0) or np.any(par[1:] >= np.arange(1, s)):
            raise ValueError("`parents` must be depth-first: parents[0] == -1, 0 <= parents[i] < i")
        if not np.all(np.isfinite(off)):
            raise ValueError("Expected `offsets` to be finite")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", _readonly(par))
        object.__setattr__(self, "offsets", _readonly(off))
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})

    @property
    def size(self) -> int:
        """Number of segments S."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the segment called ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"No segment named {name!r}; segments: {list(self.names)}") from None

    @property
    def lengths(self) -> NDArray[np.float64]:
        """(S,) metres: rest distance of each segment's origin from its parent's (0 for root)."""
        lengths: NDArray[np.float64] = np.linalg.norm(self.offsets, axis=-1)
        lengths[0] = 0.0
        return lengths

    @property
    def limbs(self) -> NDArray[np.intp]:
        """(L,) indices of the segments whose origin is a limb's distal end (in depth-first order)."""
        return np.flatnonzero(self.lengths > _MIN_LIMB)

    def children(self, i: int) -> tuple[int, ...]:
        """Indices of the direct children of segment ``i``."""
        return tuple(int(c) for c in np.flatnonzero(self.parents == i))

    def chain(self, i: int) -> tuple[int, ...]:
        """Indices from the root down to segment ``i`` inclusive."""
        out = [i]
        while self.parents[out[-1]] >= 0:
            out.append(int(self.parents[out[-1]]))
        return tuple(reversed(out))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Skeleton):
            return NotImplemented
        return (self.names == other.names and np.array_equal(self.parents, other.parents)
                and np.array_equal(self.offsets, other.offsets))

    def __hash__(self) -> int:
        # + 0.0 turns -0.0 into 0.0, so equal skeletons (== compares values) hash equal.
        return hash((self.names, self.parents.tobytes(), (self.offsets + 0.0).tobytes()))
