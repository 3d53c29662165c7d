"""The ``motion-db`` command, run as a subprocess (``python -m motion_db``), on small files
the test writes itself; no real clips needed."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motion_db import bvh

REPO = Path(__file__).resolve().parents[2]

# A 3-joint arm, 5 frames: the elbow bends, the root moves.
_BVH = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT Arm
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tJOINT Hand
\t\t{
\t\t\tOFFSET 0 8 0
\t\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 3 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 5
Frame Time: 0.05
""" + "".join(f"{i} 20 {2 * i} {10 * i} 5 0 {15 * i} 0 {-5 * i} 0 {3 * i} 0\n" for i in range(5))

_CONFIG = """
[database]
title = "arm"
skeleton = "arm.bvh"
scale = 0.05
[[motion]]
name = "lift"
kind = "pose"
effectors = ["Hand"]
[[motion.axis]]
name = "height"
unit = "m"
lo = 0.0
hi = 1.0
count = 3
[[motion.clip]]
path = "arm.bvh"
frames = "0:1"
params = [0.0]
[[motion.clip]]
path = "arm.bvh"
frames = "4:5"
params = [1.0]
"""


def run(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "motion_db", *args], cwd=cwd, env=env,
                          check=False, capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("cli")
    (d / "arm.bvh").write_text(_BVH)
    (d / "arm.toml").write_text(_CONFIG)
    done = run(d, "build", "arm.toml", "-o", "arm.mdb")
    assert done.returncode == 0, done.stderr
    return d


def test_import_bvh_json(files: Path) -> None:
    done = run(files, "import-bvh", "arm.bvh", "--scale", "0.5", "--frames", "1:4", "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["joints"] == ["Hips", "Arm", "Hand", "Hand_end"]
    assert out["frames"] == 3 and out["frame_time"] == pytest.approx(0.05)
    pos = np.array(out["positions"])
    assert pos.shape == (3, 4, 3)
    assert np.allclose(pos[0, 0], [0.5, 10.0, 1.0])  # frame 1's root channels times 0.5
    assert np.isclose(np.linalg.norm(pos[0, 1] - pos[0, 0]), 5.0)  # the 10-unit offset


def test_import_bvh_round_trip(files: Path) -> None:
    done = run(files, "import-bvh", "arm.bvh", "--scale", "0.05", "--bvh", "back.bvh")
    assert done.returncode == 0, done.stderr
    a, b = bvh.load(files / "arm.bvh"), bvh.load(files / "back.bvh")
    assert b.names == a.names and b.frame_count == 5
    assert np.allclose(a.to_pose(0.05)[1].positions, b.to_pose(0.05)[1].positions, atol=1e-5)


def test_inspect_json(files: Path) -> None:
    done = run(files, "inspect", "arm.mdb", "--json")
    assert done.returncode == 0, done.stderr
    info = json.loads(done.stdout)
    data = (files / "arm.mdb").read_bytes()
    assert info["sha256"] == hashlib.sha256(data).hexdigest()
    assert info["bytes"] == len(data)
    (m,) = info["motions"]
    assert (m["name"], m["kind"], m["samples"], m["grid"]) == ("lift", "pose", 1, [3])
    assert m["params"][0]["name"] == "height" and m["effectors"] == ["Hand"]
    text = run(files, "inspect", "arm.mdb")
    assert text.returncode == 0 and "lift (pose)" in text.stdout


def test_synth_json_and_bvh(files: Path) -> None:
    done = run(files, "synth", "arm.mdb", "lift", "--params", "1.0", "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    pos = np.array(out["positions"])
    assert pos.shape == (1, 4, 3)
    _, want = bvh.load(files / "arm.bvh").to_pose(0.05)
    assert np.allclose(pos[0], want.positions[4], atol=1e-4)  # the example at its node
    done = run(files, "synth", "arm.mdb", "lift", "--params", "0.5", "--bvh", "mid.bvh")
    assert done.returncode == 0, done.stderr
    clip = bvh.load(files / "mid.bvh")
    assert clip.names == ("Hips", "Arm", "Hand", "Hand_end") and clip.frame_count == 1


@pytest.mark.parametrize(("args", "message"), [
    (("synth", "arm.mdb", "run", "--params", "1", "--json"), "no motion type 'run'"),
    (("synth", "arm.mdb", "lift", "--params", "1,2", "--json"), "takes 1 values"),
    (("synth", "arm.mdb", "lift", "--params", "x", "--json"), "comma-separated numbers"),
    (("synth", "arm.mdb", "lift", "--params", "1"), "one of the arguments --bvh --json"),
    (("inspect", "arm.bvh"), "archive"),
    (("inspect", "missing.mdb"), "cannot read missing.mdb"),
    (("import-bvh", "arm.toml", "--json"), "expected 'HIERARCHY'"),
    (("import-bvh", "arm.bvh", "--frames", "3", "--json"), '--frames: expected "A:B"'),
    (("import-bvh", "arm.bvh", "--scale", "-1", "--json"), "expected a number > 0"),
    (("build", "missing.toml", "-o", "x.mdb"), "cannot read config"),
    (("frobnicate",), "invalid choice"),
    ((), "required"),
])
def test_bad_arguments_exit_2_with_one_line(files: Path, args: tuple[str, ...],
                                            message: str) -> None:
    done = run(files, *args)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert message in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_build_error_names_the_key(files: Path) -> None:
    (files / "bad.toml").write_text(_CONFIG.replace('frames = "4:5"', 'frames = "9:10"'))
    done = run(files, "build", "bad.toml", "-o", "bad.mdb")
    assert done.returncode == 2
    assert "motion[0].clip[1].frames" in done.stderr
