"""Headless Chromium (Debian's `chromium`) driven over the DevTools protocol, to click through a
page as a user does: navigate, click the element with a given text, read the rendered text."""

from __future__ import annotations

import asyncio
import itertools
import json
import shutil
import subprocess
import time
from pathlib import Path

from tornado.websocket import websocket_connect

CLICK_BY_TEXT = """(() => {{
  const found = [...document.querySelectorAll({selector})].find(e => e.innerText.trim() === {text});
  if (!found) return false;
  found.click();
  return true;
}})()"""


class Browser:
    """One page of a Chromium whose profile (its local storage included) lives in `profile`."""

    def __init__(self, profile: Path):
        executable = shutil.which("chromium")
        assert executable, "the UI test needs Debian's chromium: apt-get install chromium (.ci/run does)"
        profile.mkdir(parents=True, exist_ok=True)
        (profile / "DevToolsActivePort").unlink(missing_ok=True)
        self.profile = profile
        self.process = subprocess.Popen(
            [executable, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
             "--window-size=1600,1200", f"--user-data-dir={profile}", "--remote-debugging-port=0", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.ids = itertools.count(1)
        self.socket = None

    async def connect(self, timeout_s: float = 60) -> None:
        port_file = self.profile / "DevToolsActivePort"
        deadline = time.monotonic() + timeout_s
        while not (port_file.exists() and len(port_file.read_text().split()) >= 2):
            assert self.process.poll() is None, "chromium exited before it opened its DevTools port"
            assert time.monotonic() < deadline, "chromium never opened its DevTools port"
            await asyncio.sleep(0.2)
        port = port_file.read_text().split()[0]
        self.socket = await websocket_connect(f"ws://127.0.0.1:{port}{port_file.read_text().split()[1]}",
                                              max_message_size=1 << 28)
        target = await self.call("Target.createTarget", url="about:blank")
        attached = await self.call("Target.attachToTarget", targetId=target["targetId"], flatten=True)
        self.session = attached["sessionId"]

    async def call(self, method: str, session: bool = False, **params):
        message_id = next(self.ids)
        message = {"id": message_id, "method": method, "params": params}
        if session:
            message["sessionId"] = self.session
        await self.socket.write_message(json.dumps(message))
        while True:
            answer = json.loads(await self.socket.read_message())
            if answer.get("id") == message_id:
                assert "error" not in answer, answer["error"]
                return answer["result"]

    async def evaluate(self, expression: str):
        result = await self.call("Runtime.evaluate", session=True, expression=expression, returnByValue=True)
        return result["result"].get("value")

    async def open(self, url: str) -> None:
        await self.call("Page.navigate", session=True, url=url)

    async def text(self) -> str:
        return await self.evaluate("document.body ? document.body.innerText : ''") or ""

    async def location(self) -> str:
        return await self.evaluate("location.href")

    async def wait_for_text(self, needle: str, timeout_s: float = 60) -> str:
        """The page's text once it shows `needle`; fails with what it shows instead."""
        deadline = time.monotonic() + timeout_s
        while needle not in (text := await self.text()):
            assert time.monotonic() < deadline, f"{needle!r} never appeared; the page shows:\n{text[:2000]}"
            await asyncio.sleep(0.5)
        return text

    async def click(self, text: str, selector: str = "a, [role=button], button", timeout_s: float = 60) -> None:
        """Click the first element matching `selector` whose text is exactly `text`."""
        expression = CLICK_BY_TEXT.format(selector=json.dumps(selector), text=json.dumps(text))
        deadline = time.monotonic() + timeout_s
        while not await self.evaluate(expression):
            assert time.monotonic() < deadline, f"no {selector} reading {text!r}:\n{(await self.text())[:2000]}"
            await asyncio.sleep(0.5)

    async def close(self) -> None:
        """As a user quits: Chromium writes its profile (local storage included) before it exits."""
        if self.socket is not None and self.process.poll() is None:
            await self.socket.write_message(json.dumps({"id": next(self.ids), "method": "Browser.close"}))
        try:
            await asyncio.to_thread(self.process.wait, 30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
