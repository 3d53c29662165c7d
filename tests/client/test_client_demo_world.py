"""avatar-client on the demo world: a chalkboard writer seen by another client."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from client.app import World, connect
from motion_db.demo import demo_database_bytes
from server.app import serve
from server.config import ServerConfig

ROOT = Path(__file__).resolve().parents[2]


async def test_cli_writes_text_on_the_chalkboard_for_everyone(tmp_path: Path) -> None:
    config = ServerConfig(port=0, status_interval=0.0)
    async with serve(config, demo_database_bytes(), status=lambda line: None) as server, \
            connect(server.url, cache_dir=tmp_path / "watcher") as watcher:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "client", server.url, "--motion", "chalkboard",
            "--params", "0,1.1,0.45,0.1", "--text", "hi", "--duration", "3",
            "--cache-dir", str(tmp_path / "cli"), "--quiet",
            cwd=str(tmp_path), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        chalkboard = watcher.database.index("chalkboard")

        def writing(world: World) -> bool:
            return any(s.motion == chalkboard and s.text == "hi" for s in world.specs.values())

        await watcher.wait_for(writing, timeout=15.0)
        (avatar,) = [a for a, s in watcher.specs.items() if s.motion == chalkboard]
        hand = watcher.database.skeleton.index("RightHandEnd")
        at = watcher.server_time()
        a = watcher.poses(at=at + 0.3)
        b = watcher.poses(at=at + 0.6)
        moved = np.linalg.norm(a.pose(avatar).positions[hand] - b.pose(avatar).positions[hand])
        assert moved > 0.005  # the writer's hand moves along the letters
        _, err = await asyncio.wait_for(proc.communicate(), timeout=20.0)
        assert proc.returncode == 0, err.decode()
