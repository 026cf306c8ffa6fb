"""Tracker and controller services as real processes over real Zenoh on loopback."""
import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.bus import Bus, BusConfig
from shared.messages import (Header, Odometry, PoseMeasurement, PtuCommand, ServiceStatus, TrackerState,
                             VelocityCommand)

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.e2e


def start(service, endpoint, robot, log, *args):
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_ROBOT": robot,
           "FOLLOW_ZENOH_CONNECT": endpoint, "FOLLOW_ZENOH_LISTEN": "tcp/127.0.0.1:0"}
    return subprocess.Popen([sys.executable, "-m", f"services.{service}", *args], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=open(log, "wb"), cwd=REPO)


def pose(seq, capture, tz=1.5, pan=0.0):
    return PoseMeasurement(Header(seq, time.time(), capture), detected=True, tx=0.0, ty=0.0, tz=tz, yaw=0.0,
                           certainty=0.5, weight=0.3, inliers=200, matches=280, pan_error_rad=0.02,
                           tilt_error_rad=-0.01, frame_pan_rad=pan, frame_tilt_rad=0.0, frame_seq=seq)


async def wait_for(predicate, timeout=15.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        await asyncio.sleep(0.02)
    return False


async def test_track_predict_lose_and_stale(hub_endpoint, tmp_path):
    robot = "tctest"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    tracker = start("tracker", hub_endpoint, robot, tmp_path / "tracker.log", "--set", "tracker.lost_after_s=0.6")
    controller = start("controller", hub_endpoint, robot, tmp_path / "controller.log",
                       "--set", "controller.law=hybrid", "--set", "controller.rate_hz=20")
    states, cmds, ptus, diag = [], [], [], {}
    bus.subscribe(bus.keys.state, TrackerState, states.append)
    bus.subscribe(bus.keys.cmd_vel, VelocityCommand, cmds.append)
    bus.subscribe(bus.keys.ptu_cmd, PtuCommand, ptus.append)
    bus.subscribe(bus.keys.diag("tracker"), ServiceStatus, lambda m: diag.__setitem__("tracker", m))
    pose_pub, odom_pub = bus.publisher(bus.keys.pose), bus.publisher(bus.keys.odom)
    try:
        # both services up: the controller commands (stale, zero) before any state exists
        assert await wait_for(lambda: len(cmds) > 3 and "tracker" in diag)
        assert all(c.v_m_s == 0.0 and c.reason == "stale" for c in cmds)
        captures = []
        for seq in range(1, 25):  # 2 s of detections at 12 Hz, the target 1.5 m ahead
            now = time.time()
            odom_pub.put(Odometry(Header(seq, now, now)))
            captures.append(now - 0.05)
            pose_pub.put(pose(seq, captures[-1]))
            if seq == 12:
                pose_pub.put_raw(b"\x93garbage")  # a malformed payload on the same key
            await asyncio.sleep(1 / 12)
        assert await wait_for(lambda: any(s.status == "tracking" for s in states))
        tracking = [s for s in states if s.status == "tracking"]
        assert {s.header.capture_stamp for s in tracking} <= set(captures)
        assert abs(tracking[-1].tz - 1.5) < 0.1 and abs(tracking[-1].tx) < 0.1
        track_cmds = [c for c in cmds if c.reason == "track"]
        assert track_cmds and track_cmds[-1].v_m_s > 0.3  # 0.5 m too far: drive forward
        assert {c.header.capture_stamp for c in track_cmds} <= set(captures)
        assert ptus and abs(ptus[-1].pan_rad - 0.02) < 1e-6 and abs(ptus[-1].tilt_rad + 0.01) < 1e-6
        # an occlusion (perception still reports every frame, without a detection): predicting,
        # then lost; the controller ramps down and reports it
        for seq in range(25, 25 + 24):
            now = time.time()
            odom_pub.put(Odometry(Header(seq, now, now)))
            pose_pub.put(PoseMeasurement(Header(seq, now, now - 0.05), detected=False, frame_seq=seq))
            await asyncio.sleep(1 / 12)
            if states[-1].status == "lost" and cmds[-1].reason == "lost":
                break
        assert any(s.status == "predicting" for s in states[len(tracking):])
        assert await wait_for(lambda: states[-1].status == "lost")
        assert await wait_for(lambda: cmds[-1].reason == "lost" and cmds[-1].v_m_s == 0.0)
        assert any(c.reason == "ramp" for c in cmds), " ".join(f"{c.reason}:{c.v_m_s:.2f}" for c in cmds[-70:])
        assert not any(s.status == "blind" for s in states)  # an occlusion is not a broken chain
        # perception falls silent (no pose message at all): blind, and the controller's zero says why
        assert await wait_for(lambda: states[-1].status == "blind")
        assert await wait_for(lambda: cmds[-1].reason == "blind" and cmds[-1].v_m_s == 0.0)
        assert diag["tracker"].rejected >= 1  # the garbage was counted, not obeyed
        # the tracker dies: the controller's state goes stale -> zero
        tracker.send_signal(signal.SIGKILL)
        tracker.wait(10)
        n = len(cmds)
        assert await wait_for(lambda: len(cmds) > n + 10 and cmds[-1].reason == "stale")
        assert cmds[-1].v_m_s == 0.0 and cmds[-1].omega_rad_s == 0.0
        assert controller.poll() is None
    finally:
        for process in (tracker, controller):
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        codes = [p.wait(10) for p in (tracker, controller)]
        bus.close()
    assert codes[1] == 0, (tmp_path / "controller.log").read_text()[-2000:]


def test_bad_config_exits_2(hub_endpoint, tmp_path):
    process = start("controller", hub_endpoint, "tctest2", tmp_path / "c.log", "--set", "controller.law=zigzag")
    assert process.wait(30) == 2
    assert "zigzag" in (tmp_path / "c.log").read_text()
    process = start("tracker", hub_endpoint, "tctest2", tmp_path / "t.log", "--set", "tracker.model=magic")
    assert process.wait(30) == 2
