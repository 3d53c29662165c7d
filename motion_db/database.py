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

``paths`` are the runtime path motion types (:class:`~synthesis.composite.PathMotion`:
chalkboard writing, a helix reach) that drive a static pose family along a path. They share
the wire index space with the grid motion types: grid types first, then paths, so path j
has index ``len(motions) + j``. The font of text paths is stored as the named arrays
``font.points`` (P, 2) em, ``font.starts`` (L + 1,), ``font.advances`` (L,) em and the
metadata string ``font.chars``; :meth:`Database.font` rebuilds it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from synthesis.composite import PathMotion
from synthesis.motion import MotionType
from synthesis.paths import Font
from synthesis.skeleton import Skeleton

__all__ = ["ARRAY_DTYPES", "FONT_ARRAYS", "FONT_CHARS", "Database", "font_entries"]

# Where a text path's font lives in a database: named arrays and a metadata string.
FONT_ARRAYS = ("font.points", "font.starts", "font.advances")
FONT_CHARS = "font.chars"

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
    paths: path motion types, names unique among all motion types; each ``base`` indexes a
        static pose family of ``motions`` with 3 parameters. A text path needs the font
        (``FONT_ARRAYS`` and ``FONT_CHARS``).
    """

    skeleton: Skeleton
    motions: tuple[MotionType, ...]
    metadata: dict[str, str] = field(default_factory=dict)
    arrays: dict[str, NDArray[Any]] = field(default_factory=dict)
    extras: dict[str, bytes] = field(default_factory=dict)
    paths: tuple[PathMotion, ...] = ()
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
        paths = tuple(self.paths)
        for j, p in enumerate(paths):
            if not isinstance(p, PathMotion):
                raise TypeError(f"Expected `paths[{j}]` to be a PathMotion, got {type(p)}")
            if p.name in index:
                raise ValueError(f"Motion type names must be unique, repeated: {p.name!r}")
            if p.base >= len(motions):
                raise ValueError(f"Path {p.name!r}: base {p.base} outside the "
                                 f"{len(motions)} motion types")
            b = motions[p.base]
            if b.kind != "pose" or b.params != 3 or not b.effectors:
                raise ValueError(f"Path {p.name!r}: base {b.name!r} must be a static pose "
                                 "family of 3 parameters with an effector")
            index[p.name] = len(motions) + j
        object.__setattr__(self, "motions", motions)
        object.__setattr__(self, "metadata", metadata)
        object.__setattr__(self, "arrays", arrays)
        object.__setattr__(self, "extras", extras)
        object.__setattr__(self, "paths", paths)
        object.__setattr__(self, "_index", index)
        # Fail now, not at the first frame, when the font is missing or inconsistent.
        font = self.font()
        if font is None and any(p.path == "text" for p in paths):
            raise ValueError("A text path needs the font arrays "
                             f"{list(FONT_ARRAYS)} and metadata {FONT_CHARS!r}")

    @property
    def names(self) -> tuple[str, ...]:
        """Motion type names in wire index order: grid types, then paths."""
        return tuple(m.name for m in self.motions) + tuple(p.name for p in self.paths)

    def index(self, name: str) -> int:
        """The wire index of the motion type (grid or path) called ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"No motion type named {name!r}; motion types: {list(self.names)}"
                           ) from None

    def motion(self, name: str) -> MotionType:
        """The grid motion type called ``name`` (KeyError for a path or an unknown name)."""
        i = self.index(name)
        if i >= len(self.motions):
            raise KeyError(f"{name!r} is a path motion type; use path({name!r})")
        return self.motions[i]

    def path(self, name: str) -> PathMotion:
        """The path motion type called ``name`` (KeyError for a grid type or unknown name)."""
        i = self.index(name)
        if i < len(self.motions):
            raise KeyError(f"{name!r} is a grid motion type; use motion({name!r})")
        return self.paths[i - len(self.motions)]

    def font(self) -> Font | None:
        """The alphabet of text paths, or None when the database stores none.

        Rebuilt from ``arrays["font.points"]`` (P, 2) em, ``arrays["font.starts"]``
        (L + 1,), ``arrays["font.advances"]`` (L,) em and ``metadata["font.chars"]``.
        Raises ValueError when only some of them are present or they disagree.
        """
        present = [k in self.arrays for k in FONT_ARRAYS] + [FONT_CHARS in self.metadata]
        if not any(present):
            return None
        if not all(present):
            raise ValueError(f"Incomplete font: need arrays {list(FONT_ARRAYS)} and "
                             f"metadata {FONT_CHARS!r}")
        pts, starts, adv = (self.arrays[k] for k in FONT_ARRAYS)
        return Font(self.metadata[FONT_CHARS], pts.astype(np.float64),
                    starts.astype(np.int64), adv.astype(np.float64))

    def catalogue(self) -> list[dict[str, Any]]:
        """Plain-data description of every motion type, in wire index order (JSON-serialisable).

        Each entry: ``index``, ``name``, ``kind``, ``params`` (one dict per axis: name, unit,
        lo, hi, count, periodic, interpolation, edge), ``samples`` T, ``boundaries``,
        ``durations`` (K pairs ``[min, max]`` seconds over the grid, one per segment; empty
        for a pose), ``effectors`` (segment names) and ``metadata``. Path entries follow
        the grid types with ``kind`` "text" or "helix", their ``params``, ``text_max``
        (UTF-8 bytes of text a spec may carry; 0: none), ``base`` (the driven family's
        name), ``speed`` m/s, ``samples`` 0, empty ``boundaries``/``durations`` and the
        base's ``effectors``.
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
        for j, p in enumerate(self.paths):
            base = self.motions[p.base]
            out.append({
                "index": len(self.motions) + j,
                "name": p.name,
                "kind": p.path,
                "params": [
                    {"name": a.name, "unit": a.unit, "lo": float(a.lo), "hi": float(a.hi),
                     "count": int(a.count), "periodic": bool(a.periodic),
                     "interpolation": a.interpolation, "edge": a.edge}
                    for a in p.axes],
                "text_max": p.text_max,
                "base": base.name,
                "speed": p.speed,
                "samples": 0,
                "boundaries": [],
                "durations": [],
                "effectors": [names[e] for e in base.effectors],
                "metadata": dict(p.metadata),
            })
        return out


def font_entries(font: Font) -> tuple[dict[str, NDArray[Any]], dict[str, str]]:
    """The named arrays and metadata that store ``font`` in a :class:`Database`.

    Returns ``(arrays, metadata)``: points (P, 2) float32 em, starts (L + 1,) int32,
    advances (L,) float32 em, and the characters as one string.
    """
    arrays = {"font.points": font.points.astype(np.float32),
              "font.starts": font.starts.astype(np.int32),
              "font.advances": font.advances.astype(np.float32)}
    return arrays, {FONT_CHARS: font.chars}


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
