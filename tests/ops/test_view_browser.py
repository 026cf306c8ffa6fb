"""`follow sim --view` seen in a real headless browser (Debian's chromium): the camera image
and the detection overlay are on the page (checked on the screenshot's pixels), and the
image moves (two screenshots differ where it is). The sim's printed bus endpoint works for
`follow monitor --connect`. (README's docs/view.png: `follow bench view --screenshot`.)"""
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from follow.headless_browser import Browser, chromium_path

REPO = Path(__file__).resolve().parents[2]
QUAD_BGR = (51, 255, 25)  # follow/view_page.html: #19ff33
CENTROID_BGR = (51, 51, 255)  # #ff3333


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}


class _Lines:
    """A process's stderr lines, read in a thread (the test waits on them)."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for raw in iter(stream.readline, b""):
            self.lines.append(raw.decode(errors="replace"))

    def wait(self, pattern: str, timeout_s: float, proc: subprocess.Popen) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.lines:
                match = re.search(pattern, line)
                if match:
                    return match
            assert proc.poll() is None, "".join(self.lines)[-3000:]
            assert time.monotonic() < deadline, f"no {pattern!r} on stderr: " + "".join(self.lines)[-3000:]
            time.sleep(0.1)


def _near(image: np.ndarray, bgr, x: float, y: float, radius: int = 3, tol: int = 60) -> int:
    """Pixels of colour ``bgr`` (within ``tol`` per channel) around (x, y)."""
    x0, y0 = int(round(x)) - radius, int(round(y)) - radius
    patch = image[max(0, y0):y0 + 2 * radius + 1, max(0, x0):x0 + 2 * radius + 1].astype(int)
    return int(np.all(np.abs(patch - np.array(bgr)) <= tol, axis=-1).sum())


SHOWN_DETECTION = ("window.followView && followView.shownDetected && followView.camera && followView.corners && "
                   "followView.corners.length === 8 ? JSON.parse(JSON.stringify(followView)) : null")


def _overlay_drawn(shot: np.ndarray, state: dict) -> bool:
    """The quad's four edges in the quad colour and the centroid in its own, where ``state``
    (the view's) says they are."""
    cam = _camera(shot, state["camera"])
    c = np.asarray(state["corners"], float).reshape(4, 2)
    edges = all(_near(cam, QUAD_BGR, *((c[i] + c[(i + 1) % 4]) / 2)) >= 3 for i in range(4))
    return edges and _near(cam, CENTROID_BGR, *state["centroid"]) >= 9


def _shown_frame(browser, tries: int = 5):
    """(the view's state, a screenshot) of a shown frame with a detection whose overlay the
    screenshot shows. The state is read just before and just after the screenshot; a frame
    can be drawn meanwhile (the state of the first detection and a screenshot taken later
    showed frames 14 px apart), so the screenshot is checked against both, on up to
    ``tries`` screenshots; AssertionError when none shows the overlay."""
    states = []
    for _ in range(tries):
        before = browser.evaluate(SHOWN_DETECTION)
        shot = browser.screenshot()
        after = browser.evaluate(SHOWN_DETECTION)
        for state in (after, before):
            if state and _overlay_drawn(shot, state):
                return state, shot
        states.append((before and before["corners"], after and after["corners"]))
        time.sleep(0.3)
    raise AssertionError(f"no screenshot showed the quad and centroid where the view's state put them: {states}")


def _camera(shot: np.ndarray, rect: dict) -> np.ndarray:
    x, y = int(round(rect["x"])), int(round(rect["y"]))
    return shot[y:y + int(rect["height"]), x:x + int(rect["width"])]


@pytest.mark.e2e
@pytest.mark.timeout(600)
def test_sim_view_in_headless_chromium(tmp_path):
    chromium_path()  # fails loudly (BrowserError) when the browser is missing
    # 25 s of walk (counted from the pipeline's lock-on): the checks below need the first
    # seconds of it, the rest is slack for a loaded machine; once they are done, SIGINT ends
    # the walk early (the sim still summarises it)
    sim = subprocess.Popen([sys.executable, "-m", "follow", "sim", "--duration", "25", "--fps", "10", "--view",
                            "--view-port", "0", "--json"], env=_env(), cwd=REPO, stdin=subprocess.DEVNULL,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    stderr = _Lines(sim.stderr)
    browser = monitor = None
    try:
        browser = Browser()  # starts while the sim starts its services
        bus = stderr.wait(r"follow monitor --connect (\S+) --robot sim", 240, sim).group(1)
        url = stderr.wait(r"view: (http://127\.0\.0\.1:\d+/)", 120, sim).group(1)
        browser.open(url)
        browser.wait_for(SHOWN_DETECTION, 300, "a shown frame with a detection", alive=lambda: sim.poll() is None)
        # the printed line, pasted: the monitor reaches the sim's bus (it listens while the
        # screenshots below are taken)
        monitor = subprocess.Popen([sys.executable, "-m", "follow", "monitor", "--connect", bus, "--robot", "sim",
                                    "--duration", "2", "--json"], env=_env(), cwd=REPO, stdin=subprocess.DEVNULL,
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        first, shot1 = _shown_frame(browser)
        # the walk starts once the pipeline has locked on: until then frames may be alike, so
        # take later screenshots until one differs (or the sim ends)
        cam1 = _camera(shot1, first["camera"])
        changed, shot2 = 0, None
        deadline = time.monotonic() + 120
        while changed <= 200 and sim.poll() is None and time.monotonic() < deadline:
            seq = browser.evaluate("window.followView.shownSeq")
            browser.wait_for(f"window.followView.shownSeq !== {seq}", 60, "the next frame", alive=lambda: sim.poll() is None)
            time.sleep(0.2)  # the compositor shows the frame just drawn (nothing to wait on)
            shot2 = browser.screenshot()
            diff = np.abs(cam1.astype(int) - _camera(shot2, first["camera"]).astype(int)).max(axis=-1)
            changed = int((diff > 40).sum())
        monitor_out, monitor_err = monitor.communicate(timeout=120)
        assert monitor.returncode == 0, monitor_err.decode()[-2000:]
        final = json.loads(monitor_out.decode().strip().splitlines()[-1])
        assert final["messages"].get("tracker/state", 0) > 0 and final["services"].get("capture"), final
        cv2.imwrite(str(tmp_path / "view1.png"), shot1)
        cv2.imwrite(str(tmp_path / "view2.png"), shot2)

        assert cam1.shape[:2] == (480, 640)
        # the camera image is there: a rendered scene has texture, an empty canvas has none
        gray = cv2.cvtColor(cam1, cv2.COLOR_BGR2GRAY)
        assert gray.std() > 15 and len(np.unique(gray)) > 64, (gray.std(), len(np.unique(gray)))
        # the overlay is there (_shown_frame found the quad's edges in the quad colour and the
        # centroid in its own where the view's state put them)
        assert _overlay_drawn(shot1, first), f"see {tmp_path}"
        # and it moves: a later frame's pixels differ where the image is
        assert changed > 200, f"the camera region did not change ({changed} pixels), see {tmp_path}"
    finally:
        if monitor is not None and monitor.poll() is None:
            monitor.kill()
            monitor.wait()
        if browser is not None:
            browser.close()
        if sim.poll() is None:
            sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=300)
        finally:
            if sim.poll() is None:
                sim.kill()
    out = sim.stdout.read().decode()
    assert sim.returncode == 0, "".join(stderr.lines)[-3000:]
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["frames"] > 0 and 0 < summary["duration_s"] <= 25.5
