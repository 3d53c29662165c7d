"""Wire size budgets, WebSocket framing included (RFC 6455)."""

from __future__ import annotations

import pytest

from protocol import Placement, Spec, SpecUpdate, encode, encode_tick, ws_frame_overhead


def wire(payload: bytes, masked: bool) -> int:
    return len(payload) + ws_frame_overhead(len(payload), masked)


def test_ws_frame_overhead() -> None:
    assert ws_frame_overhead(0, masked=False) == 2
    assert ws_frame_overhead(125, masked=False) == 2
    assert ws_frame_overhead(126, masked=False) == 4
    assert ws_frame_overhead(65535, masked=False) == 4
    assert ws_frame_overhead(65536, masked=False) == 10
    assert ws_frame_overhead(125, masked=True) == 6
    assert ws_frame_overhead(126, masked=True) == 8
    with pytest.raises(ValueError, match="payload_len"):
        ws_frame_overhead(-1, masked=True)


UPDATE = SpecUpdate(motion=3, params=(1.25, 0.5, -2.0), t0=12345.678)


def test_spec_update_without_placement_fits_32_bytes() -> None:
    assert wire(encode(UPDATE), masked=True) == 21
    assert wire(encode(UPDATE), masked=True) <= 32


@pytest.mark.parametrize("vx", [0.0, 1.5], ids=["still", "moving"])
def test_placement_costs_at_most_12_bytes_more(vx: float) -> None:
    placed = UPDATE.model_copy(
        update={"placement": Placement(x=-8000.0, z=8000.0, heading=3.0, vx=vx)}
    )
    extra = wire(encode(placed), masked=True) - wire(encode(UPDATE), masked=True)
    assert extra == (8 if vx == 0 else 12)
    assert extra <= 12


@pytest.mark.parametrize("count", [1, 2, 10, 100, 1000])
def test_tick_costs_at_most_24_bytes_per_avatar(count: int) -> None:
    specs = [Spec(avatar=i, motion=1, params=(1.0, 2.0, 3.0), t0=99.0) for i in range(count)]
    frame = encode_tick(100.0, specs)
    per_avatar = wire(frame, masked=False) / count
    assert per_avatar <= 24
    assert per_avatar >= 14  # 14-byte records: the budget is not met by dropping data


def test_measured_tick_sizes() -> None:
    def one(count: int) -> int:
        specs = [Spec(avatar=i, motion=1, params=(1.0, 2.0, 3.0), t0=9.0) for i in range(count)]
        return wire(encode_tick(10.0, specs), masked=False)

    assert one(1) == 23
    assert one(100) == 1412


def test_record_with_placement_and_velocity_is_26_bytes() -> None:
    place = Placement(x=1.5, z=-2.25, heading=1.0, vx=1.25)
    spec = Spec(avatar=1, motion=1, params=(1.0, 2.0, 3.0), t0=9.0)
    moving = spec.model_copy(update={"placement": place})
    standing = spec.model_copy(update={"placement": place.model_copy(update={"vx": 0.0})})
    head = len(encode_tick(10.0, []))
    assert len(encode_tick(10.0, [spec])) - head == 14  # the budgeted common record
    assert len(encode_tick(10.0, [standing])) - head == 22
    assert len(encode_tick(10.0, [moving])) - head == 26


def test_naming_the_avatar_costs_2_bytes_and_only_when_set() -> None:
    named = UPDATE.model_copy(update={"avatar": 7})
    assert wire(encode(named), masked=True) == wire(encode(UPDATE), masked=True) + 2 == 23
