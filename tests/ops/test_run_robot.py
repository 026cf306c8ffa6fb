"""`follow run` with all five services of the real robot, against emulated hardware: the
P3-AT emulator over TCP (as MobileSim serves it), the PTU-D46 emulator behind a real
pseudo-terminal, and a folder of rendered frames as the camera: deploy/config/bench.toml
and deploy/bench/make_frames.py, as docs/operations.md tells a user to run them."""
import asyncio
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from follow.supervisor import free_port
from shared.bus import Bus, BusConfig
from shared.messages import Odometry, PoseMeasurement, VelocityCommand

REPO = Path(__file__).resolve().parents[2]
ROBOT = "runall"

pytestmark = pytest.mark.e2e


def _bench(folder: Path) -> float:
    """deploy/bench/make_frames.py into ``folder/bench``: frames 1.9-2.1 m ahead, the template."""
    spec = importlib.util.spec_from_file_location("make_frames", REPO / "deploy" / "bench" / "make_frames.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.make(folder / "bench")


async def test_follow_run_drives_the_emulated_robot_from_camera_frames(tmp_path):
    width_m = _bench(tmp_path)
    bench = tomllib.loads((REPO / "deploy" / "config" / "bench.toml").read_text())
    assert bench["perception"]["template_width_m"] == pytest.approx(width_m, abs=5e-4)  # the example says what the script makes
    hub = f"tcp/127.0.0.1:{free_port()}"
    pioneer_port = free_port()
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    emulators = subprocess.Popen([sys.executable, "-m", "services.hardware.emulators", "--pioneer-tcp", str(pioneer_port),
                                  "--ptu-link", str(tmp_path / "ptu")], env=env, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # deploy/config/bench.toml as written, but on this test's free ports (run from tmp_path: bench/ is relative)
    overrides = [f'bus.robot="{ROBOT}"', f'bus.connect=["{hub}"]', f'hardware.pioneer_port="socket://127.0.0.1:{pioneer_port}"',
                 f'hardware.ptu_port="{tmp_path / "ptu"}"']
    run = None
    bus = None
    try:
        for _ in range(100):  # the emulator's pty link appears
            if (tmp_path / "ptu").exists():
                break
            await asyncio.sleep(0.05)
        run = subprocess.Popen([sys.executable, "-m", "follow", "run", "--config", str(REPO / "deploy" / "config" / "bench.toml"),
                                *[a for o in overrides for a in ("--set", o)], "--json"],
                               env=env, cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        bus = Bus.open(BusConfig(robot=ROBOT, connect=[hub], listen=["tcp/127.0.0.1:0"]))
        poses: list[PoseMeasurement] = []
        commands: list[VelocityCommand] = []
        odometry: list[Odometry] = []
        bus.subscribe(bus.keys.pose, PoseMeasurement, poses.append)
        bus.subscribe(bus.keys.cmd_vel, VelocityCommand, commands.append)
        bus.subscribe(bus.keys.odom, Odometry, odometry.append)
        def driven() -> bool:  # what the assertions below need, whatever the machine's load
            return (any(p.detected for p in poses) and any(c.reason == "track" and c.v_m_s > 0.05 for c in commands)
                    and bool(odometry) and odometry[-1].x_m > 0.02)

        deadline = time.monotonic() + 180
        while run.poll() is None and time.monotonic() < deadline and not driven():
            await asyncio.sleep(0.1)
        run.send_signal(signal.SIGINT)  # Ctrl-C, as a user stops it
        out, err = run.communicate(timeout=30)
    finally:
        if bus is not None:
            bus.close()
        if run is not None and run.poll() is None:
            run.kill()
        emulators.send_signal(signal.SIGTERM)
        emulators.communicate(timeout=20)
    logs = "".join(p.read_text()[-800:] for p in (tmp_path / "bench" / "logs").glob("*.log"))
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
