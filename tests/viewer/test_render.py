"""``motion_db.render`` and ``motion-db render``: non-empty PNG strips and GIFs with the
expected frame counts, from the tiny test world (fast) and through the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from motion_db import dumps
from motion_db.cli import main
from tests.worlds import tiny_database

pytest.importorskip("matplotlib", reason="matplotlib is not installed (extra `render`)")
Image = pytest.importorskip("PIL.Image", reason="Pillow is not installed")

from motion_db.render import render


def test_png_strip(tmp_path: Path) -> None:
    out = tmp_path / "walk.png"
    r = render(tiny_database(), "walk", [5.0], out, frames=6)
    assert r.format == "png" and r.frames == 6 and r.bytes == out.stat().st_size > 5_000
    with Image.open(out) as im:
        assert im.format == "PNG" and im.width > 300
        lo, hi = im.convert("L").getextrema()
        assert hi - lo > 100                                    # not a blank picture


def test_gif_frame_count(tmp_path: Path) -> None:
    out = tmp_path / "reach.gif"
    r = render(tiny_database(), "reach", [0.0, 1.1], out, fps=10.0, duration=1.0)
    assert r.frames == 10
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 10
        assert im.info["duration"] == 100


def test_sweep_of_a_static_family(tmp_path: Path) -> None:
    # A pose family has no time: the periodic angle is swept over its period.
    r = render(tiny_database(), "pedal", [0.0, 0.15, 0.0], tmp_path / "p.gif", fps=8.0)
    assert r.frames == 16 and r.duration == 2.0


@pytest.mark.parametrize("args, message", [
    (["walk", [1.0, 2.0], "x.png"], "Expected 1 finite params"),
    (["walk", [1.0], "x.jpg"], ".png or .gif"),
    (["hand", [0.0, 1.2, 0.4], "x.png"], None),
])
def test_render_validates(tmp_path: Path, args: list[object], message: str | None) -> None:
    motion, params, name = args
    if message is None:
        with pytest.raises(ValueError, match="--sweep"):
            render(tiny_database(), str(motion), params, tmp_path / str(name),  # type: ignore[arg-type]
                   sweep="nope")
        return
    with pytest.raises(ValueError, match=message):
        render(tiny_database(), str(motion), params, tmp_path / str(name))  # type: ignore[arg-type]


def test_cli_render(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "tiny.mdb"
    db.write_bytes(dumps(tiny_database()))
    out = tmp_path / "out.gif"
    assert main(["render", str(db), "walk", "--params", "0", "-o", str(out), "--fps", "6",
                 "--duration", "0.5"]) == 0
    assert "3 frames" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.n_frames == 3
    assert main(["render", str(db), "walk", "--params", "0,1", "-o", str(out)]) == 2
    assert "Expected 1 finite params" in capsys.readouterr().err
