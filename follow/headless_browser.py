"""Debian's chromium, headless, driven over its DevTools protocol (websocket-client): open
a page, evaluate JavaScript, take screenshots. For the view's browser test and `follow
bench view`. Hand-written over websocket-client: four DevTools calls did not seem worth
Playwright's Node driver (which would also work with ``executable_path`` = this chromium)."""
from __future__ import annotations

import base64
import json
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request

import cv2
import numpy as np

from follow.commands.common import stop_process

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run"]


class BrowserError(RuntimeError):
    """The browser is missing, did not start, or a page did not do what was waited for."""


def chromium_path() -> str:
    """The browser, or BrowserError saying how the project installs it."""
    path = shutil.which("chromium")
    if not path:
        raise BrowserError("chromium is missing: `make test` installs it (apt-get install -y chromium)")
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Browser:
    """One headless chromium with an empty profile; ``close()`` ends it."""

    def __init__(self, width: int = 1240, height: int = 900, timeout_s: float = 60.0) -> None:
        import websocket

        self.profile = tempfile.mkdtemp(prefix="follow-chromium-")
        port = _free_port()
        self.process = subprocess.Popen(
            [chromium_path(), *FLAGS, f"--user-data-dir={self.profile}", f"--window-size={width},{height}",
             f"--remote-debugging-port={port}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + timeout_s
        page = None
        while page is None:
            if self.process.poll() is not None:
                raise BrowserError(f"chromium exited with {self.process.returncode}")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=5) as r:
                    page = next((t for t in json.load(r) if t.get("type") == "page"), None)
            except OSError:
                pass
            if page is None:
                if time.monotonic() > deadline:
                    self.close()
                    raise BrowserError("chromium's DevTools endpoint did not come up")
                time.sleep(0.2)
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], suppress_origin=True, timeout=timeout_s)
        self._id = 0
        # the whole page in the screenshot, whatever headless takes off the window for its frame
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)

    def call(self, method: str, **params) -> dict:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def open(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            raise BrowserError(f"page script failed: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout_s: float, what: str, alive=lambda: True):
        """Poll ``expression`` until it is truthy; its value. Gives up early once ``alive()``
        turns False (the server under test ended)."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if not alive():
                raise BrowserError(f"the server ended while waiting for {what}")
            if time.monotonic() > deadline:
                raise BrowserError(f"timed out after {timeout_s:.0f} s waiting for {what}")
            time.sleep(0.2)

    def screenshot(self) -> np.ndarray:
        """The page as a BGR image."""
        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)

    def close(self) -> None:
        try:
            if getattr(self, "ws", None) is not None:
                self.ws.close()
        finally:
            stop_process(self.process)
            shutil.rmtree(self.profile, ignore_errors=True)
