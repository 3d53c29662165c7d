"""motion_db: the offline path from raw motion data to a runtime database, and its archive.

Public names are resolved lazily (PEP 562) so that ``python -m motion_db.archive --bench``
does not import ``motion_db.archive`` twice (runpy warns when a package's ``__init__``
has already imported the module it is about to run). Add new exports to ``_EXPORTS``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__all__ = ["ArchiveError", "Database", "MotionDbError", "dumps", "load", "loads", "save"]

_EXPORTS = {
    "ArchiveError": "archive",
    "Database": "database",
    "MotionDbError": "errors",
    "dumps": "archive",
    "load": "archive",
    "loads": "archive",
    "save": "archive",
}

if TYPE_CHECKING:
    from .archive import ArchiveError, dumps, load, loads, save
    from .database import Database
    from .errors import MotionDbError


def __getattr__(name: str) -> Any:
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    return getattr(importlib.import_module(f".{module}", __name__), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
