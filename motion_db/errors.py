"""The one exception tree of ``motion_db``.

Every error this package raises on bad *data* (a malformed file, an inconsistent clip, an
archive it cannot read) derives from :class:`MotionDbError`, so callers catch one class::

    MotionDbError
     ├── BvhParseError       a BVH text that does not follow the grammar (names the line)
     ├── ClipError           a raw clip whose parts do not agree (shapes, channels, skeleton)
     ├── ArchiveError        (motion_db.archive) an archive that is corrupt or of unknown version
     └── ResampleError       (motion_db.resample) scattered data that cannot fill a grid cell

Each further error lives beside the code that raises it and derives from the root. Programming errors (wrong argument types) stay ``TypeError``
and ``ValueError`` from the public edge, as in numpy.
"""

from __future__ import annotations

__all__ = ["BvhParseError", "ClipError", "MotionDbError"]


class MotionDbError(Exception):
    """Root of every data error raised by ``motion_db``."""


class BvhParseError(MotionDbError):
    """A BVH text that does not follow the grammar.

    line: 1-based line number in the text (CRLF, LF and CR all end a line).
    expected: what the grammar wanted there, e.g. ``"'{'"`` or ``"96 values"``.
    found: what was there instead (``None`` when it adds nothing).
    """

    def __init__(self, line: int, expected: str, found: str | None = None) -> None:
        self.line = line
        self.expected = expected
        self.found = found
        message = f"BVH line {line}: expected {expected}"
        if found is not None:
            message += f", got {found}"
        super().__init__(message)

    def __reduce__(self) -> tuple[type, tuple[int, str, str | None]]:
        # Keep the three fields through pickling (multiprocessing builders).
        return (type(self), (self.line, self.expected, self.found))


class ClipError(MotionDbError):
    """A raw clip whose parts are inconsistent (or do not fit the skeleton or pose given)."""
