"""The dependency rules of DESIGN.md, enforced on the source tree by reading every import."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"synthesis", "motion_db", "protocol", "server", "client"}

# package -> packages of ours it may import (besides itself)
ALLOWED_OURS: dict[str, set[str]] = {
    "synthesis": set(),
    "motion_db": {"synthesis"},
    "protocol": set(),
    "server": {"protocol", "motion_db"},
    "client": {"protocol", "motion_db", "synthesis"},
}
# package -> third-party or stdlib top-level modules it must never import
FORBIDDEN: dict[str, set[str]] = {
    "synthesis": {"pydantic", "msgpack", "websockets", "asyncio", "logging", "socket"},
    "motion_db": {"websockets", "asyncio"},
    "protocol": {"asyncio", "websockets", "socket"},
    "server": set(),
    "client": set(),
}


def imported_modules(source: str, package: str) -> set[str]:
    """Top-level names of every module ``source`` imports (relative imports resolved to ``package``)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                names.add(package)
            elif node.module:
                names.add(node.module.split(".")[0])
    return names


def violations(package: str, source: str) -> set[str]:
    """Imports in ``source`` (a file of ``package``) that break the rules."""
    found = imported_modules(source, package)
    ours = (found & OURS) - {package} - ALLOWED_OURS[package]
    return ours | (found & FORBIDDEN[package])


def package_files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", sorted(OURS))
def test_package_respects_dependency_rules(package: str) -> None:
    files = package_files(package)
    assert files, f"package {package} has no Python files"
    bad = {
        str(path.relative_to(ROOT)): sorted(v)
        for path in files
        if (v := violations(package, path.read_text(encoding="utf-8")))
    }
    assert not bad, f"forbidden imports: {bad}"


def test_checker_catches_violations() -> None:
    assert violations("synthesis", "import pydantic\nfrom motion_db import x\n") == {
        "pydantic", "motion_db"}
    assert violations("protocol", "from server.app import run\nimport asyncio\n") == {
        "server", "asyncio"}
    assert violations("server", "import client\n") == {"client"}
    assert violations("client", "from server import hub\n") == {"server"}
    assert violations("server", "from synthesis import frame\n") == {"synthesis"}
    assert violations("client", "from . import cache\nimport synthesis\n") == set()
