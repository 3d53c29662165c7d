"""Viewer review fixes: the page's text limit is the wire's, and slow pages skip frames."""

from __future__ import annotations

import pytest

from client.viewer.inputs import MAX_TEXT, TextMsg, ViewerInputError, parse_message
from client.viewer.server import MAX_PAGE_BUFFER, page_bytes, pages_with_room
from protocol import MAX_TEXT_BYTES


def test_page_text_is_limited_in_utf8_bytes() -> None:
    assert MAX_TEXT == MAX_TEXT_BYTES == 64
    ok = parse_message('{"type": "text", "text": "' + "x" * 64 + '"}')
    assert isinstance(ok, TextMsg) and len(ok.text) == 64
    with pytest.raises(ViewerInputError, match="at most 64"):
        parse_message('{"type": "text", "text": "' + "x" * 65 + '"}')
    # 40 characters, 80 bytes: a character count would have let it through.
    with pytest.raises(ViewerInputError, match="at most 64 UTF-8 bytes of text, got 80"):
        parse_message('{"type": "motion", "motion": "chalkboard", "text": "' + "é" * 40 + '"}')
    html = page_bytes("index.html").decode()
    assert 'maxlength="64"' in html and 'maxlength="200"' not in html
    assert "text_max" in page_bytes("viewer.js").decode()


class _Buffer:
    def __init__(self, size: int) -> None:
        self.size = size

    def get_write_buffer_size(self) -> int:
        return self.size


class _Page:
    def __init__(self, name: str, buffered: int) -> None:
        self.name = name
        self.transport = _Buffer(buffered)


def test_a_page_with_a_full_buffer_skips_frames() -> None:
    pages = [_Page("fast", 0), _Page("busy", MAX_PAGE_BUFFER), _Page("stuck", 5 << 20)]
    assert [p.name for p in pages_with_room(pages)] == ["fast", "busy"]
    assert [p.name for p in pages_with_room(pages, limit=0)] == ["fast"]
    pages[2].transport.size = 0  # it drained: frames resume
    assert len(pages_with_room(pages)) == 3
