"""`follow run` with all five services of the real robot, against emulated hardware: the
P3-AT emulator over TCP (as MobileSim serves it), the PTU-D46 emulator behind a real
pseudo-terminal, and a folder of rendered frames as the camera."""
import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from follow.supervisor import free_port
from shared.bus import Bus, BusConfig
from shared.messages import Odometry, PoseMeasurement, VelocityCommand

REPO = Path(__file__).resolve().parents[2]
ROBOT = "runall"

pytestmark = pytest.mark.e2e


def _frames(folder: Path) -> float:
    """Rendered views of the sim target 1.9-2.1 m ahead (farther than the 1.5 m to keep);
    returns the template's physical width."""
    render = pytest.importorskip("services.capture.render")
    template = render.fronto_parallel_template(1.5)
    cv2.imwrite(str(folder / "template.png"), template.image)
    frames = folder / "frames"
    frames.mkdir()
    for i in range(8):
        t = np.array([0.1 * np.sin(0.8 * i), 0.0, 1.9 + 0.03 * i])
        cv2.imwrite(str(frames / f"{i:03d}.png"), render.render_view(render.rot_y(0.05 * np.sin(i)), t))
    return template.image.shape[1] * template.plane_from_pixel[0, 0]


async def test_follow_run_drives_the_emulated_robot_from_camera_frames(tmp_path):
    width_m = _frames(tmp_path)
    hub = f"tcp/127.0.0.1:{free_port()}"
    pioneer_port = free_port()
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    emulators = subprocess.Popen([sys.executable, "-m", "services.hardware.emulators", "--pioneer-tcp", str(pioneer_port),
                                  "--ptu-link", str(tmp_path / "ptu")], env=env, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    config = tmp_path / "robot.toml"
    config.write_text(f"""
[bus]
robot = "{ROBOT}"
connect = ["{hub}"]
[run]
log_dir = "{tmp_path / 'logs'}"
[capture]
source = "images"
path = "{tmp_path / 'frames'}"
loop = true
fps = 10.0
[perception]
template = "{tmp_path / 'template.png'}"
template_width_m = {width_m}
camera = "sim"
[controller]
law = "hybrid"
desired_range_m = 1.5
[hardware]
pioneer_port = "socket://127.0.0.1:{pioneer_port}"
ptu_port = "{tmp_path / 'ptu'}"
""")
    run = None
    bus = None
    try:
        for _ in range(100):  # the emulator's pty link appears
            if (tmp_path / "ptu").exists():
                break
            await asyncio.sleep(0.05)
        run = subprocess.Popen([sys.executable, "-m", "follow", "run", "--config", str(config), "--duration", "9", "--json"],
                               env=env, cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        bus = Bus.open(BusConfig(robot=ROBOT, connect=[hub], listen=["tcp/127.0.0.1:0"]))
        poses: list[PoseMeasurement] = []
        commands: list[VelocityCommand] = []
        odometry: list[Odometry] = []
        bus.subscribe(bus.keys.pose, PoseMeasurement, poses.append)
        bus.subscribe(bus.keys.cmd_vel, VelocityCommand, commands.append)
        bus.subscribe(bus.keys.odom, Odometry, odometry.append)
        deadline = time.monotonic() + 60
        while run.poll() is None and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        out, err = run.communicate(timeout=30)
    finally:
        if bus is not None:
            bus.close()
        if run is not None and run.poll() is None:
            run.kill()
        emulators.send_signal(signal.SIGTERM)
        emulators.communicate(timeout=20)
    logs = "".join(p.read_text()[-800:] for p in (tmp_path / "logs").glob("*.log"))
    assert run.returncode == 0, err.decode()[-2000:] + logs
    result = json.loads(out.decode().strip().splitlines()[-1])
    assert all(result["alive_seen"].values()), result
    assert result["restarts"] == {s: 0 for s in result["services"]}, logs
    assert all(codes == [0] for codes in result["exits"].values()), result["exits"]
    detected = [p for p in poses if p.detected]
    assert detected, logs
    assert all(1.6 < p.tz < 2.5 for p in detected)  # the rendered target is 1.9-2.1 m ahead
    tracking = [c for c in commands if c.reason == "track"]
    assert tracking and max(c.v_m_s for c in tracking) > 0.05, (sorted({c.reason for c in commands}), logs)
    assert odometry and odometry[-1].x_m > 0.02, logs  # the emulated P3-AT drove towards the target
