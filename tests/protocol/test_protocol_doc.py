"""docs/PROTOCOL.md stays true, and protocol/ keeps its import rules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from protocol import ERROR_CODES, decode_client, decode_server, encode
from protocol._examples import EXAMPLES, hexdump, render, update_doc

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "PROTOCOL.md"
PACKAGE = ROOT / "protocol"


@pytest.fixture(scope="module")
def doc() -> str:
    return DOC.read_text(encoding="utf-8")


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_doc_hex_dump_is_what_the_codec_produces(doc: str, name: str) -> None:
    block = f"<!-- example: {name} -->\n{render(name)}\n<!-- /example -->"
    assert block in doc, (
        f"stale or missing example {name!r}: run python -m protocol._examples --write docs/PROTOCOL.md"
    )


def test_doc_has_no_stale_or_unknown_example(doc: str) -> None:
    unknown: list[str] = []
    assert update_doc(doc, unknown.append) == doc
    assert unknown == []


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_examples_decode_back(name: str) -> None:
    direction, msg = EXAMPLES[name]
    decode = decode_client if direction == "c2s" else decode_server
    data = encode(msg)  # type: ignore[arg-type]
    assert encode(decode(data)) == data


def test_hexdump_format() -> None:
    assert hexdump(bytes(range(17))) == (
        "0000  00 01 02 03 04 05 06 07 08 09 0a 0b 0c 0d 0e 0f\n0010  10"
    )


def test_doc_lists_every_error_code(doc: str) -> None:
    for code in ERROR_CODES:
        assert f"| `{code}` |" in doc


def test_protocol_imports_nothing_of_ours_nor_io() -> None:
    forbidden = {"synthesis", "motion_db", "server", "client", "asyncio", "websockets"}
    for path in PACKAGE.glob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            else:
                continue
            for name in names:
                assert name.split(".")[0] not in forbidden, f"{path.name} imports {name}"


def test_an_empty_example_block_is_filled_without_eating_the_next() -> None:
    text = ("a\n<!-- example: ready -->\n<!-- /example -->\nkept\n"
            "<!-- example: leave -->\nold\n<!-- /example -->\n")
    new = update_doc(text)
    assert new == (f"a\n<!-- example: ready -->\n{render('ready')}\n<!-- /example -->\nkept\n"
                   f"<!-- example: leave -->\n{render('leave')}\n<!-- /example -->\n")
    assert update_doc(new) == new
