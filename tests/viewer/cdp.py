"""A tiny Chrome DevTools protocol client over ``websockets`` for the viewer tests.

Starts headless Chromium with ``--remote-debugging-port=0``, reads the port from the
DevToolsActivePort file in its user-data-dir, attaches to the page (flat sessions) and
sends commands: ``await page.call("Runtime.evaluate", expression=...)``.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import itertools
import json
import shutil
import subprocess
import tempfile
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import websockets

__all__ = ["CHROMIUM", "Page", "chromium_path", "open_page"]

CHROMIUM = "/usr/bin/chromium"


def chromium_path() -> str | None:
    """The Chromium binary, or None if it is not installed."""
    if Path(CHROMIUM).exists():
        return CHROMIUM
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Page:
    """One attached page target: ``call`` sends a command and waits for its result."""

    def __init__(self, ws: Any, session: str) -> None:
        self.ws = ws
        self.session = session
        self._ids = itertools.count(1000)

    async def call(self, method: str, **params: Any) -> dict[str, Any]:
        return await _call(self.ws, self._ids, method, params, self.session)

    async def evaluate(self, expression: str) -> Any:
        """The JSON value of a JS expression evaluated in the page (promises awaited)."""
        res = await self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                              awaitPromise=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"JS error: {res['exceptionDetails']}")
        return res["result"].get("value")

    async def screenshot(self) -> bytes:
        """A PNG of the page as shown."""
        res = await self.call("Page.captureScreenshot", format="png")
        return base64.b64decode(res["data"])

    async def click(self, x: float, y: float) -> None:
        """A left click at CSS pixel (x, y)."""
        for kind in ("mousePressed", "mouseReleased"):
            await self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left",
                            buttons=1 if kind == "mousePressed" else 0, clickCount=1)


async def _call(ws: Any, ids: Any, method: str, params: dict[str, Any],
                session: str | None = None) -> dict[str, Any]:
    msg_id = next(ids)
    msg: dict[str, Any] = {"id": msg_id, "method": method, "params": params}
    if session is not None:
        msg["sessionId"] = session
    await ws.send(json.dumps(msg))
    while True:  # events and other replies interleave; wait for ours
        reply = json.loads(await ws.recv())
        if reply.get("id") == msg_id:
            if "error" in reply:
                raise RuntimeError(f"{method}: {reply['error']}")
            result: dict[str, Any] = reply.get("result", {})
            return result


@contextlib.asynccontextmanager
async def open_page(url: str, width: int = 1000, height: int = 640,
                    timeout: float = 20.0) -> AsyncIterator[Page]:
    """Headless Chromium showing ``url``; yields the attached Page, then quits."""
    binary = chromium_path()
    if binary is None:
        raise FileNotFoundError("chromium is not installed")
    profile = tempfile.mkdtemp(prefix="marionet-chromium-")
    # Popen returns at once (the browser runs beside us); there is nothing to await.
    proc = subprocess.Popen(  # noqa: ASYNC220
        [binary, "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
         "--remote-debugging-port=0", f"--window-size={width},{height}",
         "--hide-scrollbars", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        active = Path(profile) / "DevToolsActivePort"
        async with asyncio.timeout(timeout):
            while not (active.exists() and len(active.read_text().split()) >= 2):
                await asyncio.sleep(0.05)
        port, path = active.read_text().split()[:2]
        async with websockets.connect(f"ws://127.0.0.1:{port}{path}", max_size=2**26) as ws:
            ids = itertools.count(1)
            target = await _call(ws, ids, "Target.createTarget", {"url": "about:blank"})
            attached = await _call(ws, ids, "Target.attachToTarget",
                                   {"targetId": target["targetId"], "flatten": True})
            page = Page(ws, attached["sessionId"])
            await page.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                            deviceScaleFactor=1, mobile=False)
            await page.call("Page.enable")
            await page.call("Page.navigate", url=url)
            yield page
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)
