"""docs/LOGS.md stays true: its hex dumps are what the codec writes, its tables what it knows.

Regenerate the dumps with ``python tests/replay/test_logs_doc.py``.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from protocol import Placement, Spec
from protocol._examples import hexdump
from protocol.logfile import (
    FORMAT_VERSION,
    TYPE_NAMES,
    EndRecord,
    Header,
    Record,
    SpecRecord,
    TickRecord,
    encode,
    scan,
)

DOC = ROOT / "docs" / "LOGS.md"

EXAMPLES: dict[str, Record] = {
    "header": Header("marionet", bytes.fromhex("6147e6f583022cc7" * 4), 20.0,
                     1767225600.0, 0.0),
    "spec": SpecRecord(12.5, Spec(avatar=3, motion=2, params=(1.5,), t0=12.25,
                                  placement=Placement(x=1.0, z=-2.0, heading=0.0), text="")),
    "tick": TickRecord(12.55, 1),
    "end": EndRecord(60.0),
}


def render(name: str) -> str:
    data = encode(EXAMPLES[name])
    return f"{len(data)} bytes:\n\n```text\n{hexdump(data)}\n```"


def update(doc: str) -> str:
    def sub(m: re.Match[str]) -> str:
        return f"<!-- example: {m.group(1)} -->\n{render(m.group(1))}\n<!-- /example -->"
    return re.sub(r"<!-- example: (\w+) -->\n.*?<!-- /example -->", sub, doc, flags=re.DOTALL)


def test_doc_hex_dumps_are_what_the_codec_writes() -> None:
    doc = DOC.read_text(encoding="utf-8")
    for name in EXAMPLES:
        assert f"<!-- example: {name} -->\n{render(name)}\n<!-- /example -->" in doc, (
            f"stale example {name!r}: run python tests/replay/test_logs_doc.py")
    assert update(doc) == doc


def test_examples_decode_back() -> None:
    for record in EXAMPLES.values():
        assert scan(encode(record)).records == (record,)


def test_doc_lists_every_record_type_and_the_version() -> None:
    doc = DOC.read_text(encoding="utf-8")
    for code, name in TYPE_NAMES.items():
        assert f"| `0x{code:02x}` | {name} |" in doc
    assert f"format version **{FORMAT_VERSION}**" in doc


if __name__ == "__main__":
    DOC.write_text(update(DOC.read_text(encoding="utf-8")), encoding="utf-8")
