"""The procedural demo actor: body, whole-body reaching, and its captured recordings."""

from __future__ import annotations

import numpy as np
import pytest

from motion_db import actor
from motion_db.actor_capture import POSITION_NOISE
from motion_db.actor_ik import carried_pole
from motion_db.actor_walk import gait_cycle, walk_poses
from motion_db.alphabet import MAX_STEP
from synthesis import kinematics
from synthesis import quaternion as quat
from synthesis.pose import Pose

SK = actor.actor_skeleton()
IX = SK.index
HAND = IX(actor.ACTOR_HAND)


@pytest.fixture(scope="module")
def noisy() -> actor.DemoRecordings:
    return actor.record_demo(seed=7)


@pytest.fixture(scope="module")
def exact() -> actor.DemoRecordings:
    return actor.record_demo(seed=7, noise=False)


def all_poses(rec: actor.DemoRecordings) -> list[Pose]:
    return ([rec.hand.poses, rec.pedaling.poses] + [w.poses for w in rec.walks]
            + [r.poses for r in rec.reaches] + [a.poses for a in rec.alphabet.values()])


def limb_errors(pose: Pose) -> np.ndarray:
    par = SK.parents[1:]
    lengths = np.linalg.norm(pose.positions[..., 1:, :] - pose.positions[..., par, :], axis=-1)
    return np.asarray(lengths - SK.lengths[1:])


def knee_flexion(pose: Pose, side: str) -> np.ndarray:
    p = pose.positions
    thigh = p[..., IX(side + "Leg"), :] - p[..., IX(side + "UpLeg"), :]
    shin = p[..., IX(side + "Foot"), :] - p[..., IX(side + "Leg"), :]
    cos = (np.sum(thigh * shin, axis=-1) / np.linalg.norm(thigh, axis=-1)
           / np.linalg.norm(shin, axis=-1))
    return np.asarray(np.arccos(np.clip(cos, -1.0, 1.0)))


# --------------------------------------------------------------------------- skeleton


def test_skeleton_is_a_depth_first_humanoid() -> None:
    assert 20 <= SK.size <= 25
    assert SK.parents[0] == -1 and np.all(SK.parents[1:] < np.arange(1, SK.size))
    for name in (actor.ACTOR_HAND, actor.ACTOR_LEFT_HAND, actor.ACTOR_FOOT,
                 actor.ACTOR_LEFT_FOOT, actor.ACTOR_HEAD, "RightForeArm", "LeftUpLeg"):
        IX(name)
    assert IX("RightHandEnd") in SK.limbs
    assert SK.chain(HAND) == tuple(IX(n) for n in (
        "Hips", "Spine", "Spine1", "RightShoulder", "RightArm", "RightForeArm", "RightHand",
        "RightHandEnd"))


def test_identity_pose_stands_175_tall_on_the_ground_facing_z() -> None:
    pose = kinematics.forward(SK, quat.identity((SK.size,)), SK.offsets[0])
    y = pose.positions[:, 1]
    assert y.max() == pytest.approx(actor.ACTOR_HEIGHT, abs=0.01)
    assert y.min() == pytest.approx(0.0, abs=1e-9)
    for foot in (actor.ACTOR_FOOT, actor.ACTOR_LEFT_FOOT):
        assert pose.positions[IX(foot), 1] == pytest.approx(0.0, abs=1e-9)
        assert pose.positions[IX(foot), 2] > 0.05  # toes point forward (+Z)
    assert pose.positions[HAND, 0] < -0.1 < 0.1 < pose.positions[IX("LeftHandEnd"), 0]


def test_rest_pose_stands_with_arms_down() -> None:
    rest = actor.rest_pose()
    p = rest.positions
    assert p[:, 1].min() == pytest.approx(0.0, abs=1e-9)
    assert p[IX(actor.ACTOR_HEAD), 1] > 1.7
    for side in ("Left", "Right"):
        assert p[IX(side + "HandEnd"), 1] < p[IX(side + "Arm"), 1] - 0.65
    np.testing.assert_allclose(limb_errors(rest), 0.0, atol=1e-12)


# --------------------------------------------------------------------------- reach_pose


def test_reach_pose_hits_reachable_targets_within_a_millimetre() -> None:
    rng = np.random.default_rng(3)
    targets = rng.uniform([-0.35, 0.6, 0.2], [0.45, 1.6, 0.6], (500, 3))
    pose = actor.reach_pose(targets)
    assert pose.positions.shape == (500, SK.size, 3)
    assert pose.orientations.shape == (500, SK.size, 4)
    err = np.linalg.norm(pose.positions[:, HAND] - targets, axis=-1)
    assert err.max() < 1e-3
    np.testing.assert_allclose(limb_errors(pose), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pose.orientations, axis=-1), 1.0, atol=1e-12)
    # Feet stay planted flat on the ground.
    for foot in (actor.ACTOR_FOOT, actor.ACTOR_LEFT_FOOT):
        np.testing.assert_allclose(pose.positions[:, IX(foot), 1], 0.0, atol=1e-9)


def test_reach_pose_left_side_and_batch_shape() -> None:
    targets = np.array([[[0.2, 1.0, 0.4], [0.3, 1.3, 0.3]]])
    pose = actor.reach_pose(targets, side="left")
    assert pose.shape == (1, 2)
    np.testing.assert_allclose(pose.positions[..., IX("LeftHandEnd"), :], targets, atol=1e-6)


def test_low_target_bends_knees_and_back_and_moves_the_other_arm() -> None:
    both = actor.reach_pose(np.array([[-0.1, 0.6, 0.45], [-0.1, 1.5, 0.45]]))
    low, high = both[0], both[1]
    rest = actor.rest_pose()
    assert knee_flexion(low, "Right") > knee_flexion(high, "Right") + 0.5
    assert knee_flexion(low, "Left") > knee_flexion(high, "Left") + 0.5
    assert low.positions[0, 1] < high.positions[0, 1] - 0.1  # hips lower
    assert low.positions[0, 2] < high.positions[0, 2]  # and further back
    chest_up = quat.rotate(low.orientations[IX("Spine1")], np.array([0.0, 1.0, 0.0]))
    assert chest_up[2] > 0.4  # the trunk flexes forward
    # The left arm swings back and out relative to the chest for balance.
    def left_hand_in_chest(p: Pose) -> np.ndarray:
        c = IX("Spine1")
        return quat.rotate(quat.conjugate(p.orientations[c]),
                           p.positions[IX("LeftHandEnd")] - p.positions[c])
    moved = left_hand_in_chest(low) - left_hand_in_chest(rest)
    assert np.linalg.norm(moved) > 0.1
    assert moved[2] < -0.05 and moved[0] > 0.02


def test_head_looks_at_the_target() -> None:
    targets = np.array([[-0.3, 0.7, 0.3], [0.4, 1.6, 0.55], [-0.1, 1.1, 0.45]])
    pose = actor.reach_pose(targets)
    head = IX("Head")
    face = quat.rotate(pose.orientations[:, head], np.array([0.0, 0.0, 1.0]))
    to = targets - pose.positions[:, head]
    cos = np.sum(face * to, axis=-1) / np.linalg.norm(to, axis=-1)
    assert np.all(np.degrees(np.arccos(cos)) < 12.0)


def test_far_target_turns_and_leans_the_chest() -> None:
    both = actor.reach_pose(np.array([[-0.2, 1.2, 0.3], [0.4, 1.2, 0.6]]))
    near, far = both[0], both[1]
    def chest_front(p: Pose) -> np.ndarray:
        return quat.rotate(p.orientations[IX("Spine1")], np.array([0.0, 0.0, 1.0]))
    assert chest_front(far)[0] > chest_front(near)[0] + 0.2  # turned toward +X


def test_unreachable_target_points_the_arm_at_it() -> None:
    target = np.array([0.0, 1.3, 3.0])
    pose = actor.reach_pose(target)
    assert pose.positions.shape == (SK.size, 3)
    assert np.all(np.isfinite(pose.positions))
    shoulder, tip = pose.positions[IX("RightArm")], pose.positions[HAND]
    d = (tip - shoulder) / np.linalg.norm(tip - shoulder)
    aim = (target - shoulder) / np.linalg.norm(target - shoulder)
    assert d @ aim > 0.999


def _elbow_and_hand(targets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Elbow, fingertip and the elbow's bend direction (unit, perpendicular to the
    shoulder -> fingertip line) of ``reach_pose(targets)``."""
    p = actor.reach_pose(targets).positions
    shoulder, elbow, tip = p[..., IX("RightArm"), :], p[..., IX("RightForeArm"), :], p[..., HAND, :]
    d = (tip - shoulder) / np.linalg.norm(tip - shoulder, axis=-1, keepdims=True)
    off = elbow - shoulder
    n = off - np.sum(off * d, axis=-1, keepdims=True) * d
    return elbow, tip, n / np.linalg.norm(n, axis=-1, keepdims=True)


def test_elbow_follows_the_hand_smoothly_over_the_whole_box() -> None:
    # Every target of the hand box (x -0.33..0.43, y 0.6..1.6, z 0.25..0.55) and of the
    # reach goals (x from -0.4), 2 cm apart: a flip of the elbow's swivel shows as an elbow
    # step many times the hand's (it was 20x for a high, close hand).
    grid = np.mgrid[-0.4:0.431:0.02, 0.6:1.601:0.02, 0.25:0.551:0.02]
    targets = np.moveaxis(grid, 0, -1)
    elbow, tip, bend = _elbow_and_hand(targets)
    np.testing.assert_allclose(tip, targets, atol=1e-6)
    for axis in range(3):
        step_elbow = np.linalg.norm(np.diff(elbow, axis=axis), axis=-1)
        step_hand = np.linalg.norm(np.diff(tip, axis=axis), axis=-1)
        assert np.max(step_elbow / step_hand) < 3.0, axis
    # The elbow bends down (and out), never up over the shoulder-hand line.
    assert bend[..., 1].max() < -0.1


def test_high_close_hand_keeps_its_elbow() -> None:
    # The colleague's repro: 1 cm steps along a high line close to the chest.
    x = np.linspace(-0.33, 0.43, 77)
    targets = np.stack((x, np.full_like(x, 1.55), np.full_like(x, 0.25)), axis=-1)
    elbow, _, _ = _elbow_and_hand(targets)
    assert np.linalg.norm(np.diff(elbow, axis=0), axis=-1).max() < 0.025


def test_elbow_moves_smoothly_through_every_recorded_reach(
        exact: actor.DemoRecordings) -> None:
    fa = IX("RightForeArm")
    for r in exact.reaches + tuple(exact.alphabet.values()):
        dt = np.diff(r.times)
        p = r.poses.positions
        elbow = np.linalg.norm(np.diff(p[:, fa], axis=0), axis=-1) / dt
        hand = np.linalg.norm(np.diff(p[:, HAND], axis=0), axis=-1) / dt
        assert elbow.max() < 1.5 * hand.max()


def test_carried_pole_is_a_smooth_perpendicular_bend() -> None:
    ref = np.array([0.0, -0.5, np.sqrt(0.75)])
    bend = np.array([0.0, -np.sqrt(0.75), -0.5])
    side = np.array([-1.0, 0.0, 0.0])
    # At the reference direction the pole is the swivelled bend itself.
    at_ref = carried_pole(np.array([ref, 2.0 * ref]), ref, bend, side, np.array([0.0, np.pi / 2]))
    np.testing.assert_allclose(at_ref, [bend, side], atol=1e-12)
    rng = np.random.default_rng(5)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d = d[d @ ref > -0.5]                          # within 120 deg of the reference
    swivel = rng.uniform(-1.0, 1.0, d.shape[0])
    pole = carried_pole(d, ref, bend, side, swivel)
    np.testing.assert_allclose(np.linalg.norm(pole, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(pole * d, axis=-1), 0.0, atol=1e-12)
    # Lipschitz in the direction and the swivel: no flips anywhere in that cone.
    h = 1e-4
    kick = rng.normal(size=d.shape)
    moved = carried_pole(d + h * kick / np.linalg.norm(kick, axis=-1, keepdims=True), ref,
                         bend, side, swivel + h)
    assert np.linalg.norm(moved - pole, axis=-1).max() < 10.0 * h


@pytest.mark.parametrize("bad, message", [
    (np.zeros((4, 2)), r"Expected `targets` to have shape \(\.\.\., 3\), got \(4, 2\)"),
    (np.array([[np.nan, 1.0, 0.3]]), "finite"),
])
def test_reach_pose_validates_targets(bad: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        actor.reach_pose(bad)


def test_reach_pose_validates_side() -> None:
    with pytest.raises(ValueError, match="side"):
        actor.reach_pose(np.zeros(3), side="middle")


# --------------------------------------------------------------------------- all recordings


def test_recorded_poses_are_rigid_before_noise_and_within_noise_after(
        exact: actor.DemoRecordings, noisy: actor.DemoRecordings) -> None:
    for pose in all_poses(exact):
        np.testing.assert_allclose(limb_errors(pose), 0.0, atol=1e-9)
    errors = np.concatenate([limb_errors(p).ravel() for p in all_poses(noisy)])
    rms = np.sqrt(np.mean(errors ** 2))
    assert 0.5e-3 < rms < 2.5 * POSITION_NOISE
    assert np.abs(errors).max() < 0.012


def test_noise_is_small_and_orientations_stay_unit(
        exact: actor.DemoRecordings, noisy: actor.DemoRecordings) -> None:
    for e, n in zip(all_poses(exact), all_poses(noisy), strict=True):
        dp = np.linalg.norm(n.positions - e.positions, axis=-1)
        assert 0.5e-3 < np.sqrt(np.mean(dp ** 2)) < 4e-3
        dot = np.abs(np.sum(n.orientations * e.orientations, axis=-1))
        angle = 2.0 * np.degrees(np.arccos(np.clip(dot, 0.0, 1.0)))
        assert angle.max() < 2.0
        np.testing.assert_allclose(np.linalg.norm(n.orientations, axis=-1), 1.0, atol=1e-9)


def test_recordings_are_deterministic_by_seed(noisy: actor.DemoRecordings) -> None:
    again = actor.record_demo(seed=7)
    for a, b in zip(all_poses(noisy), all_poses(again), strict=True):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.orientations, b.orientations)
    other = actor.record_hand_planes(seed=8)
    assert not np.array_equal(other.params, noisy.hand.params)
    assert not np.array_equal(actor.record_walks(seed=8)[0].times, noisy.walks[0].times)


def test_timed_recordings_are_irregularly_sampled(noisy: actor.DemoRecordings) -> None:
    takes = ([w.times for w in noisy.walks] + [r.times for r in noisy.reaches]
             + [a.times for a in noisy.alphabet.values()])
    for times in takes:
        dt = np.diff(times)
        assert np.all(dt > 0)
        assert np.median(dt) == pytest.approx(1.0 / 120.0, rel=0.15)
        assert dt.std() > 0.1 / 120.0  # not a uniform clock


# --------------------------------------------------------------------------- hand planes


def test_hand_planes_shapes_and_line_structure(noisy: actor.DemoRecordings) -> None:
    h = noisy.hand
    m = h.params.shape[0]
    assert h.params.shape == (m, 3) == h.targets.shape and m == 4 * 5 * 10
    assert h.poses.positions.shape == (m, SK.size, 3)
    assert h.plane.shape == h.line.shape == (m,)
    assert set(h.plane.tolist()) == {0, 1, 2, 3} and set(h.line.tolist()) == set(range(5))
    np.testing.assert_allclose(h.targets[:, 2], h.depths[h.plane])
    np.testing.assert_allclose(h.targets[:, 1], h.heights[h.line])
    # Params are read from the noisy poses: near the targets but not equal to them.
    err = np.linalg.norm(h.params - h.targets, axis=-1)
    assert 0.0 < err.min() and err.max() < 0.01
    np.testing.assert_array_equal(h.params, h.poses.positions[:, HAND])
    x = h.targets[:, 0].reshape(4, 5, 10)
    assert np.all(np.diff(x, axis=-1) > 0)
    assert x.min() <= -0.3 and x.max() >= 0.4
    steps = np.diff(x, axis=-1)
    assert steps.std() > 0.005  # irregular positions along each line


# --------------------------------------------------------------------------- pedaling


def test_pedaling_rings_and_feet_pi_apart(exact: actor.DemoRecordings,
                                          noisy: actor.DemoRecordings) -> None:
    p = exact.pedaling
    assert p.params.shape == (72, 3) == p.left.shape
    np.testing.assert_allclose(p.params[:, 0], p.rows[p.row], atol=1e-9)
    np.testing.assert_allclose(p.params[:, 1], p.radii[p.ring], atol=1e-9)
    np.testing.assert_allclose(p.left[:, 0], -p.params[:, 0], atol=1e-9)
    np.testing.assert_allclose(p.left[:, 1], p.params[:, 1], atol=1e-9)
    apart = np.angle(np.exp(1j * (p.left[:, 2] - p.params[:, 2] - np.pi)))
    np.testing.assert_allclose(apart, 0.0, atol=1e-9)
    nominal = 2 * np.pi * p.step / 8
    off = np.angle(np.exp(1j * (p.params[:, 2] - nominal)))
    assert 0.0 < np.abs(off).max() <= 0.06 + 1e-9
    n = noisy.pedaling
    apart = np.angle(np.exp(1j * (n.left[:, 2] - n.params[:, 2] - np.pi)))
    assert np.abs(apart).max() < 0.08
    assert np.abs(n.params[:, 1] - n.radii[n.ring]).max() < 0.01


def test_pedaling_actor_sits_with_hands_on_the_bars(exact: actor.DemoRecordings) -> None:
    pos = exact.pedaling.poses.positions
    np.testing.assert_allclose(pos[:, 0], np.broadcast_to((0.0, 0.90, -0.05), (72, 3)))
    np.testing.assert_allclose(pos[:, HAND], np.broadcast_to((-0.22, 1.0, 0.55), (72, 3)),
                               atol=1e-6)


# --------------------------------------------------------------------------- walks


def test_walk_recordings_shapes_and_timing(noisy: actor.DemoRecordings) -> None:
    walks = noisy.walks
    assert [w.slope_deg for w in walks] == [-10.0, -5.0, 0.0, 5.0, 10.0]
    for w in walks:
        t = w.times.shape[0]
        assert w.poses.positions.shape == (t, SK.size, 3)
        assert w.contact.shape == (t, 2)
        assert w.times[0] == 0.0 and w.duration < w.times[-1] < 1.2 * w.duration
        np.testing.assert_allclose(w.displacement,
                                   (0.0, w.stride * np.tan(w.slope), w.stride))
    level = walks[2]
    assert level.duration == pytest.approx(1.05)
    durations = [w.duration for w in walks]
    assert durations[2] < durations[3] < durations[4] == pytest.approx(1.3, abs=0.05)
    strides = [w.stride for w in walks]
    assert strides[4] < strides[3] < strides[2] < strides[0]


def test_walk_root_travels_forward_and_up_the_slope(noisy: actor.DemoRecordings) -> None:
    for w in noisy.walks:
        root = w.poses.positions[:, 0]
        assert root[-1, 2] - root[0, 2] == pytest.approx(w.stride * w.times[-1] / w.duration,
                                                         abs=0.05)
        height = root[:, 1] - root[:, 2] * np.tan(w.slope)
        assert 0.85 < height.min() and height.max() < 1.0


def test_walk_cycle_closes_with_one_displacement() -> None:
    for slope in (-10.0, 0.0, 10.0):
        duration, stride = gait_cycle(slope)
        t = np.linspace(0.0, duration, 50)
        a, ca = walk_poses(t, slope)
        b, cb = walk_poses(t + duration, slope)
        disp = np.array([0.0, stride * np.tan(np.radians(slope)), stride])
        np.testing.assert_allclose(b.positions, a.positions + disp, atol=1e-9)
        assert Pose(b.positions - disp, b.orientations).allclose(a, atol=1e-9)
        np.testing.assert_array_equal(ca, cb)


def test_feet_plant_on_the_sloped_ground(noisy: actor.DemoRecordings) -> None:
    for w in noisy.walks:
        tan = np.tan(w.slope)
        for k, foot in enumerate((actor.ACTOR_LEFT_FOOT, actor.ACTOR_FOOT)):
            ball = w.poses.positions[:, IX(foot)]
            above = ball[:, 1] - ball[:, 2] * tan
            stance = w.contact[:, k]
            assert 0.4 < stance.mean() < 0.8
            assert np.abs(above[stance]).max() < 0.02
            assert above[~stance].max() > 0.04  # the foot lifts in swing
            # A planted foot does not slide (beyond capture noise).
            z = ball[stance, 2]
            runs = np.split(z, np.flatnonzero(np.diff(np.flatnonzero(stance)) > 1) + 1)
            assert max(np.ptp(r) for r in runs if r.size) < 0.015


def test_uphill_walk_flexes_more_and_leans_forward(exact: actor.DemoRecordings) -> None:
    def mean_knee(w: actor.WalkRecording) -> float:
        return float(knee_flexion(w.poses, "Right").mean())
    def lean(w: actor.WalkRecording) -> float:
        up = quat.rotate(w.poses.orientations[:, IX("Spine1")], np.array([0.0, 1.0, 0.0]))
        return float(np.mean(up[:, 2]))
    down, level, up = exact.walks[0], exact.walks[2], exact.walks[4]
    assert mean_knee(up) > mean_knee(level)
    assert lean(up) > lean(level) > lean(down)


# --------------------------------------------------------------------------- reaches


def test_reaches_are_two_timed_segments_with_contact(exact: actor.DemoRecordings,
                                                     noisy: actor.DemoRecordings) -> None:
    reaches = exact.reaches
    assert len(reaches) == 18
    goals = np.array([r.goal for r in reaches])
    assert len(np.unique(goals[:, 2])) == 2 and len(np.unique(goals[:, 0])) == 3
    rest = actor.rest_pose()
    for r in reaches:
        t = r.times.shape[0]
        b0, b, b1 = r.boundaries
        assert b0 == 0 and b1 == t - 1 and 0 < b < t - 1
        assert r.times[-1] == pytest.approx(r.durations.sum())
        assert r.times[b] == pytest.approx(r.durations[0], abs=1.0 / 120.0)
        assert r.durations[0] != r.durations[1]
        np.testing.assert_allclose(r.params, r.goal, atol=1e-4)
        tip = r.poses.positions[:, HAND]
        speed = np.linalg.norm(np.diff(tip, axis=0), axis=-1) / np.diff(r.times)
        assert speed[b - 1:b + 1].max() < 0.05 * speed.max()
        assert r.poses[0].allclose(rest, atol=1e-9) and r.poses[-1].allclose(rest, atol=1e-9)
    for r in noisy.reaches:
        assert np.linalg.norm(r.params - r.goal) < 0.01


def test_reach_durations_grow_with_distance(exact: actor.DemoRecordings) -> None:
    rest = actor.rest_pose().positions[HAND]
    dist = np.array([np.linalg.norm(r.goal - rest) for r in exact.reaches])
    out = np.array([r.durations[0] for r in exact.reaches])
    order = np.argsort(dist)
    assert np.all(np.diff(out[order]) > 0)
    assert out.max() - out.min() > 0.1


# --------------------------------------------------------------------------- alphabet


def test_alphabet_has_26_single_stroke_letters() -> None:
    strokes = actor.letter_strokes()
    assert sorted(strokes) == [chr(c) for c in range(ord("a"), ord("z") + 1)]
    for letter, s in strokes.items():
        assert s.ndim == 2 and s.shape[1] == 2 and s.shape[0] >= 10, letter
        steps = np.linalg.norm(np.diff(s, axis=0), axis=-1)
        assert steps.max() <= MAX_STEP + 1e-12 and steps.min() > 0, letter  # one stroke
        assert s[:, 1].min() >= -1e-9 and s[:, 1].max() <= 1.0 + 1e-9, letter
        assert s[:, 0].min() >= -1e-9, letter
        assert actor.advance(letter) > s[:, 0].max()
    np.testing.assert_allclose(strokes["o"][0], strokes["o"][-1], atol=1e-9)  # closed loop
    assert actor.advance(" ") > 0 and actor.advance("A") == actor.advance("a")
    with pytest.raises(ValueError, match="No stroke"):
        actor.advance("#")
    with pytest.raises(ValueError, match="one character"):
        actor.advance("ab")


def test_alphabet_recording_writes_on_the_board(exact: actor.DemoRecordings,
                                                noisy: actor.DemoRecordings) -> None:
    assert sorted(noisy.alphabet) == sorted(actor.letter_strokes())
    strokes = actor.letter_strokes()
    for letter, rec in exact.alphabet.items():
        t = rec.times.shape[0]
        assert rec.positions.shape == (t, 3) == rec.path.shape
        assert rec.poses.positions.shape == (t, SK.size, 3)
        np.testing.assert_allclose(rec.path[:, 2], actor.BOARD_ORIGIN[2])
        np.testing.assert_allclose(rec.positions, rec.path, atol=1e-6)
        ends = actor.board_to_world(strokes[letter][[0, -1]])
        np.testing.assert_allclose(rec.path[[0, -1]], ends, atol=1e-9)
        height = np.ptp(rec.path[:, 1])
        assert height <= actor.LETTER_HEIGHT + 1e-9
    for rec in noisy.alphabet.values():
        assert np.linalg.norm(rec.positions - rec.path, axis=-1).max() < 0.01


def test_board_to_world_maps_em_to_the_actors_right_and_up() -> None:
    p = actor.board_to_world(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
                             origin=(0.0, 1.0, 0.5), height=0.1)
    np.testing.assert_allclose(p, [[0.0, 1.0, 0.5], [-0.1, 1.0, 0.5], [0.0, 1.1, 0.5]])
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        actor.board_to_world(np.zeros(3))
