"""The message-log record codec: framed, checksummed records, pure (no file I/O, no asyncio).

A world's motion is fully described by its spec messages, so a log of them is a complete
recording.  A log file is a sequence of frames (byte layout in ``docs/LOGS.md``)::

    [u32 length][u32 crc32][u8 type][payload: length bytes]     little-endian

``crc32`` is zlib's CRC-32 of the type byte and the payload.  Record types:

* ``0x01`` :class:`Header` -- first record of every file: magic ``MLOG``, format version,
  file sequence number, tick rate, wall-clock and server time at the file's start, the
  database SHA-256 and the world id;
* ``0x02`` :class:`SpecRecord` -- an accepted spec: server receive time (f64 seconds) and
  the spec's tick record as the wire encodes it (``protocol.encode_record``), so the log
  holds exactly the quantised values every client received;
* ``0x03`` :class:`JoinRecord`, ``0x04`` :class:`LeaveRecord` -- membership;
* ``0x05`` :class:`TickRecord` -- the server published a tick holding ``published`` specs:
  the specs logged since the previous tick record are what clients saw, collapsed to the
  latest per avatar;
* ``0x06`` :class:`SnapshotRecord` -- every avatar's full spec, written after the header
  of every rotated file so that each file can be replayed on its own;
* ``0x07`` :class:`EndRecord` -- the server stopped cleanly at server ``time`` (last record
  of a log; a log without one was cut short, e.g. by SIGKILL).

:func:`scan` reads a whole file's bytes and never raises for damage: a frame whose length
is impossible, whose CRC does not match or whose type is unknown is skipped by scanning
forward byte by byte to the next valid frame (resync); a cut tail is reported.  Every
skipped byte range is returned as a :class:`Damage`.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

from .codec import decode_server, encode_record, pack_tick, unwrap_time
from .errors import ProtocolError
from .messages import Spec, TickBatch

__all__ = [
    "FORMAT_VERSION",
    "FRAME_HEAD",
    "MAGIC",
    "MAX_PAYLOAD",
    "TYPE_END",
    "TYPE_HEADER",
    "TYPE_JOIN",
    "TYPE_LEAVE",
    "TYPE_NAMES",
    "TYPE_SNAPSHOT",
    "TYPE_SPEC",
    "TYPE_TICK",
    "Damage",
    "EndRecord",
    "Header",
    "JoinRecord",
    "LeaveRecord",
    "LogFormatError",
    "Record",
    "ScanResult",
    "SnapshotRecord",
    "SpecRecord",
    "TickRecord",
    "describe",
    "encode",
    "scan",
]

#: Version of the log format written by this code; :func:`scan` refuses others.
FORMAT_VERSION = 1
#: First four bytes of every Header payload.
MAGIC = b"MLOG"
#: Bytes before a record's type byte: u32 length, u32 crc32.
FRAME_HEAD = 8
#: Largest payload (a snapshot of 65536 avatars of <= 101-byte records fits).
MAX_PAYLOAD = 8 << 20

TYPE_HEADER = 0x01
TYPE_SPEC = 0x02
TYPE_JOIN = 0x03
TYPE_LEAVE = 0x04
TYPE_TICK = 0x05
TYPE_SNAPSHOT = 0x06
TYPE_END = 0x07
#: Record type -> short name (for counts and documentation).
TYPE_NAMES: dict[int, str] = {
    TYPE_HEADER: "header", TYPE_SPEC: "spec", TYPE_JOIN: "join",
    TYPE_LEAVE: "leave", TYPE_TICK: "tick", TYPE_SNAPSHOT: "snapshot", TYPE_END: "end",
}

_HEAD = struct.Struct("<II")
# magic, version u16, sequence u32, tick_hz f64, wall time f64, server time f64, hash 32s
_HEADER = struct.Struct("<4sHIddd32s")
_TIME = struct.Struct("<d")
_JOIN = struct.Struct("<dH")
_LEAVE = struct.Struct("<dHB")
_TICK = struct.Struct("<dI")


class LogFormatError(ProtocolError):
    """A log that cannot be read at all: not a log, or a format version we do not know."""


@dataclass(frozen=True, slots=True)
class Header:
    """File header.  ``tick_hz``: ticks/s; ``wall_time``: Unix seconds at the file's start;
    ``server_time``: server clock, seconds, at the same moment; ``db_hash``: SHA-256 (32
    bytes) of the world's database; ``sequence``: 1 for the first file, +1 per rotation."""

    world: str
    db_hash: bytes
    tick_hz: float
    wall_time: float
    server_time: float
    sequence: int = 1
    version: int = FORMAT_VERSION


@dataclass(frozen=True, slots=True)
class SpecRecord:
    """An accepted spec received at server ``time`` (seconds); ``spec`` as clients got it
    (t0 unwrapped against ``time``, placement and text always set)."""

    time: float
    spec: Spec


@dataclass(frozen=True, slots=True)
class JoinRecord:
    """``avatar`` joined at server ``time`` seconds."""

    time: float
    avatar: int


@dataclass(frozen=True, slots=True)
class LeaveRecord:
    """``avatar`` left at ``time``; ``visible``: clients were sent a Leave (it had a spec)."""

    time: float
    avatar: int
    visible: bool


@dataclass(frozen=True, slots=True)
class TickRecord:
    """A tick at server ``time`` published ``published`` specs."""

    time: float
    published: int


@dataclass(frozen=True, slots=True)
class SnapshotRecord:
    """Every visible avatar's full spec at server ``time`` (start of a rotated file)."""

    time: float
    specs: tuple[Spec, ...]


@dataclass(frozen=True, slots=True)
class EndRecord:
    """The server stopped cleanly at server ``time`` seconds (the log's last record)."""

    time: float


Record = (Header | SpecRecord | JoinRecord | LeaveRecord | TickRecord | SnapshotRecord
          | EndRecord)


@dataclass(frozen=True, slots=True)
class Damage:
    """Bytes ``[offset, offset + length)`` of a file that were skipped, and why."""

    offset: int
    length: int
    reason: str


@dataclass(frozen=True, slots=True)
class ScanResult:
    """What :func:`scan` found: ``records`` with their byte ``offsets``, and ``damage``."""

    records: tuple[Record, ...]
    offsets: tuple[int, ...]
    damage: tuple[Damage, ...]


# ------------------------------------------------------------------------- encode


def _frame(kind: int, payload: bytes) -> bytes:
    body = bytes((kind,)) + payload
    return _HEAD.pack(len(payload), zlib.crc32(body)) + body


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f"Expected finite `{name}`, got {value}")
    return float(value)


def encode(record: Record) -> bytes:
    """One framed record: ``[u32 length][u32 crc32][u8 type][payload]``.

    Spec and snapshot records must carry their placement and text (full specs).
    """
    if isinstance(record, SpecRecord):
        _full(record.spec)
        return _frame(TYPE_SPEC, _TIME.pack(_finite("time", record.time))
                      + encode_record(record.spec))
    if isinstance(record, TickRecord):
        return _frame(TYPE_TICK, _TICK.pack(_finite("time", record.time), record.published))
    if isinstance(record, EndRecord):
        return _frame(TYPE_END, _TIME.pack(_finite("time", record.time)))
    if isinstance(record, JoinRecord):
        return _frame(TYPE_JOIN, _JOIN.pack(_finite("time", record.time), record.avatar))
    if isinstance(record, LeaveRecord):
        return _frame(TYPE_LEAVE, _LEAVE.pack(_finite("time", record.time), record.avatar,
                                              int(record.visible)))
    if isinstance(record, SnapshotRecord):
        for spec in record.specs:
            _full(spec)
        body = b"".join(encode_record(s) for s in record.specs)
        return _frame(TYPE_SNAPSHOT, _TIME.pack(_finite("time", record.time)) + body)
    if isinstance(record, Header):
        if len(record.db_hash) != 32:
            raise ValueError(f"Expected `db_hash` of 32 bytes, got {len(record.db_hash)}")
        world = record.world.encode("utf-8")
        if len(world) > 255:
            raise ValueError(f"Expected `world` of at most 255 UTF-8 bytes, got {len(world)}")
        return _frame(TYPE_HEADER, _HEADER.pack(
            MAGIC, record.version, record.sequence, _finite("tick_hz", record.tick_hz),
            _finite("wall_time", record.wall_time), _finite("server_time", record.server_time),
            record.db_hash) + bytes((len(world),)) + world)
    raise TypeError(f"Expected a log record, got {type(record).__name__}")


def _full(spec: Spec) -> None:
    if spec.placement is None or spec.text is None:
        raise ValueError(f"Expected a full spec (placement and text set) for avatar {spec.avatar}")


# ------------------------------------------------------------------------- decode


class _Bad(Exception):
    """A frame whose CRC holds but whose payload makes no sense (treated as damage)."""


def _specs(blob: bytes, reference: float) -> tuple[Spec, ...]:
    # Through the public wire decoder: the very code path a client's ticks take.
    try:
        batch = decode_server(pack_tick(0.0, [blob]))
    except ProtocolError as exc:
        raise _Bad(f"bad spec record: {exc}") from None
    assert isinstance(batch, TickBatch)
    out = []
    for spec in batch.specs:
        t0 = max(0.0, unwrap_time(spec.t0, reference))
        out.append(spec if t0 == spec.t0 else spec.model_copy(update={"t0": t0}))
    return tuple(out)


def _decode(kind: int, payload: bytes) -> Record:
    try:
        if kind == TYPE_SPEC:
            (time,) = _TIME.unpack_from(payload)
            specs = _specs(payload[_TIME.size:], time)
            if len(specs) != 1:
                raise _Bad(f"spec record holds {len(specs)} specs")
            return SpecRecord(time, specs[0])
        if kind == TYPE_TICK:
            _exact(payload, _TICK.size)
            return TickRecord(*_TICK.unpack(payload))
        if kind == TYPE_JOIN:
            _exact(payload, _JOIN.size)
            return JoinRecord(*_JOIN.unpack(payload))
        if kind == TYPE_LEAVE:
            _exact(payload, _LEAVE.size)
            time, avatar, visible = _LEAVE.unpack(payload)
            return LeaveRecord(time, avatar, bool(visible))
        if kind == TYPE_END:
            _exact(payload, _TIME.size)
            return EndRecord(*_TIME.unpack(payload))
        if kind == TYPE_SNAPSHOT:
            (time,) = _TIME.unpack_from(payload)
            rest = payload[_TIME.size:]
            return SnapshotRecord(time, _specs(rest, time) if rest else ())
        return _header(payload)
    except struct.error as exc:
        raise _Bad(f"{TYPE_NAMES[kind]} record: {exc}") from None


def _exact(payload: bytes, size: int) -> None:
    if len(payload) != size:
        raise _Bad(f"expected {size} payload bytes, got {len(payload)}")


def _header(payload: bytes) -> Header:
    magic, version, sequence, hz, wall, server, digest = _HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise _Bad(f"header magic {magic!r}, expected {MAGIC!r}")
    if version != FORMAT_VERSION:
        raise LogFormatError(f"log format version {version}; this reader knows "
                             f"{FORMAT_VERSION} only")
    pos = _HEADER.size
    if pos >= len(payload) or pos + 1 + payload[pos] != len(payload):
        raise _Bad("header world id is cut or followed by extra bytes")
    try:
        world = payload[pos + 1:].decode("utf-8")
    except UnicodeDecodeError:
        raise _Bad("header world id is not UTF-8") from None
    return Header(world, digest, hz, wall, server, sequence, version)


def _frame_at(data: bytes, pos: int) -> tuple[Record, int] | str:
    """The record at ``pos`` and the offset after it, or why there is none."""
    end = len(data)
    if pos + FRAME_HEAD + 1 > end:
        return "truncated frame header"
    length, crc = _HEAD.unpack_from(data, pos)
    if length > MAX_PAYLOAD:
        return f"impossible length {length}"
    stop = pos + FRAME_HEAD + 1 + length
    if stop > end:
        return f"truncated record ({end - pos} of {stop - pos} bytes)"
    body = data[pos + FRAME_HEAD:stop]
    if zlib.crc32(body) != crc:
        return "CRC mismatch"
    if body[0] not in TYPE_NAMES:
        return f"unknown record type 0x{body[0]:02x}"
    try:
        return _decode(body[0], body[1:]), stop
    except _Bad as exc:
        return str(exc)


def scan(data: bytes | bytearray | memoryview) -> ScanResult:
    """Every valid record of one log file's bytes, and the damaged ranges skipped.

    Never raises for damage (a torn tail after a crash, flipped bytes, garbage): each
    invalid stretch is skipped up to the next offset where a whole valid frame starts, and
    reported.  Raises :class:`LogFormatError` only for a header of an unknown format
    version (a newer writer: guessing would be worse than refusing).
    """
    buf = bytes(data)
    records: list[Record] = []
    offsets: list[int] = []
    damage: list[Damage] = []
    pos, bad_from, reason = 0, -1, ""
    while pos < len(buf):
        found = _frame_at(buf, pos)
        if isinstance(found, str):
            if bad_from < 0:
                bad_from, reason = pos, found
            pos += 1  # resync: try every following offset
            continue
        if bad_from >= 0:
            damage.append(Damage(bad_from, pos - bad_from, reason))
            bad_from = -1
        record, stop = found
        records.append(record)
        offsets.append(pos)
        pos = stop
    if bad_from >= 0:
        damage.append(Damage(bad_from, len(buf) - bad_from, reason))
    return ScanResult(tuple(records), tuple(offsets), tuple(damage))


def describe(damage: Sequence[Damage]) -> str:
    """A one-line summary of ``damage`` (for warnings)."""
    return "; ".join(f"{d.length} bytes at offset {d.offset}: {d.reason}" for d in damage)
