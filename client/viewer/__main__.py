"""``python -m client.viewer URL``: join a world and serve the live viewer."""

from __future__ import annotations

import sys

from .cli import main

__all__: list[str] = []

if __name__ == "__main__":
    sys.exit(main())
