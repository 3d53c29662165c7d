"""Path motions (chalkboard text, helix) through the client's animator on the demo world."""

from __future__ import annotations

import numpy as np
import pytest

from client.animator import Animator
from client.continuity import quantize
from client.mirror import Mirror
from motion_db.demo import demo_database
from protocol import Placement, Spec
from synthesis.paths import helix_path


@pytest.fixture(scope="module")
def animator() -> Animator:
    return Animator(demo_database(), blend_time=0.0)


def _spec(avatar: int, name: str, params: tuple[float, ...], text: str = "") -> Spec:
    db = demo_database()
    return quantize(Spec(avatar=avatar, motion=db.index(name), params=params, t0=1.0,
                         placement=Placement(x=0.0, z=0.0, heading=0.0), text=text))


def test_helix_avatar_hand_follows_its_helix(animator: Animator) -> None:
    db = demo_database()
    spec = _spec(1, "helix", (0.05, 1.1, 0.4, 0.08, 0.1, 2.0))
    mirror = Mirror()
    mirror.apply_spec(spec)
    hand = db.skeleton.index(db.path("helix").metadata.get("effector", "RightHandEnd"))
    pts, _ = helix_path(spec.params[:3], *spec.params[3:], speed=db.path("helix").speed)
    for at in (1.0, 1.5, 2.2, 3.0):
        got = animator.poses(mirror, at).positions[0, hand]
        # on the polyline: distance to the nearest vertex pair's segment is ~0
        d = np.min(np.linalg.norm(pts - got, axis=1))
        assert d < 0.02, (at, d)


def test_text_and_grid_avatars_in_one_frame(animator: Animator) -> None:
    mirror = Mirror()
    mirror.apply_spec(_spec(1, "chalkboard", (0.0, 1.1, 0.45, 0.1), text="hello"))
    mirror.apply_spec(_spec(2, "hand", (0.1, 1.0, 0.4)))
    mirror.apply_spec(_spec(3, "chalkboard", (0.0, 1.1, 0.45, 0.1), text="world"))
    frames = [animator.poses(mirror, at) for at in (1.3, 1.8)]
    for f in frames:
        assert f.positions.shape == (3, demo_database().skeleton.size, 3)
        assert np.all(np.isfinite(f.positions))
    # the writers move their hands; different texts give different strokes
    assert not np.allclose(frames[0].positions[0], frames[1].positions[0])
    assert not np.allclose(frames[1].positions[0], frames[1].positions[2])
    # the hand-placement avatar holds still
    np.testing.assert_allclose(frames[0].positions[1], frames[1].positions[1], atol=1e-6)
