"""The capture service as a real process over real Zenoh: a folder with bad images in it."""
import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from shared.bus import Bus, BusConfig
from shared.messages import Frame, ServiceStatus

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.e2e


def run_capture(args, endpoint, robot, log):
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_ROBOT": robot,
           "FOLLOW_ZENOH_CONNECT": endpoint, "FOLLOW_ZENOH_LISTEN": "tcp/127.0.0.1:0"}
    return subprocess.Popen([sys.executable, "-m", "services.capture", *args], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=open(log, "wb"), cwd=REPO)


@pytest.fixture
def folder(tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    for i in range(3):
        cv2.imwrite(str(images / f"good{i}.png"), np.full((480, 640, 3), 50 * (i + 1), np.uint8))
    cv2.imwrite(str(images / "small.png"), np.zeros((240, 320, 3), np.uint8))
    (images / "broken.png").write_bytes(b"\x89PNG not really")
    return images


async def test_images_are_published_and_bad_ones_refused_and_counted(hub_endpoint, tmp_path, folder):
    robot = "captest"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    process = run_capture(["--source", "images", "--path", str(folder), "--fps", "25", "--set", "capture.loop=true"],
                          hub_endpoint, robot, tmp_path / "capture.log")
    try:
        frames, status = [], {}
        bus.subscribe(bus.keys.frame, Frame, frames.append)
        bus.subscribe(bus.keys.diag("capture"), ServiceStatus, lambda m: status.__setitem__("last", m))
        for _ in range(300):
            if len(frames) >= 9 and "last" in status and status["last"].counters.get("frames_refused", 0) >= 4:
                break
            await asyncio.sleep(0.05)
        levels = sorted({int(f.image()[0, 0, 0]) for f in frames})
        assert levels == [50, 100, 150]  # only the three good images, never the bad two
        assert all((f.width, f.height, f.source) == (640, 480, "images") for f in frames)
        counters = status["last"].counters
        assert counters["frames_refused"] >= 4 and counters["frames_out"] >= 9
    finally:
        process.send_signal(signal.SIGTERM)
        code = process.wait(10)
        bus.close()
    assert code == 0
    log = (tmp_path / "capture.log").read_text()
    assert "frame refused (broken.png): empty" in log or "frame refused (small.png): size 320x240" in log


def test_end_of_folder_exits_cleanly_and_bad_config_exits_2(hub_endpoint, tmp_path, folder):
    process = run_capture(["--source", "images", "--path", str(folder), "--fps", "50"], hub_endpoint, "captest2", tmp_path / "a.log")
    assert process.wait(30) == 0
    assert "end of images" in (tmp_path / "a.log").read_text()
    process = run_capture(["--source", "video"], hub_endpoint, "captest2", tmp_path / "b.log")
    assert process.wait(30) == 2
    assert "needs path" in (tmp_path / "b.log").read_text()
    process = run_capture(["--source", "replay", "--path", "x.mcap"], hub_endpoint, "captest2", tmp_path / "c.log")
    assert process.wait(30) == 2
    assert "recording not found" in (tmp_path / "c.log").read_text()


def write_video(path, width, height, frames=4):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (width, height))
    for i in range(frames):
        writer.write(np.full((height, width, 3), 40 * (i + 1), np.uint8))
    writer.release()


async def test_a_video_of_another_size_is_published_at_its_own_size(hub_endpoint, tmp_path):
    """Issue 18.1: a 1280x720 video with no size configured comes out at 1280x720 (it used to be
    refused frame by frame against the 640x480 default, and capture exited 0 after 0 frames)."""
    robot = "capsize"
    write_video(tmp_path / "hd.avi", 1280, 720)
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    frames = []
    bus.subscribe(bus.keys.frame, Frame, frames.append)
    process = run_capture(["--source", "video", "--path", str(tmp_path / "hd.avi"), "--fps", "20", "--set", "capture.loop=true"],
                          hub_endpoint, robot, tmp_path / "capture.log")
    try:
        for _ in range(400):
            if len(frames) >= 3 or process.poll() is not None:
                break
            await asyncio.sleep(0.05)
    finally:
        process.send_signal(signal.SIGTERM)
        code = process.wait(10)
        bus.close()
    log = (tmp_path / "capture.log").read_text()
    assert code == 0, log
    assert len(frames) >= 3, log
    assert {(f.width, f.height) for f in frames} == {(1280, 720)}
    assert "1280x720" in log and "refused" not in log


def test_a_configured_size_the_source_does_not_deliver_is_an_error_naming_both(hub_endpoint, tmp_path, folder):
    write_video(tmp_path / "hd.avi", 1280, 720)
    process = run_capture(["--source", "video", "--path", str(tmp_path / "hd.avi"), "--set", "capture.width=640",
                           "--set", "capture.height=480"], hub_endpoint, "capsize2", tmp_path / "a.log")
    assert process.wait(30) == 2
    log = (tmp_path / "a.log").read_text()
    assert "configured size 640x480 differs from the source's 1280x720" in log and "Traceback" not in log
    # an image folder: its first readable image gives the size (broken.png sorts first and is skipped)
    process = run_capture(["--source", "images", "--path", str(folder), "--set", "capture.width=320",
                           "--set", "capture.height=240"], hub_endpoint, "capsize2", tmp_path / "b.log")
    assert process.wait(30) == 2
    assert "configured size 320x240 differs from the source's 640x480" in (tmp_path / "b.log").read_text()
