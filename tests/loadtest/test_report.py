"""Report maths: histogram percentiles, record scanning, latency matching, pricing."""

from __future__ import annotations

import numpy as np
import pytest

from client.loadtest.metrics import LogHistogram, TickBoard, scan_records
from client.loadtest.report import aggregate, format_table, pricing
from protocol import Placement, Spec, encode_tick


def test_histogram_percentiles_within_bin_width() -> None:
    rng = np.random.default_rng(0)
    values = rng.uniform(1.0, 100.0, 20000)
    hist = LogHistogram()
    hist.add(values[:10000])
    other = LogHistogram()
    other.add(values[10000:])
    hist.merge(other)
    assert hist.total == 20000 and hist.max_ms == pytest.approx(values.max())
    for q in (50, 95, 99):
        assert hist.percentile(q) == pytest.approx(np.percentile(values, q), rel=0.04)
    assert LogHistogram().percentile(50) is None
    again = LogHistogram.from_counts(hist.to_list(), hist.max_ms)
    assert again.percentile(99) == hist.percentile(99)


def test_scan_records_matches_the_codec() -> None:
    specs = [
        Spec(avatar=7, motion=3, params=(1.25, 0.5, -2.0), t0=12.5),
        Spec(avatar=9, motion=0, params=(), t0=10.0,
             placement=Placement(x=1.5, z=-2.25, heading=1.0, vx=1.0), text="hi"),
        Spec(avatar=300, motion=2, params=(0.25,), t0=11.0, text=""),
    ]
    frame = encode_tick(12.55, specs)
    body_start = 2 if frame[0] == 0xC4 else 3
    got = scan_records(frame, body_start + 5)
    assert [a for a, _ in got] == [7, 9, 300]
    # The key is motion, t0 (u32 ms) and the float16 params, as in the SpecUpdate.
    assert got[0][1] == bytes([3]) + (12500).to_bytes(4, "little") + bytes.fromhex("003d0038" "00c0")
    assert got[1][1] == bytes([0]) + (10000).to_bytes(4, "little")


def test_tick_board_latency_pairs_and_supersession() -> None:
    board = TickBoard()
    board.local = {7}
    spec = Spec(avatar=7, motion=1, params=(0.5,), t0=1.0)
    frame = encode_tick(2.0, [spec])
    key = frame[2 + 5 + 3:2 + 5 + 8 + 2]
    board.sent(7, key, 100.0)
    board.sent(7, b"never-relayed", 100.0)
    head = frame[2:7]
    for arrival in (100.010, 100.020, 100.030):  # three receivers of the same tick
        board.arrived(head, frame, 7, arrival)
    board.settle(now=101.0)
    assert board.matched == 1 and board.distinct_ticks == 1
    assert board.latency.total == 3
    assert board.latency.percentile(50) == pytest.approx(20.0, rel=0.04)
    assert board.latency.max_ms == pytest.approx(30.0)
    board.settle(now=106.0)
    assert board.superseded == 1 and not board.pending


def test_pricing_and_ratios() -> None:
    prices = pricing(24, 2.0)
    assert prices["full_pose_float32_30hz"] == 24 * 28 * 30
    assert prices["quantised_6byte_45hz"] == 24 * 6 * 45
    assert prices["dis_entity_state_5hz_plus_changes"] == 144 * 7
    with pytest.raises(ValueError):
        pricing(0, 1.0)


def _final(ticks: list[int], bytes_in: list[int], active: int, changes: int) -> dict:
    hist = LogHistogram()
    hist.add(np.array([10.0, 20.0, 30.0]))
    return {"span_s": 10.0, "clients": len(ticks), "connected": len(ticks),
            "measured_clients": len(ticks), "active": active, "ticks_per_client": ticks,
            "bytes_in_per_client": bytes_in, "bytes_out_per_client": [300] * len(ticks),
            "changes": changes, "latency": hist.to_list(), "latency_max": hist.max_ms,
            "matched": 3, "superseded": 0, "tick_interval": {}, "server_interval": {},
            "errors": [], "error_count": 0, "disconnects": 0, "cpu_s": 1.0, "synth": []}


def test_aggregate_rates() -> None:
    # Two workers, 4 receivers, 4 active avatars, 10 s: 40 B/s per avatar per receiver.
    finals = [_final([200, 200], [1600, 1600], 2, 40), _final([199, 201], [1600, 1600], 2, 40)]
    r = aggregate(finals, tick_hz=20.0, segments=24)
    assert r["clients"] == 4 and r["active_avatars"] == 4
    assert r["bytes_per_avatar_per_receiver_per_s"] == pytest.approx(40.0)
    assert r["upstream_bytes_per_client_per_s"] == pytest.approx(30.0)
    assert r["frames_per_client_per_s"] == pytest.approx(20.0)
    assert r["spec_changes_per_active_avatar_per_s"] == pytest.approx(2.0)
    assert r["spec_vs_pose_ratio"] == pytest.approx(24 * 28 * 30 / 40.0)
    assert r["latency_ms"]["max"] == pytest.approx(30.0)
    assert "latency ms" in format_table(r)
