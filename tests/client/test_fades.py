"""Cross-fades on the demo world: restarts, text changes and switches during a fade.

Each scenario drives one avatar the way ``World`` does (``start_motion`` / ``continue_params``,
then ``quantize``, then the mirror as the server relays it) and measures the largest
one-frame jump of any segment at 60 frames/s.  The figure's own motion moves it a few
millimetres a frame; a hard cut moves it decimetres.  Without the fix (a same-motion restart was a hard cut,
a switch during a fade cut the fade) these scenarios measured: reach restart 0.58 m,
text change 0.15 m, helix restart 0.41 m, walk -> reach -> hand -> reach 0.61 m; a
steady walk 0.02 m.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from client.animator import Animator
from client.continuity import continue_params, quantize, start_motion
from client.mirror import Mirror
from motion_db.demo import demo_database
from protocol import Placement, Spec

FPS = 60.0
# A frame's own motion stays far below this; the cuts above are 5-10 times larger.
BOUND = 0.05

Action = Callable[[Spec | None, float], Spec]


@pytest.fixture(scope="module")
def animator() -> Animator:
    return Animator(demo_database())


def _mirror(animator: Animator) -> Mirror:
    return Mirror(animator.kinds)


def _start(animator: Animator, name: str, params: tuple[float, ...],
           text: str | None = None) -> Action:
    motion = demo_database().index(name)

    def act(current: Spec | None, now: float) -> Spec:
        spec = start_motion(animator, current, motion, params, now, text=text)
        if text is None and current is not None and current.motion == motion:
            spec = spec.model_copy(update={"text": current.text})
        return spec
    return act


def _run(animator: Animator, mirror: Mirror, script: list[tuple[float, Action]],
         until: float) -> float:
    """Apply ``script`` (server time, action) from server time 1.0 for ``until`` seconds
    and return the largest pop, metres: the largest second difference of any segment's
    position over consecutive frames (a cut of d metres shows as about d; smooth motion,
    even a swinging foot, stays at millimetres)."""
    times = np.arange(int(until * FPS)) / FPS + 1.0
    pending = sorted(script, key=lambda s: s[0])
    frames = []
    for at in times.tolist():
        while pending and pending[0][0] <= at:
            _, act = pending.pop(0)
            state = mirror.get(1)
            spec = act(state.spec if state is not None else None, at)
            mirror.apply_spec(quantize(spec.model_copy(update={"avatar": 1})))
        frames.append(animator.poses(mirror, at).positions[0])
    pos = np.stack(frames[1:])  # the first frame is before any avatar exists
    return float(np.abs(pos[2:] - 2.0 * pos[1:-1] + pos[:-2]).max())


def _first(animator: Animator) -> Action:
    def act(current: Spec | None, now: float) -> Spec:
        return Spec(avatar=1, motion=0, params=(0.0, 1.1, 0.4), t0=now,
                    placement=Placement(x=0.0, z=0.0, heading=0.0), text="")
    return act


def test_restarting_a_reach_fades(animator: Animator) -> None:
    script = [(1.0, _first(animator)),
              (1.5, _start(animator, "reach", (0.1, 1.3, 0.5))),
              (2.2, _start(animator, "reach", (-0.3, 0.9, 0.35)))]  # mid-reach
    assert _run(animator, _mirror(animator), script, 3.0) < BOUND


def test_changing_the_text_fades(animator: Animator) -> None:
    params = (0.0, 1.1, 0.45, 0.1)
    script = [(1.0, _first(animator)),
              (1.5, _start(animator, "chalkboard", params, text="hello world")),
              (3.0, _start(animator, "chalkboard", params, text="marionet"))]
    assert _run(animator, _mirror(animator), script, 2.6) < BOUND


def test_restarting_a_helix_fades(animator: Animator) -> None:
    script = [(1.0, _first(animator)),
              (1.5, _start(animator, "helix", (0.05, 1.1, 0.4, 0.08, 0.1, 2.0))),
              (2.6, _start(animator, "helix", (0.15, 1.3, 0.35, 0.15, 0.2, 3.0)))]
    assert _run(animator, _mirror(animator), script, 3.5) < BOUND


def test_a_switch_during_a_fade_fades_from_the_blended_pose(animator: Animator) -> None:
    script = [(1.0, _start(animator, "walk", (0.0,))),
              (2.0, _start(animator, "reach", (0.1, 1.3, 0.5))),
              (2.1, _start(animator, "hand", (0.3, 1.5, 0.3))),
              (2.2, _start(animator, "reach", (-0.3, 0.9, 0.35)))]
    assert _run(animator, _mirror(animator), script, 3.0) < BOUND


def test_more_switches_than_levels_stay_bounded(animator: Animator) -> None:
    # Clicks faster than the fade: the chain is bounded; dropping its oldest level,
    # whose weight by then is small, may move the figure a little, never a full cut.
    script = [(1.0, _first(animator))] + [
        (1.5 + 0.05 * k, _start(animator, "reach", (-0.4 + 0.1 * (k % 7), 0.8 + 0.1 * k, 0.4)))
        for k in range(7)]
    assert _run(animator, _mirror(animator), script, 2.5) < 2 * BOUND


def test_params_change_of_a_walk_stays_continuous(animator: Animator) -> None:
    walk = demo_database().index("walk")

    def slope(value: float) -> Action:
        def act(current: Spec | None, now: float) -> Spec:
            assert current is not None and current.motion == walk
            return continue_params(animator, current, (value,), now)
        return act

    # A slider dragged right after the switch to walking: the fade from the hand pose
    # goes on while the params change (continuous changes never restart a fade).
    script = [(1.0, _first(animator)), (1.5, _start(animator, "walk", (0.0,)))] + [
        (1.55 + 0.05 * k, slope(1.0 * k)) for k in range(8)]
    mirror = _mirror(animator)
    assert _run(animator, mirror, script, 2.5) < BOUND
    state = mirror[1]
    assert len(state.chain) == 1 and state.since == pytest.approx(1.5, abs=1e-3)


def test_fades_are_a_pure_function_of_the_spec_history(animator: Animator) -> None:
    script = [(1.0, _start(animator, "walk", (0.0,))),
              (1.2, _start(animator, "reach", (0.1, 1.3, 0.5))),
              (1.3, _start(animator, "chalkboard", (0.0, 1.1, 0.45, 0.1), text="hi"))]
    one, two = _mirror(animator), _mirror(animator)
    _run(animator, one, script, 0.5)
    _run(animator, two, script, 0.5)
    for at in (1.31, 1.4, 1.55, 2.0):
        a, b = animator.poses(one, at), animator.poses(two, at)
        assert np.array_equal(a.positions, b.positions)
        assert np.array_equal(a.orientations, b.orientations)
    assert len(one[1].chain) == 2
