"""Fixtures for the motion_db tests: where the real CMU clips live (read-only, never copied).

``mocap_dir``: ``$MARIONET_MOCAP_DIR`` if set, else ``<repo>/../shared/data/mocap``; tests
that take it are skipped, with the path in the reason, when the folder is absent.
``bvh_path``: parametrised over every ``.bvh`` under ``cmu/``, ``cmu_more/`` and
``cmu_slopes/`` there (one skipped case when there are none).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

__all__ = ["MOCAP_FOLDERS", "locate_mocap_dir", "mocap_dir", "pytest_generate_tests"]

REPO = Path(__file__).resolve().parents[2]
MOCAP_FOLDERS = ("cmu", "cmu_more", "cmu_slopes")


def locate_mocap_dir() -> Path:
    """``$MARIONET_MOCAP_DIR``, else ``<repo>/../shared/data/mocap`` (may not exist)."""
    env = os.environ.get("MARIONET_MOCAP_DIR")
    return Path(env) if env else REPO.parent / "shared" / "data" / "mocap"


def _missing_reason(root: Path) -> str:
    return (f"real mocap clips not found at {root} "
            "(set MARIONET_MOCAP_DIR to the folder holding cmu/, cmu_more/, cmu_slopes/)")


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    """The folder of real clips; skips the test when it is absent."""
    root = locate_mocap_dir()
    if not root.is_dir():
        pytest.skip(_missing_reason(root))
    return root


def _bvh_files(root: Path) -> list[Path]:
    return sorted(p for folder in MOCAP_FOLDERS for p in (root / folder).glob("*.bvh"))


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Parametrise ``bvh_path`` over the real clips, or one skipped case without them."""
    if "bvh_path" not in metafunc.fixturenames:
        return
    root = locate_mocap_dir()
    files = _bvh_files(root) if root.is_dir() else []
    if files:
        metafunc.parametrize("bvh_path", files,
                             ids=[str(p.relative_to(root)) for p in files])
    else:
        metafunc.parametrize("bvh_path", [pytest.param(
            None, marks=pytest.mark.skip(reason=_missing_reason(root)))], ids=["no-clips"])
