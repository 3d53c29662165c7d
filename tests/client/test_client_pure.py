"""Pure client parts: cache files, clock estimation, mirror, animator, continuity, scripts."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from client.animator import Animator
from client.cache import DatabaseCache, default_cache_dir
from client.clock import ClockSync
from client.continuity import continue_params, quantize, start_motion
from client.mirror import Mirror
from client.script import parse_script
from protocol import Placement, Snapshot, Spec, TickBatch
from tests.worlds import tiny_database


@pytest.fixture(scope="module")
def animator() -> Animator:
    return Animator(tiny_database())


def _spec(avatar: int, motion: int, params: tuple[float, ...], t0: float,
          x: float = 0.0, z: float = 0.0, heading: float = 0.0) -> Spec:
    return quantize(Spec(avatar=avatar, motion=motion, params=params, t0=t0,
                         placement=Placement(x=x, z=z, heading=heading), text=""))


# ------------------------------------------------------------------------ cache


def test_cache_roundtrip_and_hashes(tmp_path: Path) -> None:
    cache = DatabaseCache(tmp_path / "c")
    assert cache.hashes() == [] and cache.get(b"\0" * 32) is None
    digest = cache.put(b"MARIONET")
    assert digest == hashlib.sha256(b"MARIONET").digest()
    assert (tmp_path / "c" / digest.hex()).read_bytes() == b"MARIONET"
    assert cache.get(digest) == b"MARIONET" and cache.hashes() == [digest]
    assert [p.name for p in (tmp_path / "c").iterdir()] == [digest.hex()]  # no temp left


def test_cache_corrupt_file_is_deleted(tmp_path: Path) -> None:
    cache = DatabaseCache(tmp_path)
    digest = cache.put(b"some database bytes")
    (tmp_path / digest.hex()).write_bytes(b"some database bytez")
    assert cache.get(digest) is None
    assert not (tmp_path / digest.hex()).exists() and cache.hashes() == []


def test_cache_ignores_temp_files_and_replaces_atomically(tmp_path: Path) -> None:
    cache = DatabaseCache(tmp_path)
    (tmp_path / ".abcd.tmp").write_bytes(b"torn write")
    (tmp_path / "notes.txt").write_bytes(b"x")
    a = cache.put(b"A" * 1000)
    assert cache.put(b"A" * 1000) == a  # a second writer replaces, never tears
    assert cache.hashes() == [a] and cache.get(a) == b"A" * 1000


def test_cache_default_locations(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    env = {"HOME": "/home/u"}
    assert default_cache_dir(env, "linux") == Path("/home/u/.cache/marionet")
    assert default_cache_dir({**env, "XDG_CACHE_HOME": "/x"}, "linux") == Path("/x/marionet")
    assert default_cache_dir(env, "darwin") == Path("/home/u/Library/Caches/marionet")
    assert default_cache_dir({**env, "LOCALAPPDATA": "C:/L"}, "win32") == Path(
        "C:/L/marionet/Cache")
    assert default_cache_dir({**env, "MARIONET_CACHE_DIR": str(tmp_path)}, "linux") == tmp_path
    monkeypatch.setenv("MARIONET_CACHE_DIR", str(tmp_path / "env"))
    assert DatabaseCache().directory == tmp_path / "env"
    assert DatabaseCache(tmp_path / "arg").directory == tmp_path / "arg"


# ------------------------------------------------------------------------ clock


def test_clock_offset_prefers_low_round_trip() -> None:
    true_offset = 100.0  # server = local + 100
    sync = ClockSync(window=8, clock=lambda: 0.0)
    assert sync.offset == 0.0 and not sync.synchronized
    sync.seed(server_time=110.0, local_time=10.0)
    assert sync.offset == pytest.approx(100.0)
    # (send, up delay, server hold, down delay): asymmetric, queued samples are biased.
    for t0, up, hold, down in [(1.0, 0.200, 0.001, 0.010), (2.0, 0.004, 0.001, 0.004),
                               (3.0, 0.010, 0.002, 0.300)]:
        t1 = t0 + up + true_offset
        t2 = t1 + hold
        t3 = t2 - true_offset + down
        sync.add(t0, t1, t2, t3)
    assert sync.round_trip == pytest.approx(0.008)
    assert sync.offset == pytest.approx(true_offset, abs=1e-9)
    assert sync.server_time(5.0) == pytest.approx(105.0)


def test_clock_window_forgets_old_samples_and_schedule() -> None:
    sync = ClockSync(window=2, burst=3, burst_interval=0.05, interval=2.0)
    sync.add(0.0, 10.0, 10.0, 0.001)        # rtt 1 ms, offset ~10
    sync.add(1.0, 21.0, 21.0, 1.010)        # rtt 10 ms, offset ~20
    assert sync.offset == pytest.approx(10.0, abs=0.01)
    sync.add(2.0, 22.0, 22.0, 2.010)        # the 1 ms sample leaves the window
    assert sync.offset == pytest.approx(20.0, abs=0.01)
    assert [sync.next_ping_delay(n) for n in range(5)] == [0.0, 0.05, 0.05, 2.0, 2.0]


# ----------------------------------------------------------------------- mirror


def test_mirror_resolves_unchanged_fields_and_leaves() -> None:
    mirror = Mirror()
    mirror.apply_snapshot(Snapshot(specs=[_spec(4, 1, (2.0,), 1.0, x=1.5), _spec(2, 0, (0, 1, .3), 0.5)]))
    assert list(mirror) == [2, 4] and mirror.columns().ids.tolist() == [2, 4]
    tick = TickBatch(server_time=2.0, specs=[Spec(avatar=4, motion=3, params=(0.0, 1.0), t0=2.0)])
    assert mirror.apply_tick(tick, reference=2.0) == 1
    state = mirror[4]
    assert state.spec.placement == Placement(x=1.5, z=0.0, heading=0.0) and state.spec.text == ""
    assert state.previous is not None and state.previous.motion == 1 and state.since == 2.0
    version = mirror.version
    assert mirror.apply_tick(tick, reference=2.0) == 0 and mirror.version == version  # echo
    cols = mirror.columns()
    assert cols.place[1, 0] == 1.5 and cols.motion.tolist() == [0, 3] and cols.has_prev[1]
    assert mirror.remove(2) and not mirror.remove(2)
    assert mirror.columns().ids.tolist() == [4] and mirror.columns().motion.tolist() == [3]


def test_mirror_unwraps_t0() -> None:
    mirror = Mirror()
    wrap = 2**32 / 1000.0
    mirror.apply_spec(Spec(avatar=1, motion=1, params=(0.0,), t0=5.0), reference=wrap + 6.0)
    assert mirror[1].spec.t0 == pytest.approx(wrap + 5.0)


# --------------------------------------------------------------------- animator


def test_poses_are_a_pure_function_of_specs_and_time(animator: Animator) -> None:
    specs = [_spec(a, a % 4, (0.1, 1.0, 0.3)[: tiny_database().motions[a % 4].params],
                   0.25 * a, x=a, z=-a, heading=0.3 * a) for a in range(12)]
    one, two = Mirror(), Mirror()
    one.apply_specs(specs)
    two.apply_specs(reversed(specs))
    a, b = animator.poses(one, 7.25), animator.poses(two, 7.25)
    assert a.positions.dtype == np.float32 and a.positions.shape == (12, 6, 3)
    assert np.array_equal(a.ids, b.ids)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.orientations, b.orientations)
    assert np.allclose(np.linalg.norm(a.orientations, axis=-1), 1.0, atol=1e-5)
    assert not np.allclose(animator.poses(one, 7.5).positions, a.positions)


def test_placement_heading_and_travel(animator: Animator) -> None:
    mirror = Mirror()
    mirror.apply_spec(_spec(1, 1, (0.0,), 0.0, x=2.0, z=3.0, heading=np.pi / 2))
    # Whole cycles of travel (model +Z, 1.2 m a cycle) turn into world +X at heading pi/2.
    d = animator.timing(1, (0.0,))[0][0]
    p0 = animator.poses(mirror, 0.25 * d).positions[0, 0]
    p2 = animator.poses(mirror, 2.25 * d).positions[0, 0]
    assert np.allclose(p2 - p0, [2.4, 0.0, 0.0], atol=1e-4)


def _max_jump(animator: Animator, mirror: Mirror, times: np.ndarray,
              change: int, update: object) -> float:
    prev, worst = None, 0.0
    for k, at in enumerate(times):
        if k == change:
            update(mirror, float(at))  # type: ignore[operator]
        pos = animator.poses(mirror, float(at)).positions
        if prev is not None:
            worst = max(worst, float(np.abs(pos - prev).max()))
        prev = pos
    return worst


def test_cross_fade_is_continuous(animator: Animator) -> None:
    times = 3.3 + np.arange(40) / 60.0
    start = _spec(1, 1, (0.0,), 0.0, x=1.0)

    def switch(mirror: Mirror, at: float) -> None:
        new = start_motion(animator, mirror[1].spec, 3, (0.0, 1.1), at)
        mirror.apply_spec(quantize(new.model_copy(update={"avatar": 1})))

    faded = Mirror()
    faded.apply_spec(start)
    jump = _max_jump(animator, faded, times, 10, switch)
    hard = Animator(tiny_database(), blend_time=0.0)
    cut = Mirror()
    cut.apply_spec(start)
    cut_jump = _max_jump(hard, cut, times, 10, switch)
    assert jump < 0.05 < cut_jump


def test_set_params_has_no_pops(animator: Animator) -> None:
    start = _spec(1, 1, (0.0,), 1.0, x=1.0, z=2.0, heading=0.5)
    times = 1.0 + np.arange(306, 330) / 60.0  # mid-cycle, away from the data's wrap

    def smooth(mirror: Mirror, at: float) -> None:
        mirror.apply_spec(quantize(continue_params(animator, mirror[1].spec, (0.5,), at)))

    def naive(mirror: Mirror, at: float) -> None:
        spec = mirror[1].spec
        mirror.apply_spec(quantize(spec.model_copy(update={"params": (0.5,), "t0": at})))

    still, ok, bad = Mirror(), Mirror(), Mirror()
    for m in (still, ok, bad):
        m.apply_spec(start)
    # The figure walks: consecutive frames differ by its own motion. A change of params
    # may add a little to that (the limbs move to the new example), never a pop.
    steady = _max_jump(animator, still, times, -1, smooth)
    assert _max_jump(animator, ok, times, 12, smooth) < steady + 0.02
    assert _max_jump(animator, bad, times, 12, naive) > steady + 0.5


def test_continue_params_keeps_t0_valid_near_time_zero(animator: Animator) -> None:
    spec = _spec(1, 1, (0.0,), 0.0)
    new = continue_params(animator, spec, (10.0,), 0.01)
    assert new.t0 >= 0.0 and new.text is None
    before = Mirror()
    before.apply_spec(spec)
    after = Mirror()
    after.apply_spec(quantize(new))
    gap = np.abs(animator.poses(before, 0.01).positions - animator.poses(after, 0.01).positions)
    assert gap.max() < 0.3  # the param change itself moves limbs; the root must not jump far


# ----------------------------------------------------------------------- script


def test_script_parsing() -> None:
    text = '# demo\n{"at": 2.0, "params": [5]}\n\n{"at": 0, "motion": "walk", "params": [1]}\n'
    actions = parse_script(text)
    assert [a.at for a in actions] == [0.0, 2.0] and actions[0].motion == "walk"
    assert parse_script('[{"at": 1, "placement": [1, 2, 3]}]')[0].placement == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match="line 1"):
        parse_script('{"at": -1, "motion": "walk"}')
    with pytest.raises(ValueError, match="unknown keys"):
        parse_script('{"at": 1, "speed": 3}')


def test_negative_params_are_values_not_options() -> None:
    from client.cli import build_parser, joined_params

    argv = ["ws://127.0.0.1:1", "--motion", "pedal", "--params", "-0.1,0.15,1", "--quiet"]
    args = build_parser().parse_args(joined_params(argv))
    assert args.params == "-0.1,0.15,1" and args.quiet
    assert joined_params(["--params"]) == ["--params"]  # argparse then reports it missing
