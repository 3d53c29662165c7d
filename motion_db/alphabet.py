"""A single-stroke alphabet (a-z), like Palm's Graffiti, for the chalkboard demo.

Each letter is one continuous pen stroke in a unit em box: x to the right, y up, baseline
y = 0, cap height y = 1, x from 0 to the letter's width. Letters are written as capitals
(single strokes need Graffiti's shapes: "a" is an A without its bar, "t" retraces its bar,
"k" and "x" retrace a diagonal). Strokes are built from straight pieces and elliptic arcs
and resampled so consecutive points are at most ``MAX_STEP`` em apart.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["MAX_STEP", "SPACE_ADVANCE", "advance", "letter_strokes"]

Array = NDArray[np.floating]

MAX_STEP = 0.04  # em, largest distance between consecutive stroke points
SPACE_ADVANCE = 0.6  # em, the width of " "
_GAP = 0.25  # em between one letter's right edge and the next letter's origin

Piece = list[tuple[float, float]]


def _arc(cx: float, cy: float, rx: float, ry: float, a0: float, a1: float) -> Piece:
    """Points of an elliptic arc from angle a0 to a1 degrees (sign of a1 - a0 = direction)."""
    a = np.deg2rad(np.linspace(a0, a1, max(int(abs(a1 - a0) / 10.0), 2) + 1))
    return [(cx + rx * float(np.cos(t)), cy + ry * float(np.sin(t))) for t in a]


def _spec() -> dict[str, Piece]:
    o = _arc(0.4, 0.5, 0.4, 0.5, 90.0, 450.0)
    return {
        "a": [(0, 0), (0.35, 1), (0.7, 0)],
        "b": [(0, 0), (0, 1)] + _arc(0, 0.75, 0.4, 0.25, 90, -90) + _arc(0, 0.25, 0.45, 0.25, 90, -90),
        "c": _arc(0.4, 0.5, 0.4, 0.5, 45, 315),
        "d": [(0, 0), (0, 1)] + _arc(0, 0.5, 0.6, 0.5, 90, -90),
        "e": _arc(0.35, 0.75, 0.35, 0.25, 30, 270) + _arc(0.35, 0.25, 0.35, 0.25, 90, 330),
        "f": [(0.6, 1), (0, 1), (0, 0)],
        "g": _arc(0.4, 0.5, 0.4, 0.5, 45, 360) + [(0.45, 0.5)],
        "h": [(0, 1), (0, 0), (0, 0.35)] + _arc(0.3, 0.35, 0.3, 0.3, 180, 0) + [(0.6, 0)],
        "i": [(0.1, 1), (0.1, 0)],
        "j": [(0.6, 1), (0.6, 0.3)] + _arc(0.3, 0.3, 0.3, 0.3, 0, -180),
        "k": [(0, 1), (0, 0), (0, 0.4), (0.6, 1), (0.12, 0.52), (0.6, 0)],
        "l": [(0, 1), (0, 0), (0.6, 0)],
        "m": [(0, 0), (0, 1), (0.4, 0.35), (0.8, 1), (0.8, 0)],
        "n": [(0, 0), (0, 1), (0.65, 0), (0.65, 1)],
        "o": o,
        "p": [(0, 0), (0, 1)] + _arc(0, 0.75, 0.45, 0.25, 90, -90),
        "q": _arc(0.4, 0.55, 0.4, 0.45, -60, 300) + [(0.85, 0)],
        "r": [(0, 0), (0, 1)] + _arc(0, 0.75, 0.45, 0.25, 90, -90) + [(0.55, 0)],
        "s": _arc(0.35, 0.75, 0.35, 0.25, 20, 270) + _arc(0.35, 0.25, 0.35, 0.25, 90, -160),
        "t": [(0, 1), (0.7, 1), (0.35, 1), (0.35, 0)],
        "u": [(0, 1), (0, 0.3)] + _arc(0.3, 0.3, 0.3, 0.3, 180, 360) + [(0.6, 1)],
        "v": [(0, 1), (0.35, 0), (0.7, 1)],
        "w": [(0, 1), (0.2, 0), (0.45, 0.7), (0.7, 0), (0.9, 1)],
        "x": [(0, 1), (0.7, 0), (0.35, 0.5), (0.7, 1), (0, 0)],
        "y": [(0, 1), (0.35, 0.5), (0.7, 1), (0.35, 0.5), (0.35, 0)],
        "z": [(0, 1), (0.7, 1), (0, 0), (0.7, 0)],
    }


def _densify(points: Array) -> Array:
    """Insert points on every piece longer than ``MAX_STEP`` (corners are kept)."""
    out = [points[:1]]
    for a, b in itertools.pairwise(points):
        k = max(int(np.ceil(np.linalg.norm(b - a) / MAX_STEP)), 1)
        u = np.arange(1, k + 1)[:, None] / k
        out.append(a + u * (b - a))
    return np.concatenate(out)


@lru_cache(maxsize=1)
def _strokes() -> dict[str, Array]:
    out = {}
    for letter, piece in _spec().items():
        pts = np.asarray(piece, dtype=np.float64)
        # Arcs joined to lines repeat their junction point; a stroke never stands still.
        keep = np.concatenate(([True], np.linalg.norm(np.diff(pts, axis=0), axis=-1) > 1e-9))
        dense = _densify(pts[keep])
        dense.setflags(write=False)
        out[letter] = dense
    return out


def letter_strokes() -> dict[str, Array]:
    """The 26 letters "a".."z": each a stroke (K, 2) in em units (x right, y up).

    Arrays are read-only; the dict is new on every call.
    """
    return dict(_strokes())


def advance(letter: str) -> float:
    """Horizontal advance (em) after writing ``letter`` (a-z, either case, or " ")."""
    if not isinstance(letter, str) or len(letter) != 1:
        raise ValueError(f"Expected `letter` to be one character, got {letter!r}")
    if letter == " ":
        return SPACE_ADVANCE
    stroke = _strokes().get(letter.lower())
    if stroke is None:
        raise ValueError(f"No stroke for {letter!r}; the alphabet has a-z and ' '")
    return float(stroke[:, 0].max()) + _GAP
