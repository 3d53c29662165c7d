"""The viewer against a real world server and real clients, without a browser."""

from __future__ import annotations

import asyncio
import json
import re
import urllib.request

import pytest
import websockets

from client import World
from client.viewer import ViewerServer, decode_frame, page_bytes, serve_viewer


def _get(url: str, host: str | None = None) -> tuple[int, bytes, str]:
    req = urllib.request.Request(url, headers={"Host": host} if host else {})
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, r.read(), r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as e:
        return e.code, e.read(), ""


def test_page_has_no_external_urls() -> None:
    for name in ("index.html", "viewer.js"):
        text = page_bytes(name).decode("utf-8")
        urls = re.findall(r"https?://[^\s\"'`)]*", text)
        assert all(u.startswith(("http://127.0.0.1", "https://127.0.0.1")) for u in urls), urls


async def test_page_served_over_http(me: World) -> None:
    async with serve_viewer(me) as viewer:
        status, body, ctype = await asyncio.to_thread(_get, viewer.url)
        assert status == 200 and ctype.startswith("text/html")
        assert b'<script src="viewer.js">' in body
        status, js, ctype = await asyncio.to_thread(_get, viewer.url + "viewer.js")
        assert status == 200 and "javascript" in ctype and js == page_bytes("viewer.js")
        assert (await asyncio.to_thread(_get, viewer.url + "secret"))[0] == 404
        # DNS rebinding: a page on another host name must not reach the viewer.
        assert (await asyncio.to_thread(_get, viewer.url, "evil.example:80"))[0] == 403


async def _next(ws: websockets.ClientConnection, kind: str) -> dict[str, object]:
    async with asyncio.timeout(5):
        while True:
            m = await ws.recv()
            if isinstance(m, str) and json.loads(m)["type"] == kind:
                return json.loads(m)  # type: ignore[no-any-return]


async def test_stream_and_page_messages(me: World, other: World) -> None:
    await me.wait_for(lambda w: len(w.mirror) == 2)
    async with serve_viewer(me, fps=30.0) as viewer:
        ws_url = viewer.url.replace("http://", "ws://") + "ws"
        async with websockets.connect(ws_url) as ws:
            setup = await _next(ws, "setup")
            assert setup["own"] == me.avatar_id
            frames = []
            async with asyncio.timeout(5):
                while len(frames) < 3:
                    m = await ws.recv()
                    if isinstance(m, bytes):
                        frames.append(decode_frame(m))
            f = frames[-1]
            assert f.positions.shape == (2, 6, 3)
            assert int(f.ids[f.own_row]) == me.avatar_id
            assert frames[0].frame < frames[-1].frame

            # A click: a camera ray from in front, straight at the avatar's chest.
            await ws.send(json.dumps({"type": "pick", "origin": [0.1, 1.3, 5.0],
                                      "direction": [0.0, 0.0, -1.0]}))
            status = await _next(ws, "status")
            assert status["error"] is None
            assert me.own_spec is not None
            assert me.own_spec.params[0] == pytest.approx(0.1, abs=2e-3)
            assert me.own_spec.params[1] == pytest.approx(1.3, abs=2e-3)
            # ... and the server relays it to everyone.
            await other.wait_for(lambda w: abs(w.specs[me.avatar_id].params[1] - 1.3) < 2e-3)

            await ws.send(json.dumps({"type": "motion", "motion": "walk", "params": [5.0]}))
            await _next(ws, "status")
            assert me.own_spec.motion == 1
            await ws.send(json.dumps({"type": "target", "point": [0, 1, 1]}))
            err = await _next(ws, "error")
            assert "takes no target" in str(err["error"])
            await ws.send('{"type": "params", "params": [1, 2, 3, "x"]}')
            err = await _next(ws, "error")
            assert "Invalid 'params' message" in str(err["error"])


async def test_pedal_rate_drives_the_angle(me: World) -> None:
    me.set_motion("pedal", [0.0, 0.15, 0.0])
    viewer = ViewerServer(me, own_loop=False)
    await viewer.start()
    try:
        from client.viewer.inputs import PedalMsg
        assert viewer.bridge.handle(PedalMsg(type="pedal", rate=4.0)) is None
        start = me.server_time()
        for _ in range(6):
            await asyncio.sleep(0.06)
            viewer.publish()
        elapsed = me.server_time() - start
        assert me.own_spec is not None
        angle = me.own_spec.params[2]
        # Driven from an absolute start: angle = 4 rad/s * elapsed (minus < 1 tick).
        assert 4.0 * (elapsed - 0.12) <= angle <= 4.0 * elapsed + 0.01
    finally:
        await viewer.close()
