"""The log record codec and the damage rules: nothing before the damage is ever lost."""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from client.replay import LogDamaged, Replay, read_log
from protocol import Placement, Spec
from protocol.logfile import (
    FORMAT_VERSION,
    Header,
    JoinRecord,
    LeaveRecord,
    LogFormatError,
    Record,
    SnapshotRecord,
    SpecRecord,
    TickRecord,
    encode,
    scan,
)

HASH = bytes(range(32))


def spec(avatar: int, motion: int, t0: float, x: float = 0.0) -> Spec:
    return Spec(avatar=avatar, motion=motion, params=(0.5, 1.25), t0=t0,
                placement=Placement(x=x, z=-1.0, heading=0.0), text="")


def records() -> list[Record]:
    out: list[Record] = [Header("w", HASH, 20.0, 1.7e9, 0.0)]
    for k in range(10):
        out += [JoinRecord(k * 0.1, k), SpecRecord(k * 0.1 + 0.01, spec(k, k % 3, k / 10, k)),
                TickRecord(k * 0.1 + 0.05, 1)]
    out += [SnapshotRecord(1.2, (spec(1, 1, 0.1, 1.0),)), LeaveRecord(1.3, 4, True)]
    return out


def blob() -> tuple[bytes, list[int]]:
    frames = [encode(r) for r in records()]
    starts = [sum(len(f) for f in frames[:i]) for i in range(len(frames))]
    return b"".join(frames), starts


def test_roundtrip_of_every_record_type() -> None:
    data, starts = blob()
    result = scan(data)
    assert result.records == tuple(records()) and result.damage == ()
    assert list(result.offsets) == starts


def test_frame_layout_is_length_crc_type_payload() -> None:
    frame = encode(TickRecord(2.5, 3))
    length, crc = struct.unpack_from("<II", frame)
    assert length == len(frame) - 9 and frame[8] == 0x05
    assert struct.unpack_from("<dI", frame, 9) == (2.5, 3)
    import zlib
    assert crc == zlib.crc32(frame[8:])


def test_cut_mid_record_keeps_everything_before() -> None:
    data, starts = blob()
    cut = starts[7] + 5
    result = scan(data[:cut])
    assert result.records == tuple(records()[:7])
    assert [(d.offset, d.length) for d in result.damage] == [(starts[7], 5)]


def test_flipped_bytes_in_a_middle_record_resync_to_the_next() -> None:
    data, starts = blob()
    bad = bytearray(data)
    bad[starts[5] + 12] ^= 0x5A
    result = scan(bytes(bad))
    expected = records()[:5] + records()[6:]
    assert result.records == tuple(expected)
    (damage,) = result.damage
    assert (damage.offset, damage.length, damage.reason) == (
        starts[5], starts[6] - starts[5], "CRC mismatch")


def test_garbage_appended_is_reported_and_ignored() -> None:
    data, _ = blob()
    result = scan(data + b"\xde\xad\xbe\xef" * 50)
    assert result.records == tuple(records())
    assert [(d.offset, d.length) for d in result.damage] == [(len(data), 200)]


def test_zero_length_and_header_only() -> None:
    assert scan(b"").records == () and scan(b"").damage == ()
    head = encode(records()[0])
    assert scan(head).records == (records()[0],) and scan(head).damage == ()


def test_unknown_format_version_is_refused() -> None:
    future = Header("w", HASH, 20.0, 0.0, 0.0, version=FORMAT_VERSION + 1)
    with pytest.raises(LogFormatError, match="version 2"):
        scan(encode(future))


def test_spec_records_need_full_specs() -> None:
    partial = Spec(avatar=1, motion=0, t0=0.0)
    with pytest.raises(ValueError, match="full spec"):
        encode(SpecRecord(0.0, partial))


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_any_prefix_keeps_every_whole_record(data: st.DataObject) -> None:
    blob_bytes, starts = blob()
    cut = data.draw(st.integers(0, len(blob_bytes)))
    whole = sum(1 for i, s in enumerate(starts)
                if s + len(encode(records()[i])) <= cut)
    assert scan(blob_bytes[:cut]).records == tuple(records()[:whole])


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_any_flipped_byte_loses_at_most_its_record(data: st.DataObject) -> None:
    blob_bytes, starts = blob()
    pos = data.draw(st.integers(0, len(blob_bytes) - 1))
    bad = bytearray(blob_bytes)
    bad[pos] ^= data.draw(st.integers(1, 255))
    hit = max(i for i, s in enumerate(starts) if s <= pos)
    got = scan(bytes(bad)).records
    kept = records()[:hit] + records()[hit + 1:]
    assert tuple(r for r in got) == tuple(kept)


def test_read_log_warns_and_replay_keeps_the_timeline(tmp_path: Path) -> None:
    data, starts = blob()
    path = tmp_path / "world-000001.mlog"
    path.write_bytes(data[: starts[10] + 3])
    with pytest.warns(LogDamaged, match="truncated frame header"):
        log = read_log(path)
    assert len(log.damage) == 1
    steps = Replay(log).steps
    assert [s.specs[0].avatar for s in steps] == [0, 1, 2]  # ticks 0..2 are whole
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        path.write_bytes(b"")
        assert read_log(path).records == ()
