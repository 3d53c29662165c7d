"""Shared test configuration: the repository root on sys.path, the mocap data location."""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def mocap_dir() -> Path:
    """Where the real CMU clips live: $MARIONET_MOCAP_DIR, else ../shared/data/mocap."""
    env = os.environ.get("MARIONET_MOCAP_DIR")
    return Path(env) if env else ROOT.parent / "shared" / "data" / "mocap"
