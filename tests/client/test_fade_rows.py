"""Fades never blend with unset rows: no NaN, no warnings, whatever the mix of avatars."""

from __future__ import annotations

import warnings

import numpy as np

from client.animator import Animator
from client.continuity import quantize
from client.mirror import Mirror
from protocol import Placement, Spec
from tests.worlds import tiny_database


def test_mixed_fading_and_steady_avatars_give_finite_poses_without_warnings() -> None:
    db = tiny_database()
    animator = Animator(db)
    mirror = Mirror(animator.kinds, animator.blend_time)
    place = Placement(x=0.0, z=0.0, heading=0.0)
    for a in range(6):  # every avatar starts on reach; odd ones restart (fade), even stay
        mirror.apply_spec(quantize(Spec(avatar=a, motion=3, params=(0.1, 1.0), t0=1.0,
                                        placement=place, text="")), reference=1.0)
    for a in range(1, 6, 2):
        mirror.apply_spec(quantize(Spec(avatar=a, motion=3, params=(-0.2, 1.2), t0=1.5,
                                        placement=place, text="")), reference=1.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # 1.0: the steady avatars are at the very start of their spec (weight 0)
        for at in (1.0, 1.5, 1.6, 1.7, 2.0):
            poses = animator.poses(mirror, at)
            assert np.all(np.isfinite(poses.positions))
            assert np.all(np.isfinite(poses.orientations))
            np.testing.assert_allclose(np.linalg.norm(poses.orientations, axis=-1), 1.0,
                                       atol=1e-5)
