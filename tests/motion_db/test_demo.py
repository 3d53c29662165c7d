"""The built-in demo database: its motion types, archive size, determinism and data quality."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motion_db.actor import ACTOR_HAND, record_demo
from motion_db.archive import loads
from motion_db.database import Database
from motion_db.demo import MOTION_NAMES, demo_database, demo_database_bytes
from synthesis.blend import synthesize_pose
from synthesis.constraints import limb_length_error

REPO = Path(__file__).resolve().parents[2]


def _env() -> dict[str, str]:
    # The caller's environment (it may carry OpenBLAS settings this machine needs).
    return {**os.environ, "PYTHONPATH": str(REPO)}


@pytest.fixture(scope="module")
def db() -> Database:
    return demo_database()


def test_six_motion_types_in_wire_order(db: Database) -> None:
    assert db.names == MOTION_NAMES == ("hand", "pedal", "walk", "reach", "chalkboard", "helix")
    cat = db.catalogue()
    kinds = [e["kind"] for e in cat]
    assert kinds == ["pose", "pose", "cyclic", "segmented", "text", "helix"]
    assert [e["index"] for e in cat] == list(range(6))
    params = {e["name"]: [p["name"] for p in e["params"]] for e in cat}
    assert params == {"hand": ["x", "y", "z"], "pedal": ["x", "r", "angle"],
                      "walk": ["slope"], "reach": ["x", "y", "z"],
                      "chalkboard": ["x", "y", "z", "height"],
                      "helix": ["cx", "cy", "cz", "radius", "pitch", "turns"]}
    hand, pedal, walk, reach, board, helix = cat
    assert all(p["interpolation"] == "linear" and p["edge"] == "clamp" and not p["periodic"]
               for p in hand["params"])
    angle = pedal["params"][2]
    assert angle["periodic"] and angle["interpolation"] == "cubic"
    assert angle["hi"] - angle["lo"] == pytest.approx(2 * np.pi)
    assert pedal["effectors"] == ["RightToeBase", "LeftToeBase"]
    assert walk["params"][0]["unit"] == "deg" and walk["params"][0]["count"] == 5
    assert [p["count"] for p in reach["params"]] == [3, 3, 2]
    assert reach["boundaries"][0] == 0 and len(reach["boundaries"]) == 3
    assert hand["effectors"] == reach["effectors"] == [ACTOR_HAND]
    assert board["base"] == helix["base"] == "hand"
    assert board["text_max"] > 0 and helix["text_max"] == 0
    assert board["samples"] == 0 and board["durations"] == []
    assert "synthetic" in db.metadata["source"] and "procedural actor" in db.metadata["source"]
    font = db.font()
    assert font is not None and font.chars == "abcdefghijklmnopqrstuvwxyz"


def test_demo_is_cached_in_process(db: Database) -> None:
    assert demo_database() is db
    assert demo_database_bytes() is demo_database_bytes()


def test_archive_is_small_and_round_trips(db: Database) -> None:
    data = demo_database_bytes()
    assert len(data) <= 1_000_000
    back = loads(data)
    assert back.names == db.names and back.catalogue() == db.catalogue()
    for m, n in zip(db.motions, back.motions):
        assert np.abs(n.positions - m.positions).max() < 1e-4          # box16: < 0.1 mm
        np.testing.assert_allclose(n.durations, m.durations)
    font, font_back = db.font(), back.font()
    assert font is not None and font_back is not None
    np.testing.assert_array_equal(font.points, font_back.points)


def test_identical_bytes_in_separate_processes() -> None:
    code = ("import hashlib, sys; from motion_db.demo import demo_database_bytes; "
            "sys.stdout.write(hashlib.sha256(demo_database_bytes()).hexdigest())")
    digests = {subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True,
                              capture_output=True, text=True,
                              env=_env()).stdout
               for _ in range(2)}
    assert digests == {hashlib.sha256(demo_database_bytes()).hexdigest()}


def test_hand_grid_reproduces_the_recorded_examples(db: Database) -> None:
    hand = db.motion("hand")
    meta = hand.metadata
    # Over all segments (the head, which looks at the hand, and the arms move most) ...
    assert float(meta["residual.position_max_mm"]) < 40.0
    assert float(meta["residual.position_mean_mm"]) < 5.0
    # All five lines of all four planes are used (the grid's y runs to the top line).
    rec = record_demo(0).hand
    assert rec.params.shape[0] == 200
    assert hand.grid.shape == (8, 5, 4)
    assert hand.grid.axes[1].lo == pytest.approx(0.6) and hand.grid.axes[1].hi == pytest.approx(1.6)
    lo = np.array([a.lo for a in hand.grid.axes])
    hi = np.array([a.hi for a in hand.grid.axes])
    inside = np.all((rec.params >= lo) & (rec.params <= hi), axis=1)
    assert int(meta["residual.outside"]) == np.count_nonzero(~inside)
    # Examples are left out only for the lines' x overshoot (3 cm past each end) or for
    # capture noise on the boundary lines and planes, never for being far off the box.
    gap = np.maximum(np.maximum(lo - rec.params, rec.params - hi), 0.0)
    assert gap[:, 0].max() < 0.035 and gap[:, 1:].max() < 0.01
    assert inside.sum() > 80
    # ... and at the effector, synthesis at the examples' own parameters hits them.
    pose = synthesize_pose(hand, rec.params[inside])
    e = hand.effectors[0]
    err = np.linalg.norm(pose.positions[:, e] - rec.poses.positions[inside, e], axis=-1)
    assert err.max() < 3e-3
    # Every node is close to a valid pose (limb lengths within a few cm of the skeleton's).
    nodes = synthesize_pose(hand, hand.grid.nodes().reshape(-1, 3))
    assert limb_length_error(db.skeleton, nodes).max() < 0.03
    np.testing.assert_allclose(nodes.positions[:, e], hand.grid.nodes().reshape(-1, 3),
                               atol=3e-3)


def test_pedal_feet_are_half_a_turn_apart(db: Database) -> None:
    pedal = db.motion("pedal")
    assert float(pedal.metadata["residual.position_max_mm"]) < 30.0
    y, z = (float(v) for v in pedal.metadata["pedal_axis_yz"].split(","))
    nodes = pedal.grid.nodes().reshape(-1, 3)
    pose = synthesize_pose(pedal, nodes)
    right, left = (pose.positions[:, e].astype(np.float64) for e in pedal.effectors)
    for foot, sign in ((right, 1.0), (left, -1.0)):
        np.testing.assert_allclose(foot[:, 0], sign * nodes[:, 0], atol=8e-3)
        np.testing.assert_allclose(np.hypot(foot[:, 1] - y, foot[:, 2] - z), nodes[:, 1],
                                   atol=8e-3)
    # Between nodes the periodic cubic keeps the foot on the ring.
    between = nodes + [0.0, 0.0, np.pi / 8]
    ball = synthesize_pose(pedal, between).positions[:, pedal.effectors[0]]
    np.testing.assert_allclose(np.hypot(ball[:, 1] - y, ball[:, 2] - z), nodes[:, 1], atol=0.01)


def test_walk_durations_grow_with_slope_and_it_climbs(db: Database) -> None:
    walk = db.motion("walk")
    d = walk.durations[:, 0]
    assert np.all(np.diff(d) > 0)
    rec = record_demo(0).walks
    np.testing.assert_allclose(d, [w.duration for w in rec], rtol=1e-6)
    disp = walk.displacement
    np.testing.assert_allclose(disp, [w.displacement for w in rec], atol=0.02)
    assert np.all(np.diff(disp[:, 1]) > 0)          # uphill travel climbs
    assert walk.samples == 32 and walk.boundaries == (0, 32)


def test_reach_params_are_the_boundary_pose(db: Database) -> None:
    reach = db.motion("reach")
    b = reach.boundaries[1]
    e = reach.effectors[0]
    nodes = reach.grid.nodes().reshape(-1, 3)
    contact = reach.positions.reshape(-1, reach.samples, reach.segments, 3)[:, b, e]
    # The node's hand at the boundary (contact) sample is the node's parameter.
    np.testing.assert_allclose(contact, nodes, atol=5e-3)
    # The rest poses at both ends sit where the hand starts and ends, far from the goals.
    rest = reach.positions.reshape(-1, reach.samples, reach.segments, 3)[:, [0, -1], e]
    assert np.all(np.linalg.norm(rest - contact[:, None], axis=-1) > 0.1)
    assert np.all(reach.durations > 0.2) and reach.durations.shape == (3, 3, 2, 2)
    assert float(reach.metadata["residual.position_max_mm"]) < 10.0


def test_stats_command_prints_the_measured_figures() -> None:
    out = subprocess.run([sys.executable, "-m", "motion_db.demo", "--stats"], cwd=REPO,
                         check=True, capture_output=True, text=True,
                         env=_env()).stdout
    assert "archive" in out and "loads" in out and "build" in out
    assert all(name in out for name in MOTION_NAMES)
