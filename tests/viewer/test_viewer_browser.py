"""The viewer page in headless Chromium: it loads, draws the avatars, and a click on the
page changes our avatar's spec on the server (seen by another client)."""

from __future__ import annotations

import asyncio
import hashlib

import pytest

from client import World
from client.viewer import serve_viewer
from tests.viewer.cdp import chromium_path, open_page

pytestmark = pytest.mark.skipif(
    chromium_path() is None,
    reason="chromium is not installed (CI runs .ci/install-browser; locally: "
           "apt-get install chromium)")

# Pixels of our avatar's colour (viewer.js OWN = 255, 154, 60) on the page's canvas.
OWN_PIXELS = """(() => {
  const c = document.getElementById("view"), x = c.getContext("2d");
  const d = x.getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4)
    if (d[i] > 230 && d[i + 1] > 130 && d[i + 1] < 175 && d[i + 2] < 85) n++;
  return n;
})()"""


async def _until(page: object, expr: str, timeout: float = 10.0) -> object:
    async with asyncio.timeout(timeout):
        while True:
            value = await page.evaluate(expr)  # type: ignore[attr-defined]
            if value:
                return value
            await asyncio.sleep(0.1)


async def test_page_draws_and_click_sets_target(me: World, other: World) -> None:
    await me.wait_for(lambda w: len(w.mirror) == 2)
    async with serve_viewer(me) as viewer, open_page(viewer.url) as page:
        await _until(page, "window.marionet && window.marionet.stats().avatars === 2")
        await _until(page, "window.marionet.stats().bones > 0")
        assert await page.evaluate(OWN_PIXELS) > 200       # our avatar is drawn, highlighted
        shot1 = await page.screenshot()
        await asyncio.sleep(0.6)                            # the other avatar walks on
        shot2 = await page.screenshot()
        assert shot1[:8] == b"\x89PNG\r\n\x1a\n" and len(shot1) > 20_000
        assert hashlib.sha256(shot1).digest() != hashlib.sha256(shot2).digest()

        # Click on the screen point of a 3-D spot in front of our avatar.
        before = me.own_spec
        assert before is not None
        x, y = await page.evaluate("window.marionet.project([0.2, 1.45, 0.4])")
        await page.click(x, y)
        await me.wait_for(lambda w: w.own_spec is not None and w.own_spec != before)
        spec = me.own_spec
        assert spec is not None and spec.motion == before.motion
        # The ray lands on the plane z = 0.4 in front of the avatar (at x, y clicked).
        assert spec.params[0] == pytest.approx(0.2, abs=0.02)
        assert spec.params[1] == pytest.approx(1.45, abs=0.02)
        # The server relays it: the other client sees our new params.
        avatar = me.avatar_id
        assert avatar is not None
        await other.wait_for(
            lambda w: abs(w.specs[avatar].params[1] - spec.params[1]) < 2e-3)
        await _until(page, "window.marionet.state.status.target !== null")
