"""The database archive: round trips within the stated errors, determinism, refusals."""

from __future__ import annotations

import hashlib
import json
import struct
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion_db import ArchiveError, Database, dumps, load, loads, save
from motion_db.archive import (
    FORMAT_VERSION,
    MAGIC,
    ORIENTATION_ERROR,
    POSITION_ERROR_FRACTION,
    content_hash,
)
from motion_db.errors import MotionDbError
from synthesis import quaternion as qt
from synthesis.grid import Axis, Grid
from synthesis.motion import MotionType
from synthesis.skeleton import Skeleton

S = 6


def _unit_quats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return qt.normalize(rng.normal(size=shape + (4,))).astype(np.float32)


def _motion(rng: np.random.Generator, name: str, kind: str, axes: tuple[Axis, ...],
            samples: int, k: int = 0) -> MotionType:
    grid = Grid(axes)
    g = grid.shape
    bounds = {"pose": (0,), "cyclic": (0, samples)}.get(
        kind, tuple(np.linspace(0, samples - 1, k + 1).astype(int)))
    k = {"pose": 0, "cyclic": 1}.get(kind, k)
    disp = rng.normal(size=g + (3,)) if kind == "cyclic" else np.zeros(g + (3,))
    pos = rng.uniform(-2.0, 2.0, g + (samples, S, 3)) + rng.normal(0, 3, 3)
    return MotionType(
        name=name, kind=kind, grid=grid,  # type: ignore[arg-type]
        positions=pos.astype(np.float32),
        orientations=_unit_quats(rng, g + (samples, S)),
        durations=rng.uniform(0.2, 3.0, g + (k,)).astype(np.float32), boundaries=bounds,
        displacement=disp.astype(np.float32), effectors=(S - 1, 2), metadata={"source": f"{name}.bvh", "é": "ü"})


def make_db(seed: int = 0) -> Database:
    """Two motion types of each kind, periodic and linear axes, extra arrays and bytes."""
    rng = np.random.default_rng(seed)
    skeleton = Skeleton([f"s{i}" for i in range(S)], [-1, 0, 1, 2, 1, 4],
                        rng.normal(0, 0.3, (S, 3)))
    angle = Axis("angle", 0.0, 2 * np.pi, 6, periodic=True, unit="rad")
    motions = (
        _motion(rng, "hand", "pose", (Axis("x", -0.5, 0.5, 3, unit="m"), Axis("y", 0, 1, 2)), 1),
        _motion(rng, "lean", "pose", (angle,), 1),
        _motion(rng, "walk", "cyclic", (Axis("slope", -0.3, 0.3, 5, edge="extrapolate"),), 12),
        _motion(rng, "pedal", "cyclic", (Axis("r", 0.1, 0.3, 2), angle), 8),
        _motion(rng, "reach", "segmented",
                (Axis("x", 0, 1, 3, interpolation="cubic"), Axis("y", 0, 1, 2, edge="error")),
                9, k=2),
        _motion(rng, "wave", "segmented", (angle,), 7, k=3),
    )
    arrays: dict[str, np.ndarray] = {
        "strokes": rng.normal(size=(26, 10, 2)).astype(np.float32),
        "counts": rng.integers(-5, 5, 26, dtype=np.int64),
        "mask": rng.random((4, 4)) > 0.5,
        "half": rng.normal(size=3).astype(np.float16),
        "scalar": np.array(3.25),
        "empty": np.zeros((0, 3), dtype=np.uint8),
    }
    extras = {"alphabet.json": b'{"a": [0, 1]}', "blank": b""}
    return Database(skeleton, motions, {"title": "test", "build": "seed 0"}, arrays, extras)


@pytest.fixture(scope="module")
def db() -> Database:
    return make_db()


@pytest.fixture(scope="module")
def data(db: Database) -> bytes:
    return dumps(db)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (radians) between unit quaternions, accurate for small angles."""
    r = qt.multiply(qt.conjugate(a.astype(np.float64)), b.astype(np.float64))
    angle: np.ndarray = 2.0 * np.arctan2(np.linalg.norm(r[..., :3], axis=-1), np.abs(r[..., 3]))
    return angle


def _assert_same_except_poses(a: Database, b: Database) -> None:
    assert a.skeleton == b.skeleton
    assert a.metadata == b.metadata and a.extras == b.extras
    assert a.arrays.keys() == b.arrays.keys()
    for k, arr in a.arrays.items():
        assert b.arrays[k].dtype == arr.dtype and b.arrays[k].shape == arr.shape
        np.testing.assert_array_equal(b.arrays[k], arr)
    assert a.names == b.names and a.catalogue() == b.catalogue()
    for m, n in zip(a.motions, b.motions):
        assert (n.kind, n.grid, n.boundaries, n.effectors, n.metadata) == (
            m.kind, m.grid, m.boundaries, m.effectors, m.metadata)
        np.testing.assert_array_equal(n.durations, m.durations)
        np.testing.assert_array_equal(n.displacement, m.displacement)
        assert n.positions.dtype == n.orientations.dtype == np.float32
        assert n.positions.shape == m.positions.shape
        assert n.orientations.shape == m.orientations.shape


def test_quantised_round_trip_within_stated_errors(db: Database, data: bytes) -> None:
    back = loads(data)
    _assert_same_except_poses(db, back)
    for m, n in zip(db.motions, back.motions):
        p = m.positions.astype(np.float64).reshape(-1, 3)
        extent = p.max(axis=0) - p.min(axis=0)
        err = np.abs(n.positions.astype(np.float64).reshape(-1, 3) - p)
        # Stated bound plus float32 rounding of the decoded value (half an ulp).
        bound = extent * POSITION_ERROR_FRACTION + np.abs(p) * 2.0**-24 + 1e-12
        assert np.all(err <= bound), m.name
        assert err.max() > 0  # it really is quantised, so the bound is what is tested
        np.testing.assert_allclose(np.linalg.norm(n.orientations, axis=-1), 1.0, atol=1e-6)
        assert _angle(m.orientations, n.orientations).max() <= ORIENTATION_ERROR + 5e-7, m.name
        # Signs survive: hemisphere alignment and continuity are not disturbed.
        dots = np.sum(m.orientations.astype(np.float64) * n.orientations, axis=-1)
        assert np.all(dots > 0.999)


def test_stated_errors_are_below_what_the_eye_sees() -> None:
    assert 2.0 * POSITION_ERROR_FRACTION < 2e-5  # 0.02 mm on a 2 m box (error per metre)
    assert ORIENTATION_ERROR < 1e-4  # radians: 0.1 mm at the end of a 1 m limb


def test_exact_round_trip_without_quantisation(db: Database) -> None:
    for compress in (False, True):
        data = dumps(db, quantize=False, compress=compress)
        back = loads(data)
        _assert_same_except_poses(db, back)
        for m, n in zip(db.motions, back.motions):
            np.testing.assert_array_equal(n.positions, m.positions)
            np.testing.assert_array_equal(n.orientations, m.orientations)
        assert dumps(back, quantize=False, compress=compress) == data


def test_loaded_arrays_are_read_only(data: bytes) -> None:
    back = loads(data)
    for arr in (*back.arrays.values(), back.motions[0].positions, back.motions[0].orientations):
        with pytest.raises(ValueError):
            arr[...] = 0


def test_bytes_are_deterministic(db: Database, data: bytes) -> None:
    assert dumps(db) == data
    assert dumps(make_db()) == data
    # Insertion order of the named arrays and extras does not matter.
    shuffled = Database(db.skeleton, db.motions, dict(reversed(db.metadata.items())),
                        dict(reversed(db.arrays.items())), dict(reversed(db.extras.items())))
    assert dumps(shuffled) == data
    assert dumps(make_db(seed=1)) != data
    assert content_hash(data) == hashlib.sha256(data).digest()
    assert len(content_hash(data)) == 32


def test_compression_is_used_when_it_pays() -> None:
    base = make_db()
    smooth = tuple(
        MotionType(m.name, m.kind, m.grid, np.zeros_like(m.positions) + 0.5,
                   qt.identity(m.orientations.shape[:-1], np.float32), m.durations,
                   m.boundaries, m.displacement, m.effectors)
        for m in base.motions)
    db = Database(base.skeleton, smooth)
    packed, plain = dumps(db), dumps(db, compress=False)
    flags = struct.unpack_from("<H", packed, 10)[0]
    assert flags & 1 and not struct.unpack_from("<H", plain, 10)[0] & 1
    assert len(packed) < len(plain) / 3
    back = loads(packed)
    np.testing.assert_array_equal(back.motions[3].positions, 0.5)
    np.testing.assert_array_equal(back.motions[3].orientations[..., 3], 1.0)


def test_header_is_readable_json(data: bytes) -> None:
    h_len = struct.unpack_from("<I", data, 12)[0]
    header = json.loads(data[56:56 + h_len])
    assert tuple(m["name"] for m in header["motions"]) == make_db().names
    assert header["motions"][0]["positions"]["encoding"] == "box16"


# ------------------------------------------------------------------------- refusals


def test_bad_magic(data: bytes) -> None:
    with pytest.raises(ArchiveError, match="bad magic"):
        loads(b"NOTMARIO" + data[8:])
    with pytest.raises(ArchiveError, match="bad magic"):
        loads(b"PK\x03\x04")
    with pytest.raises(ArchiveError, match="bad magic"):
        loads(b"x" * 100)


def test_unknown_version(data: bytes) -> None:
    forged = data[:8] + struct.pack("<H", 7) + data[10:]
    with pytest.raises(ArchiveError,
                       match=rf"unknown format version 7 \(this build reads {FORMAT_VERSION}\)"):
        loads(forged)


def test_unknown_flags(data: bytes) -> None:
    with pytest.raises(ArchiveError, match="unknown flags 0x8001"):
        loads(data[:10] + struct.pack("<H", 0x8001) + data[12:])


def test_truncation_at_many_offsets(data: bytes) -> None:
    offsets = sorted({*range(120), *range(120, len(data), 97), len(data) - 1})
    for n in offsets:
        with pytest.raises(ArchiveError, match="^truncated: expected .* bytes, got "):
            loads(data[:n])
    with pytest.raises(ArchiveError, match=f"truncated: expected {len(data)} bytes, got 200"):
        loads(data[:200])


def test_trailing_data(data: bytes) -> None:
    with pytest.raises(ArchiveError, match="trailing data"):
        loads(data + b"\0")


def test_single_byte_corruption_at_many_offsets(data: bytes) -> None:
    rng = np.random.default_rng(3)
    offsets = sorted({*range(400), *range(400, len(data), 61), len(data) - 1})
    for i in offsets:
        for xor in (0x01, 0x80, int(rng.integers(1, 256))):
            forged = bytearray(data)
            forged[i] ^= xor
            with pytest.raises(ArchiveError):
                loads(bytes(forged))


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_any_single_byte_change_is_refused(data: bytes, draw: st.DataObject) -> None:
    i = draw.draw(st.integers(0, len(data) - 1))
    xor = draw.draw(st.integers(1, 255))
    forged = bytearray(data)
    forged[i] ^= xor
    with pytest.raises(ArchiveError):
        loads(forged)


def test_archive_error_is_a_motion_db_error() -> None:
    assert issubclass(ArchiveError, MotionDbError)
    with pytest.raises(TypeError, match="Expected `data` to be bytes"):
        loads("MARIONET")  # type: ignore[arg-type]


# Archives with a correct checksum but forged content (a hostile server, a buggy writer).


def _parts(data: bytes) -> tuple[int, dict[str, Any], bytes]:
    flags, h_len = struct.unpack_from("<HI", data, 10)
    block = data[56 + h_len:]
    if flags & 1:
        block = zlib.decompress(block)
    return flags & ~1, json.loads(data[56:56 + h_len]), block


def _seal(header: bytes, block: bytes, flags: int = 0) -> bytes:
    prefix = struct.pack("<8sHHIQ", MAGIC, FORMAT_VERSION, flags, len(header), len(block))
    return prefix + hashlib.sha256(prefix + header + block).digest() + header + block


def _forge(data: bytes, mutate: Callable[[dict[str, Any]], Any]) -> bytes:
    _, header, block = _parts(data)
    header = mutate(header) or header
    return _seal(json.dumps(header).encode(), block)


def _set(path: str, value: object) -> Callable[[dict[str, Any]], None]:
    def mutate(h: dict[str, Any]) -> None:
        *keys, last = path.split(".")
        node: Any = h
        for k in keys:
            node = node[int(k)] if k.isdigit() else node[k]
        node[int(last) if last.isdigit() else last] = value
    return mutate


FORGERIES = {
    "not an object": lambda h: [h],
    "no motions": _set("motions", None),
    "offset outside block": _set("motions.0.positions.offset", 10**9),
    "negative offset": _set("motions.0.positions.offset", -8),
    "shape does not fill": _set("motions.0.durations.shape", [3, 2, 5]),
    "huge shape": _set("arrays.strokes.shape", [2**40, 2**40]),
    "unknown encoding": _set("motions.1.orientations.encoding", "quat8"),
    "unknown dtype": _set("arrays.counts.dtype", "O8"),
    "bad delta axis": _set("motions.2.positions.delta_axis", 9),
    "box step not finite": _set("motions.2.positions.step", [1.0, "x", 2.0]),
    "box not 3 components": _set("motions.2.positions.shape", [5, 12, 9, 2]),
    "unknown kind": _set("motions.2.kind", "dance"),
    "unknown interpolation": _set("motions.3.axes.0.interpolation", "quintic"),
    "bad count": _set("motions.3.axes.0.count", "2"),
    "boundaries": _set("motions.4.boundaries", [0, 9, 8]),
    "effector out of range": _set("motions.4.effectors", [S]),
    "metadata not strings": _set("metadata", {"a": 1}),
    "skeleton parents": _set("skeleton.parents", [0, 0, 1, 2, 1, 4]),
    "block size": _set("block_nbytes", 5),
}


@pytest.mark.parametrize("name", sorted(FORGERIES))
def test_forged_content_with_valid_checksum_is_refused(data: bytes, name: str) -> None:
    with pytest.raises(ArchiveError, match="^malformed archive"):
        loads(_forge(data, FORGERIES[name]))


def test_forged_framing_with_valid_checksum_is_refused(data: bytes) -> None:
    _, header, block = _parts(data)
    text = json.dumps(header).encode()
    for bad_header in (b"\xff\xfe", b"{", b'{"a": NaN}', json.dumps(header)[:-1].encode()):
        with pytest.raises(ArchiveError, match="^malformed archive"):
            loads(_seal(bad_header, block))
    with pytest.raises(ArchiveError, match="^malformed archive"):
        loads(_seal(text, b"not zlib at all", flags=1))
    bomb = zlib.compress(block + b"\0" * 10_000)
    with pytest.raises(ArchiveError, match="^malformed archive"):
        loads(_seal(text, bomb, flags=1))
    # Orientation codes that are not unit quaternions (all zero would give NaN poses).
    sec = header["motions"][0]["orientations"]
    zeroed = block[:sec["offset"]] + b"\0" * sec["nbytes"] + block[sec["offset"] + sec["nbytes"]:]
    with pytest.raises(ArchiveError, match="non-unit quaternions"):
        loads(_seal(text, zeroed))
    assert loads(_seal(text, block)).names == make_db().names  # the forging itself is sound


# ------------------------------------------------------------------------- files


def test_save_and_load(tmp_path: Path, db: Database, data: bytes) -> None:
    path = tmp_path / "world.marionet"
    path.write_bytes(b"old contents")
    digest = save(path, db)
    assert path.read_bytes() == data and digest == content_hash(data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["world.marionet"]  # no temp left
    assert load(path).catalogue() == db.catalogue()
    save(str(path), db, quantize=False)
    back = load(str(path))
    np.testing.assert_array_equal(back.motions[2].positions, db.motions[2].positions)


def test_failed_save_leaves_old_file(tmp_path: Path, db: Database) -> None:
    path = tmp_path / "world.marionet"
    path.write_bytes(b"old contents")
    bad = Database(db.skeleton, db.motions, arrays=db.arrays)
    object.__setattr__(bad, "metadata", {"n": 1})  # sneaks past the constructor
    with pytest.raises(TypeError, match="map str to str"):
        save(path, bad)
    assert path.read_bytes() == b"old contents"
    (tmp_path / "a_directory").mkdir()
    with pytest.raises(OSError):
        save(tmp_path / "a_directory", db)  # os.replace fails after the temp file is written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_directory", "world.marionet"]


# ------------------------------------------------------------------------- the runtime view


def test_database_lookup_and_catalogue(db: Database) -> None:
    assert db.names == ("hand", "lean", "walk", "pedal", "reach", "wave")
    assert db.index("pedal") == 3 and db.motion("pedal") is db.motions[3]
    with pytest.raises(KeyError, match="No motion type named 'run'"):
        db.motion("run")
    cat = db.catalogue()
    assert json.loads(json.dumps(cat)) == cat  # plain data only
    pedal, reach, hand = cat[3], cat[4], cat[0]
    assert pedal["kind"] == "cyclic" and pedal["samples"] == 8
    assert pedal["params"][1] == {"name": "angle", "unit": "rad", "lo": 0.0, "hi": 2 * np.pi,
                                  "count": 6, "periodic": True, "interpolation": "cubic",
                                  "edge": "clamp"}
    assert reach["effectors"] == ["s5", "s2"] and reach["boundaries"] == [0, 4, 8]
    d = db.motions[4].durations.reshape(-1, 2)
    assert reach["durations"] == [[float(d[:, k].min()), float(d[:, k].max())] for k in (0, 1)]
    assert hand["durations"] == [] and len(pedal["durations"]) == 1


def test_database_validates_its_parts(db: Database) -> None:
    with pytest.raises(ValueError, match="unique, repeated: 'walk'"):
        Database(db.skeleton, (db.motions[2], db.motions[2]))
    small = Skeleton(["a", "b"], [-1, 0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="has 6 segments, the skeleton 2"):
        Database(small, db.motions)
    with pytest.raises(ValueError, match="numeric or bool dtype"):
        Database(db.skeleton, db.motions, arrays={"names": np.array(["a", "b"])})
    with pytest.raises(TypeError, match="to be bytes"):
        Database(db.skeleton, db.motions, extras={"x": "text"})  # type: ignore[dict-item]
    with pytest.raises(TypeError, match="map str to str"):
        Database(db.skeleton, db.motions, metadata={"n": 1})  # type: ignore[dict-item]


def test_database_copies_and_freezes_its_inputs(db: Database) -> None:
    source = np.arange(4.0)
    meta = {"a": "b"}
    d = Database(db.skeleton, db.motions, meta, {"x": source})
    source[0] = 99.0
    meta["a"] = "changed"
    assert d.arrays["x"][0] == 0.0 and d.metadata == {"a": "b"}
    with pytest.raises(ValueError):
        d.arrays["x"][0] = 1.0
    big_endian = Database(db.skeleton, db.motions, arrays={"x": np.arange(3, dtype=">i4")})
    back = loads(dumps(big_endian))
    np.testing.assert_array_equal(back.arrays["x"], [0, 1, 2])


# ------------------------------------------------------------------------- path motion types


def make_path_db(seed: int = 0) -> Database:
    """``make_db`` plus a 3-parameter hand family driven by a text path and a helix."""
    from motion_db.database import font_entries
    from synthesis.composite import PathMotion
    from synthesis.paths import Font

    base = make_db(seed)
    rng = np.random.default_rng(seed + 100)
    hand3 = _motion(rng, "hand3", "pose", (Axis("x", -0.3, 0.4, 3, unit="m"),
                                           Axis("y", 0.6, 1.4, 2, unit="m"),
                                           Axis("z", 0.2, 0.6, 2, unit="m")), 1)
    motions = base.motions + (hand3,)
    h = len(motions) - 1
    font = Font("ab", rng.normal(size=(5, 2)), np.array([0, 2, 5]), np.array([0.7, 0.9]))
    arrays, meta = font_entries(font)
    text = PathMotion("board", "text", h, (Axis("x", -0.3, 0.4, 2, unit="m"),
                                           Axis("y", 0.6, 1.4, 2), Axis("z", 0.2, 0.6, 2),
                                           Axis("height", 0.02, 0.2, 2, edge="error")),
                      0.3, 32, {"note": "writes"})
    helix = PathMotion("spiral", "helix", h, tuple(
        Axis(n, 0.0, 1.0, 2) for n in ("cx", "cy", "cz", "radius", "pitch", "turns")), 0.5)
    return Database(base.skeleton, motions, {**base.metadata, **meta},
                    {**base.arrays, **arrays}, base.extras, paths=(text, helix))


def test_paths_round_trip_and_share_the_index_space() -> None:
    db = make_path_db()
    back = loads(dumps(db))
    assert back.names == db.names == make_db().names + ("hand3", "board", "spiral")
    assert back.index("board") == 7 and back.index("spiral") == 8
    assert back.catalogue() == db.catalogue()
    for p, q in zip(db.paths, back.paths):
        assert (q.name, q.path, q.base, q.axes, q.speed, q.text_max, q.metadata) == (
            p.name, p.path, p.base, p.axes, p.speed, p.text_max, p.metadata)
    board = back.catalogue()[7]
    assert board == {
        "index": 7, "name": "board", "kind": "text",
        "params": [{"name": a.name, "unit": a.unit, "lo": a.lo, "hi": a.hi, "count": a.count,
                    "periodic": False, "interpolation": "linear", "edge": a.edge}
                   for a in db.paths[0].axes],
        "text_max": 32, "base": "hand3", "speed": 0.3, "samples": 0, "boundaries": [],
        "durations": [], "effectors": ["s5", "s2"], "metadata": {"note": "writes"}}
    assert back.catalogue()[8]["text_max"] == 0
    font, font_back = db.font(), back.font()
    assert font is not None and font_back is not None and font_back.chars == "ab"
    np.testing.assert_array_equal(font_back.points, font.points)
    np.testing.assert_array_equal(font_back.starts, font.starts)
    assert back.path("spiral") is back.paths[1] and back.motion("hand3") is back.motions[6]
    with pytest.raises(KeyError, match="is a path motion type"):
        back.motion("board")
    with pytest.raises(KeyError, match="is a grid motion type"):
        back.path("hand3")
    assert dumps(make_path_db()) == dumps(db)
    assert make_db().font() is None and loads(dumps(make_db())).paths == ()


def test_database_validates_its_paths() -> None:
    db = make_path_db()
    board, helix = db.paths
    with pytest.raises(ValueError, match="unique, repeated: 'walk'"):
        Database(db.skeleton, db.motions, db.metadata, db.arrays,
                 paths=(helix.__class__("walk", "helix", 6, helix.axes, 1.0),))
    with pytest.raises(ValueError, match="static pose family of 3 parameters"):
        Database(db.skeleton, db.motions, paths=(helix.__class__("s", "helix", 0, helix.axes,
                                                                 1.0),))
    with pytest.raises(ValueError, match="base 9 outside"):
        Database(db.skeleton, db.motions, paths=(helix.__class__("s", "helix", 9, helix.axes,
                                                                 1.0),))
    with pytest.raises(ValueError, match="A text path needs the font"):
        Database(db.skeleton, db.motions, paths=(board,))
    with pytest.raises(ValueError, match="Incomplete font"):
        Database(db.skeleton, db.motions, arrays={"font.points": np.zeros((2, 2))})


PATH_FORGERIES = {
    "no paths": lambda h: h.pop("paths"),
    "unknown path kind": _set("paths.0.path", "spline"),
    "base out of range": _set("paths.1.base", 40),
    "base not a hand family": _set("paths.1.base", 2),
    "negative text_max": _set("paths.0.text_max", -1),
    "text on a helix": _set("paths.1.text_max", 5),
    "speed not a number": _set("paths.0.speed", "fast"),
    "zero speed": _set("paths.0.speed", 0.0),
    "wrong axes": _set("paths.1.axes", []),
    "duplicate name": _set("paths.1.name", "board"),
    "font chars missing": lambda h: h["metadata"].pop("font.chars"),
}


@pytest.mark.parametrize("name", sorted(PATH_FORGERIES))
def test_forged_paths_are_refused(name: str) -> None:
    data = dumps(make_path_db())
    with pytest.raises(ArchiveError, match="^malformed archive"):
        loads(_forge(data, PATH_FORGERIES[name]))
