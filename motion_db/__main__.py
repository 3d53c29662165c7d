"""``python -m motion_db``: the ``motion-db`` command (see :mod:`motion_db.cli`)."""

from __future__ import annotations

import sys

from .cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
