"""``python -m server`` as a subprocess: prints its URL, serves, exits 0 on SIGTERM."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import sys
from pathlib import Path

import pytest

from server.cli import build_parser, main
from server.config import ServerConfig
from server.errors import ConfigError
from tests.server.wsclient import TestClient
from tests.worlds import tiny_database_bytes

ROOT = Path(__file__).resolve().parents[2]


async def test_cli_serves_and_exits_zero_on_sigterm(tmp_path: Path) -> None:
    db = tmp_path / "tiny.mdb"
    db.write_bytes(tiny_database_bytes())
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "server", "--db", str(db), "--port", "0",
        "--status-interval", "0", "--tick-hz", "10",
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, cwd=tmp_path, env=env,
    )
    try:
        assert proc.stdout is not None
        line = (await asyncio.wait_for(proc.stdout.readline(), 15.0)).decode()
        match = re.fullmatch(r"ws://127\.0\.0\.1:(\d+)\n", line)
        assert match, line
        client = await TestClient.connect(line.strip())
        assert client.session.welcome is not None and client.session.welcome.tick_hz == 10.0
        proc.send_signal(signal.SIGTERM)
        assert await client.closed_code() == 1001
        assert await asyncio.wait_for(proc.wait(), 10.0) == 0
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()


def test_cli_refuses_missing_or_bad_database(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--db", str(tmp_path / "absent.mdb"), "--port", "0"]) == 2
    assert "error" in capsys.readouterr().err
    junk = tmp_path / "junk.mdb"
    junk.write_bytes(b"not a database")
    assert main(["--db", str(junk), "--port", "0"]) == 2
    assert "cannot be served" in capsys.readouterr().err


def test_parser_and_config_validation() -> None:
    args = build_parser().parse_args(["--tick-hz", "30", "--max-clients", "5"])
    assert (args.tick_hz, args.max_clients, args.port, args.db) == (30.0, 5, 8765, None)
    assert ServerConfig().tick_interval == pytest.approx(0.05)
    with pytest.raises(ConfigError, match="tick_hz"):
        ServerConfig(tick_hz=0.0)
    with pytest.raises(ConfigError, match="max_frame"):
        ServerConfig(max_frame=1 << 20)
    with pytest.raises(ConfigError, match="port"):
        ServerConfig().replace(port=70000)
