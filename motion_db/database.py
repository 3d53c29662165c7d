"""The runtime motion database: one skeleton, its motion types, and named extra data.

A :class:`Database` is what a server ships once and every client synthesises from. It is
frozen: the motion types are frozen float32 grids, the named ``arrays`` are read-only
copies, and the ``metadata``/``extras`` dicts are private copies. ``catalogue()`` gives the
plain-data description (ints, floats, strings, lists, dicts) the server uses to validate
motion specs without touching the grids.

``arrays`` and ``extras`` are for data that is not a grid of examples, which composite motion
types of the networked layer need (e.g. the captured alphabet of letter strokes behind
chalkboard writing, or helix path control points): numeric arrays by name, and opaque byte
strings by name (a small JSON document, say). The archive stores both verbatim.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from synthesis.motion import MotionType
from synthesis.skeleton import Skeleton

__all__ = ["ARRAY_DTYPES", "Database"]

# The dtypes a named extra array may have: fixed-size numbers that every platform reads the
# same way once stored little-endian (no objects, strings, datetimes or structured records).
ARRAY_DTYPES: frozenset[str] = frozenset(
    {"b1", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "f2", "f4", "f8"})


def _dtype_code(dtype: np.dtype[Any]) -> str:
    return f"{dtype.kind}{dtype.itemsize}"


def _frozen_array(name: str, value: object) -> NDArray[Any]:
    arr = np.asarray(value)
    if _dtype_code(arr.dtype) not in ARRAY_DTYPES:
        raise ValueError(
            f"Expected array {name!r} to have a numeric or bool dtype, got {arr.dtype}")
    # Native byte order, contiguous, owned, read-only.
    arr = np.array(arr, dtype=arr.dtype.newbyteorder("="), order="C", copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Database:
    """A frozen motion database.

    skeleton: the figure every motion type animates (S segments).
    motions: motion types with unique names; ``index(name)`` is the small integer a motion
        spec carries on the wire, so the order is part of the database.
    metadata: free-form strings (title, source, build settings).
    arrays: named numeric arrays (any shape, dtypes in ``ARRAY_DTYPES``), read-only.
    extras: named opaque byte strings.
    """

    skeleton: Skeleton
    motions: tuple[MotionType, ...]
    metadata: dict[str, str] = field(default_factory=dict)
    arrays: dict[str, NDArray[Any]] = field(default_factory=dict)
    extras: dict[str, bytes] = field(default_factory=dict)
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.skeleton, Skeleton):
            raise TypeError(f"Expected `skeleton` to be a Skeleton, got {type(self.skeleton)}")
        motions = tuple(self.motions)
        index: dict[str, int] = {}
        for i, m in enumerate(motions):
            if not isinstance(m, MotionType):
                raise TypeError(f"Expected `motions[{i}]` to be a MotionType, got {type(m)}")
            if not m.name:
                raise ValueError(f"Motion type {i} has an empty name")
            if m.name in index:
                raise ValueError(f"Motion type names must be unique, repeated: {m.name!r}")
            if m.segments != self.skeleton.size:
                raise ValueError(f"Motion type {m.name!r} has {m.segments} segments, "
                                 f"the skeleton {self.skeleton.size}")
            index[m.name] = i
        metadata = _strings(self.metadata, "metadata")
        arrays = {_name(k, "arrays"): _frozen_array(k, v) for k, v in dict(self.arrays).items()}
        extras: dict[str, bytes] = {}
        for k, v in dict(self.extras).items():
            if not isinstance(v, (bytes, bytearray, memoryview)):
                raise TypeError(f"Expected extras[{k!r}] to be bytes, got {type(v)}")
            extras[_name(k, "extras")] = bytes(v)
        object.__setattr__(self, "motions", motions)
        object.__setattr__(self, "metadata", metadata)
        object.__setattr__(self, "arrays", arrays)
        object.__setattr__(self, "extras", extras)
        object.__setattr__(self, "_index", index)

    @property
    def names(self) -> tuple[str, ...]:
        """Motion type names in index order."""
        return tuple(m.name for m in self.motions)

    def index(self, name: str) -> int:
        """The wire index of the motion type called ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"No motion type named {name!r}; motion types: {list(self.names)}"
                           ) from None

    def motion(self, name: str) -> MotionType:
        """The motion type called ``name``."""
        return self.motions[self.index(name)]

    def catalogue(self) -> list[dict[str, Any]]:
        """Plain-data description of every motion type, in index order (JSON-serialisable).

        Each entry: ``index``, ``name``, ``kind``, ``params`` (one dict per axis: name, unit,
        lo, hi, count, periodic, interpolation, edge), ``samples`` T, ``boundaries``,
        ``durations`` (K pairs ``[min, max]`` seconds over the grid, one per segment; empty
        for a pose), ``effectors`` (segment names) and ``metadata``.
        """
        out: list[dict[str, Any]] = []
        names = self.skeleton.names
        for i, m in enumerate(self.motions):
            k = m.durations.shape[-1]
            durations: list[list[float]] = []
            if k:
                flat = m.durations.reshape(-1, k).astype(np.float64)
                durations = [[float(lo), float(hi)]
                             for lo, hi in zip(flat.min(axis=0), flat.max(axis=0))]
            out.append({
                "index": i,
                "name": m.name,
                "kind": m.kind,
                "params": [
                    {"name": a.name, "unit": a.unit, "lo": float(a.lo), "hi": float(a.hi),
                     "count": int(a.count), "periodic": bool(a.periodic),
                     "interpolation": a.interpolation, "edge": a.edge}
                    for a in m.grid.axes],
                "samples": m.samples,
                "boundaries": list(m.boundaries),
                "durations": durations,
                "effectors": [names[e] for e in m.effectors],
                "metadata": dict(m.metadata),
            })
        return out


def _strings(mapping: object, what: str) -> dict[str, str]:
    out: dict[str, str] = dict(mapping)  # type: ignore[call-overload]
    for k, v in out.items():
        if not isinstance(k, str) or not isinstance(v, str):
            raise TypeError(f"Expected `{what}` to map str to str, got {k!r}: {v!r}")
    return out


def _name(key: object, what: str) -> str:
    if not isinstance(key, str) or not key:
        raise ValueError(f"Expected the keys of `{what}` to be non-empty strings, got {key!r}")
    return key
