"""The pose stream format, the page message validation and the bridge's geometry."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from client.viewer import (
    FRAME_MAGIC,
    MAX_MESSAGE,
    ViewerInputError,
    decode_frame,
    encode_frame,
    parse_message,
    ray_plane,
    setup_message,
    target_params,
    to_model,
    to_world,
)
from client.viewer.inputs import MotionMsg, PedalMsg, PickMsg, TargetMsg
from tests.worlds import SKELETON, tiny_database


def test_frame_layout_is_documented_bytes() -> None:
    ids = np.array([3, 7], dtype=np.int64)
    pos = np.arange(2 * 6 * 3, dtype=np.float32).reshape(2, 6, 3)
    data = encode_frame(5, 12.5, ids, pos, own=7)
    assert data[:4] == FRAME_MAGIC
    assert len(data) == 28 + 4 * 2 + 12 * 2 * 6
    assert int.from_bytes(data[4:8], "little") == 5
    assert int.from_bytes(data[24:28], "little", signed=True) == 1   # row of avatar 7
    assert np.frombuffer(data, "<u4", 2, 28).tolist() == [3, 7]
    assert np.frombuffer(data, "<f4", 36, 36)[-1] == 35.0


def test_frame_round_trip_and_missing_own() -> None:
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(4, 6, 3)).astype(np.float32)
    ids = np.array([0, 2, 9, 10])
    f = decode_frame(encode_frame(1, 3.25, ids, pos, own=5))
    assert f.frame == 1 and f.time == 3.25 and f.own_row == -1
    np.testing.assert_array_equal(f.ids, ids)
    np.testing.assert_array_equal(f.positions, pos)
    empty = decode_frame(encode_frame(0, 0.0, ids[:0], pos[:0], own=None))
    assert empty.positions.shape == (0, 6, 3)


def test_decode_refuses_bad_frames() -> None:
    good = encode_frame(0, 0.0, np.array([1]), np.zeros((1, 6, 3), np.float32), 1)
    with pytest.raises(ValueError, match="magic"):
        decode_frame(b"XXXX" + good[4:])
    with pytest.raises(ValueError, match="bytes"):
        decode_frame(good[:-4])


def test_setup_message_carries_parents_and_catalogue() -> None:
    msg = json.loads(setup_message(tiny_database(), 4, 30.0))
    assert msg["type"] == "setup" and msg["own"] == 4
    assert msg["parents"] == list(SKELETON.parents)
    assert [m["name"] for m in msg["catalogue"]] == ["hand", "walk", "pedal", "reach"]
    assert msg["catalogue"][0]["params"][1]["lo"] == 0.8


def test_valid_page_messages() -> None:
    m = parse_message('{"type": "motion", "motion": "walk", "params": [2.5]}')
    assert isinstance(m, MotionMsg) and m.motion == "walk" and m.params == [2.5]
    p = parse_message(b'{"type": "pick", "origin": [0, 1, 5], "direction": [0, 0, -1]}')
    assert isinstance(p, PickMsg) and p.direction == (0.0, 0.0, -1.0)
    assert isinstance(parse_message('{"type": "target", "point": [0.1, 1, 0.4]}'), TargetMsg)
    assert isinstance(parse_message('{"type": "pedal", "rate": -3}'), PedalMsg)


@pytest.mark.parametrize("bad, reason", [
    ("not json", "invalid JSON"),
    ("[1, 2]", "JSON object"),
    ('{"type": "teleport"}', "does not match"),
    ('{"type": "params", "params": [NaN]}', "finite"),
    ('{"type": "params", "params": [1e300]}', "less than or equal"),
    ('{"type": "params", "params": []}', "at least 1"),
    ('{"type": "params", "params": [1], "extra": 1}', "Extra inputs"),
    ('{"type": "pick", "origin": [0, 1], "direction": [0, 0, 1]}', "origin"),
    ('{"type": "pick", "origin": [0, 1, 2], "direction": [0, 0, 0]}', "non-zero"),
    ('{"type": "text", "text": "' + "a" * 300 + '"}', "at most 64"),
    ('{"type": "pedal", "rate": 1000}', "less than or equal"),
    ('{"type": "motion", "motion": 999}', "Invalid 'motion' message"),
])
def test_invalid_page_messages_are_refused(bad: str, reason: str) -> None:
    with pytest.raises(ViewerInputError, match=reason):
        parse_message(bad)


def test_oversized_message_is_refused_before_parsing() -> None:
    big = '{"type": "text", "text": "' + " " * MAX_MESSAGE + '"}'
    with pytest.raises(ViewerInputError, match=f"at most {MAX_MESSAGE} bytes"):
        parse_message(big)


def test_model_world_round_trip_matches_place() -> None:
    from synthesis.frame import place
    from synthesis.pose import Pose
    from synthesis.quaternion import identity
    p = np.array([0.3, 1.2, 0.4])
    w = to_world(p, 2.0, -1.0, 0.7)
    placed = place(Pose(p[None, None], identity((1, 1))), np.array([2.0]), np.array([-1.0]),
                   np.array([0.7])).positions[0, 0]
    np.testing.assert_allclose(w, placed, atol=1e-12)
    np.testing.assert_allclose(to_model(w, 2.0, -1.0, 0.7), p, atol=1e-12)


def test_ray_plane() -> None:
    hit = ray_plane(np.array([0.0, 1.0, 5.0]), np.array([0.0, 0.0, -2.0]),
                    np.array([0.0, 0.0, 0.4]), np.array([0.0, 0.0, 1.0]))
    assert hit is not None
    np.testing.assert_allclose(hit, [0.0, 1.0, 0.4])
    assert ray_plane(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]),
                     np.array([0, 0, 1.0])) is None          # parallel
    assert ray_plane(np.zeros(3), np.array([0, 0, -1.0]), np.array([0, 0, 1.0]),
                     np.array([0, 0, 1.0])) is None          # behind


def test_target_params_sets_xyz_and_clamps() -> None:
    entry = tiny_database().catalogue()[0]                  # hand: x, y, z
    got = target_params(entry, (0.0, 1.2, 0.4), np.array([0.1, 5.0, -math.inf]))
    assert got == (0.1, 1.6, 0.2)
    walk = tiny_database().catalogue()[1]
    assert target_params(walk, (0.0,), np.zeros(3)) is None
