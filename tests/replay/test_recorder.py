"""The recorder: rotation into numbered files, each self-contained; SIGKILL loses at most a tick."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from client import connect
from client.replay import Replay, read_log
from protocol import Placement, Spec
from protocol.logfile import Header, SnapshotRecord, SpecRecord, TickRecord
from server.log import LogRecorder, log_files
from tests.worlds import tiny_database_bytes

ROOT = Path(__file__).resolve().parents[2]


def full(avatar: int, x: float) -> Spec:
    return Spec(avatar=avatar, motion=1, params=(2.0,), t0=1.0,
                placement=Placement(x=x, z=0.0, heading=0.0), text="")


def test_rotation_numbers_files_and_each_starts_with_header_and_snapshot(tmp_path: Path) -> None:
    now = [0.0]
    current: dict[int, Spec] = {}
    rec = LogRecorder(tmp_path, rotate_bytes=4096)
    rec.snapshot = lambda: list(current.values())
    rec.open(world="w", db_hash=bytes(32), tick_hz=20.0, clock=lambda: now[0])
    for k in range(400):
        now[0] = k * 0.05
        current[k % 3] = full(k % 3, k * 0.001)
        rec.spec(current[k % 3])
        rec.tick(1)
        rec.flush()
    rec.close()
    files = log_files(tmp_path)
    assert [f.name for f in files][:2] == ["world-000001.mlog", "world-000002.mlog"]
    assert len(files) >= 3 and all(f.stat().st_size <= 4096 for f in files)
    whole = read_log(tmp_path)
    specs = [r for r in whole.records if isinstance(r, SpecRecord)]
    assert len(specs) == 400  # nothing lost across rotations
    for n, f in enumerate(files[1:], start=2):
        alone = read_log(f)
        head, snap = alone.records[:2]
        assert isinstance(head, Header) and head.sequence == n
        assert isinstance(snap, SnapshotRecord) and len(snap.specs) == 3
        # A later file replayed on its own starts from its snapshot.
        assert len(Replay(alone).mirror_at(head.server_time)) == 3
    # The whole directory's final state is the last spec of each avatar.
    final = Replay(whole).mirror_at(now[0]).specs
    assert {a: s.placement.x for a, s in final.items()} == {  # type: ignore[union-attr]
        a: round(s.placement.x, 3) for a, s in current.items()}  # type: ignore[union-attr]


def test_records_are_written_only_on_flush_and_a_used_directory_is_refused(
        tmp_path: Path) -> None:
    rec = LogRecorder(tmp_path)
    rec.open(world="w", db_hash=bytes(32), tick_hz=20.0, clock=lambda: 1.0)
    size = os.path.getsize(rec.path)  # type: ignore[arg-type]
    rec.spec(full(0, 0.0))
    assert os.path.getsize(rec.path) == size  # type: ignore[arg-type]
    rec.flush()
    assert os.path.getsize(rec.path) > size  # type: ignore[arg-type]
    rec.close()
    with pytest.raises(FileExistsError, match="already holds a log"):
        LogRecorder(tmp_path).open(world="w", db_hash=bytes(32), tick_hz=20.0, clock=float)


async def test_sigkilled_server_leaves_a_readable_log(tmp_path: Path) -> None:
    db = tmp_path / "tiny.mdb"
    db.write_bytes(tiny_database_bytes())
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "server", "--db", str(db), "--port", "0", "--log",
        str(tmp_path / "log"), "--status-interval", "0", cwd=str(ROOT), env=env,
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        assert proc.stdout is not None
        url = (await asyncio.wait_for(proc.stdout.readline(), 20.0)).decode().strip()
        assert url.startswith("ws://")
        async with connect(url, cache_dir=tmp_path / "cache", reconnect=False) as a:
            a.set_motion("walk", [1.0])
            await a.wait_for(lambda w: len(w.specs) == 1)
            a.set_motion("reach", [0.0, 1.0])
            await a.wait_for(lambda w: w.specs[a.avatar_id].motion == 3)
            seen = a.specs
            await asyncio.sleep(0.15)  # a few more ticks go by (and get flushed)
            proc.send_signal(signal.SIGKILL)
            await proc.wait()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    assert proc.returncode == -signal.SIGKILL
    log = read_log(tmp_path / "log")
    assert log.damage == []
    assert sum(isinstance(r, TickRecord) and r.published > 0 for r in log.records) == 2
    replay = Replay(log)
    assert replay.mirror_at(replay.steps[-1].time).specs == seen
