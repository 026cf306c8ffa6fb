"""`follow monitor --json --duration` on a small live bus (real Zenoh, a separate process)."""
import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from follow.commands.monitor import MonitorState
from shared.bus import Bus, BusConfig
from shared.messages import Frame, PlatformStatus, ServiceStatus, TrackerState, VelocityCommand, header

REPO = Path(__file__).resolve().parents[2]
ROBOT = "opsmon"


async def test_monitor_json_lines_on_a_live_bus(hub_endpoint):
    bus = Bus.open(BusConfig(robot=ROBOT, connect=[], listen=[hub_endpoint]))
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "follow", "monitor", "--json", "--duration", "4", "--interval", "0.5",
                             "--connect", hub_endpoint, "--robot", ROBOT],
                            env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        bus.liveliness_token(bus.keys.alive("fakesvc"))
        frames, states = bus.publisher(bus.keys.frame), bus.publisher(bus.keys.state)
        cmds, status = bus.publisher(bus.keys.cmd_vel), bus.publisher(bus.keys.status)
        diag = bus.publisher(bus.keys.diag("fakesvc"))
        image = np.zeros((24, 32, 3), np.uint8)
        started = time.monotonic()
        i = 0
        while proc.poll() is None and time.monotonic() - started < 30:
            capture = time.time() - 0.040  # frames 40 ms old when they reach the bus
            frames.put(Frame.from_image(image, header(0, capture)))
            states.put(TrackerState(header(0, capture), status="tracking", tx=0.2, tz=1.6))
            cmds.put(VelocityCommand(header(0, capture), v_m_s=0.3, omega_rad_s=0.1, law="hybrid"))
            if i % 10 == 0:
                status.put(PlatformStatus(header(0), connected=True, battery_v=12.5, motors_enabled=True))
                diag.put(ServiceStatus(header(0), service="fakesvc", pid=os.getpid(), uptime_s=i / 20, counters={"n": i}))
                frames.put_raw(b"\xc1garbage")
            i += 1
            await asyncio.sleep(0.05)
        out, err = proc.communicate(timeout=20)
    finally:
        bus.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.decode()[-2000:]
    lines = [json.loads(line) for line in out.decode().strip().splitlines()]  # every line is one JSON object
    *snapshots, final = lines
    assert final["final"] is True and final["messages"]["camera/frame"] > 0
    assert final["rejected"] > 0 and final["rejected_by_key"]["camera/frame"] > 0
    assert final["services"] == {"fakesvc": True}
    assert len(snapshots) >= 3
    live = [s for s in snapshots if s["rates_hz"].get("tracker/state", 0) > 0]
    assert live, snapshots[-1]
    last = live[-1]
    assert 5 < last["rates_hz"]["camera/frame"] < 40  # published at about 20 Hz
    assert last["latency_ms"]["camera/frame"]["p50"] >= 40.0  # now - capture_stamp
    assert last["tracker"]["status"] == "tracking" and last["tracker"]["tz_m"] == 1.6
    assert last["cmd_vel"]["v_m_s"] == 0.3 and last["cmd_vel"]["law"] == "hybrid"
    assert any(s["battery_v"] == 12.5 for s in snapshots)
    svc = [s["services"]["fakesvc"] for s in snapshots if "fakesvc" in s["services"]]
    assert svc and all(entry["alive"] for entry in svc)
    assert any(entry.get("pid") == os.getpid() for entry in svc)


def test_monitor_core_marks_lost_services_and_silent_keys():
    state = MonitorState("follow/r")
    state.on_alive("tracker", True)
    state.on_sample("follow/r/tracker/state", TrackerState(header(1), status="lost").encode(), now=time.time())
    snap = state.snapshot()
    assert snap["services"]["tracker"]["alive"] and snap["tracker"]["status"] == "lost"
    state.on_alive("tracker", False)
    snap = state.snapshot()
    assert snap["services"]["tracker"]["alive"] is False
    assert snap["rates_hz"]["tracker/state"] == 0.0  # known key, nothing in this window


def test_no_frames_subscribes_to_everything_but_the_camera():
    from follow.commands.monitor import monitored_keys
    from shared.keys import keys

    k = keys("m")
    assert monitored_keys(k) == ["follow/m/**"]
    subset = monitored_keys(k, no_frames=True)
    assert "follow/m/camera/frame" not in subset
    assert {"follow/m/tracker/state", "follow/m/controller/cmd_vel", "follow/m/hardware/status", "follow/m/diag/*"} <= set(subset)


async def test_monitor_shows_capture_refusing_frames_and_why(hub_endpoint, tmp_path):
    """Issue 18.1: a real capture process refusing frames (images of another size than the
    first) and a real `follow monitor`: the refusals and their reason are in the JSON and the
    table, not only in capture.log."""
    import cv2

    robot = "opsrefuse"
    images = tmp_path / "images"
    images.mkdir()
    cv2.imwrite(str(images / "a.png"), np.full((72, 128, 3), 90, np.uint8))  # sets the size: 128x72
    for i in range(3):
        cv2.imwrite(str(images / f"b{i}.png"), np.full((48, 64, 3), 30, np.uint8))
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))  # the hub
    capture = subprocess.Popen([sys.executable, "-m", "services.capture", "--source", "images", "--path", str(images),
                                "--fps", "20", "--set", "capture.loop=true"],
                               env={**env, "FOLLOW_ROBOT": robot, "FOLLOW_ZENOH_CONNECT": hub_endpoint,
                                    "FOLLOW_ZENOH_LISTEN": "tcp/127.0.0.1:0"},
                               stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=open(tmp_path / "capture.log", "wb"))
    try:
        monitor = [sys.executable, "-m", "follow", "monitor", "--duration", "4", "--interval", "1", "--no-frames",
                   "--connect", hub_endpoint, "--robot", robot]
        as_json, table = await asyncio.gather(run_tool(monitor + ["--json"], env), run_tool(monitor, env))  # side by side
    finally:
        capture.terminate()
        capture.wait(10)
        bus.close()
    assert as_json.returncode == 0 and table.returncode == 0, as_json.stderr + table.stderr
    snapshots = [json.loads(line) for line in as_json.stdout.strip().splitlines()][:-1]
    refused = [s["services"]["capture"]["refused"]["frames_refused"] for s in snapshots
               if s["services"].get("capture", {}).get("refused")]
    assert refused, snapshots[-1]
    assert refused[-1]["count"] >= 3 and refused[-1]["reason"] == "size 64x48, expected 128x72"
    assert "REFUSED  capture:" in table.stdout and "frames refused: size 64x48, expected 128x72" in table.stdout


async def run_tool(argv, env) -> subprocess.CompletedProcess:
    """Run a CLI as its own process without blocking this test's loop (the hub's)."""
    proc = await asyncio.create_subprocess_exec(*argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                                stderr=subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 60)
    return subprocess.CompletedProcess(argv, proc.returncode, out.decode(), err.decode())


def test_monitor_core_shows_where_the_robot_is():
    """Issue 18.7: the odometry pose, not only its rate."""
    from follow.commands.monitor import render_table
    from shared.messages import Odometry

    state = MonitorState("follow/r")
    state.on_sample("follow/r/hardware/odom", Odometry(header(1), x_m=1.25, y_m=-0.5, theta_rad=np.radians(30), v_m_s=0.4).encode())
    snap = state.snapshot()
    assert snap["odom"]["x_m"] == 1.25 and snap["odom"]["y_m"] == -0.5
    assert "odom     x +1.25 m  y -0.50 m  theta +30 deg  v +0.40 m/s" in render_table(snap, "r")
    assert "odom     -" in render_table(MonitorState("follow/r").snapshot(), "r")


def test_monitor_core_shows_the_follower_state():
    """Issue 14.1: following / searching / given up, from controller/state."""
    from follow.commands.monitor import render_table
    from shared.messages import FollowerState, Header

    state = MonitorState("follow/r")
    assert "follower -" in render_table(state.snapshot(), "r")
    msg = FollowerState(Header(1, 100.0, 100.0), state="searching", since=98.0, bearing_rad=np.radians(-70))
    state.on_sample("follow/r/controller/state", msg.encode(), now=100.5)
    snap = state.snapshot(now=101.0)
    assert snap["follower"]["state"] == "searching" and snap["follower"]["for_s"] == 3.0
    assert "follower searching  for 3.0 s  searching at -70 deg" in render_table(snap, "r")


def test_monitor_core_shows_whether_the_target_is_detected():
    from follow.commands.monitor import render_table
    from shared.messages import PoseMeasurement

    state = MonitorState("follow/r")
    for i in range(4):
        state.on_sample("follow/r/perception/pose", PoseMeasurement(header(i), detected=i != 1, tz=1.5, inliers=40, matches=90,
                                                                    certainty=0.5).encode())
    snap = state.snapshot()
    assert snap["target"]["detected"] and (snap["target"]["detections"], snap["target"]["poses"]) == (3, 4)
    assert "target   DETECTED  in 3 of 4 frames  inliers 40/90  certainty 0.50  tz 1.50 m" in render_table(snap, "r")
    assert MonitorState("follow/r").snapshot()["target"] is None


def test_monitor_core_shows_the_nearest_sonar_echo_ahead_and_behind():
    """Issue 14 item 4: the sonar is visible in the monitor."""
    from follow.commands.monitor import render_table
    from services.hardware.service import sonar_message
    from services.hardware.sonar import SonarRing

    ring = SonarRing()
    ring.start(0.0)
    ring.update([(4, 0.82), (5, 1.4), (11, 2.1)], 0.2)
    state = MonitorState("follow/r")
    state.on_sample("follow/r/hardware/sonar", sonar_message(ring, 0.5).encode())
    snap = state.snapshot()
    assert snap["sonar"]["front"] == {"range_m": 0.82, "transducer": 4, "echo": True}
    assert snap["sonar"]["rear"]["transducer"] == 11 and snap["sonar"]["oldest_reading_s"] == 0.5
    assert "sonar    front 0.82 m (#4)  rear 2.10 m (#11)  oldest reading 0.5 s" in render_table(snap, "r")
    quiet = SonarRing()
    quiet.start(0.0)
    state.on_sample("follow/r/hardware/sonar", sonar_message(quiet, 0.1).encode())
    assert "front nothing within 4.3 m" in render_table(state.snapshot(), "r")
    assert "sonar    -" in render_table(MonitorState("follow/r").snapshot(), "r")
