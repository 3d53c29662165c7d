"""The lean receiver's WebSocket core, fed bytes built by hand (no sockets)."""

from __future__ import annotations

import base64
import struct

import pytest

from client.loadtest.wsframe import (
    OP_BINARY,
    OP_CLOSE,
    OP_CONT,
    OP_PING,
    OP_PONG,
    OP_TEXT,
    FrameError,
    FrameParser,
    accept_key,
    encode_frame,
    handshake_request,
    parse_handshake_response,
)


def server_frame(opcode: int, payload: bytes, fin: bool = True) -> bytes:
    """An unmasked server frame with the shortest length form, built independently."""
    b0 = (0x80 if fin else 0) | opcode
    n = len(payload)
    if n < 126:
        head = bytes((b0, n))
    elif n < 65536:
        head = bytes((b0, 126)) + struct.pack("!H", n)
    else:
        head = bytes((b0, 127)) + struct.pack("!Q", n)
    return head + payload


def unmask(frame: bytes) -> tuple[int, bytes]:
    """Opcode and payload of a masked client frame (RFC 6455 5.3)."""
    assert frame[1] & 0x80, "client frames must be masked"
    n, pos = frame[1] & 0x7F, 2
    if n == 126:
        (n,), pos = struct.unpack("!H", frame[2:4]), 4
    elif n == 127:
        (n,), pos = struct.unpack("!Q", frame[2:10]), 10
    mask, data = frame[pos:pos + 4], frame[pos + 4:]
    assert len(data) == n
    return frame[0] & 0x0F, bytes(b ^ mask[i % 4] for i, b in enumerate(data))


def test_accept_key_rfc_example() -> None:
    # The worked example of RFC 6455 section 1.3.
    assert accept_key("dGhlIHNhbXBsZSBub25jZQ==") == "s3pPLMBiTxaQ9kYGzzhZRbK+xOo="


def test_handshake_roundtrip_and_refusals() -> None:
    request, key = handshake_request("127.0.0.1", 8765, "/")
    assert request.startswith(b"GET / HTTP/1.1\r\n") and len(base64.b64decode(key)) == 16
    answer = (b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\n"
              b"Connection: Upgrade\r\nSec-WebSocket-Accept: "
              + accept_key(key).encode() + b"\r\n\r\n")
    assert parse_handshake_response(answer[:20], key) is None  # incomplete
    rest, size = parse_handshake_response(answer + b"\x82\x01x", key)  # type: ignore[misc]
    assert rest == b"\x82\x01x" and size == len(answer)
    with pytest.raises(FrameError, match="Accept"):
        parse_handshake_response(answer.replace(accept_key(key).encode(), b"AAAA"), key)
    with pytest.raises(FrameError, match="refused"):
        parse_handshake_response(b"HTTP/1.1 403 Forbidden\r\n\r\n", key)


@pytest.mark.parametrize("size", [0, 1, 125, 126, 1000, 65535, 65536, 200_000])
def test_length_forms_in_every_fragmentation(size: int) -> None:
    payload = bytes(i % 251 for i in range(size))
    wire = server_frame(OP_BINARY, payload) + server_frame(OP_BINARY, b"next")
    header = 2 if size < 126 else 4 if size < 65536 else 10
    for chunk in (1, 3, 7, 4096, len(wire)):
        parser = FrameParser(max_size=1 << 20)
        got = []
        for i in range(0, len(wire), chunk):
            got += parser.feed(wire[i:i + chunk])
        assert [(m.opcode, m.payload) for m in got] == [(OP_BINARY, payload),
                                                        (OP_BINARY, b"next")]
        assert got[0].wire == header + size and parser.buffered == 0


def test_fragmented_message_with_interleaved_ping() -> None:
    wire = (server_frame(OP_TEXT, b"hel", fin=False) + server_frame(OP_PING, b"p")
            + server_frame(OP_CONT, b"lo", fin=False) + server_frame(OP_CONT, b"!"))
    got = FrameParser().feed(wire)
    assert [(m.opcode, m.payload) for m in got] == [(OP_PING, b"p"), (OP_TEXT, b"hello!")]
    assert got[1].wire == 5 + 4 + 3


def test_protocol_violations_refused() -> None:
    with pytest.raises(FrameError, match="masked"):
        FrameParser().feed(bytes((0x82, 0x81)) + b"abcdx")
    with pytest.raises(FrameError, match="reserved"):
        FrameParser().feed(bytes((0xC2, 0x00)))
    with pytest.raises(FrameError, match="exceeds"):
        FrameParser(max_size=100).feed(server_frame(OP_BINARY, bytes(101)))
    with pytest.raises(FrameError, match="continuation"):
        FrameParser().feed(server_frame(OP_CONT, b"x"))
    with pytest.raises(FrameError, match="control"):
        FrameParser().feed(server_frame(OP_PING, b"x", fin=False))


@pytest.mark.parametrize("size", [0, 5, 125, 126, 70_000])
def test_client_frames_are_masked_and_decode(size: int) -> None:
    payload = bytes(i % 7 for i in range(size))
    frame = encode_frame(OP_BINARY, payload, mask=b"\x01\x02\x03\x04")
    assert frame[0] == 0x82
    assert unmask(frame) == (OP_BINARY, payload)
    assert len(frame) - size == (6 if size < 126 else 8 if size < 65536 else 14)


def test_pong_and_close_frames() -> None:
    assert unmask(encode_frame(OP_PONG, b"ping-data")) == (OP_PONG, b"ping-data")
    assert unmask(encode_frame(OP_CLOSE, (1000).to_bytes(2, "big"))) == (OP_CLOSE, b"\x03\xe8")
    close = FrameParser().feed(server_frame(OP_CLOSE, b"\x03\xe9bye"))
    assert close[0].opcode == OP_CLOSE and close[0].payload[2:] == b"bye"
