"""The world and capture as real OS processes over real Zenoh on loopback, with the real
drivers on the world's pseudo-terminals."""
import asyncio
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.capture.sources import SimSource
from services.hardware.pioneer import PioneerDriver
from services.hardware.ptu_d46 import PtuD46
from shared.bus import Bus, BusConfig
from shared.camera import sim_camera
from shared.messages import Frame, ServiceStatus, SimControl, SimTruth, header

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.e2e


def spawn(module: str, args: list[str], endpoint: str, robot: str, log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_ROBOT": robot,
           "FOLLOW_ZENOH_CONNECT": endpoint, "FOLLOW_ZENOH_LISTEN": "tcp/127.0.0.1:0"}
    return subprocess.Popen([sys.executable, "-m", module, *args], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=open(log, "wb"), cwd=REPO)


def stop(process: subprocess.Popen) -> int:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
    try:
        return process.wait(10)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


async def wait_for(condition, timeout: float, what: str) -> None:
    for _ in range(int(timeout / 0.05)):
        if condition():
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


async def test_world_and_capture_publish_agreeing_truth_and_frames(hub_endpoint, tmp_path):
    robot = "simtest"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    world = spawn("services.sim", ["--scenario", "circle", "--speed", "1.0", "--duration", "30",
                                   "--pioneer-link", str(tmp_path / "p3at"), "--ptu-link", str(tmp_path / "ptu"),
                                   "--set", "world.name=ideal"],  # frames and truth agree exactly in the ideal world
                  hub_endpoint, robot, tmp_path / "sim.log")
    capture = spawn("services.capture", ["--fps", "10", "--set", "capture.noise_std=0", "--set", "world.name=ideal"],
                    hub_endpoint, robot, tmp_path / "capture.log")
    try:
        truths: dict[float, SimTruth] = {}
        frames: list[Frame] = []
        statuses: dict[str, ServiceStatus] = {}
        bus.subscribe(bus.keys.truth, SimTruth, lambda m: truths.__setitem__(m.header.stamp, m))
        bus.subscribe(bus.keys.frame, Frame, frames.append)
        bus.subscribe(bus.keys.diag("*"), ServiceStatus, lambda m: statuses.__setitem__(m.service, m))
        await wait_for(lambda: len(frames) >= 3, 40.0, "the first frames")
        standing = max(truths.values(), key=lambda m: m.t_s)
        assert standing.person_speed_m_s == 0.0  # the person waits for the start control
        control = bus.publisher(bus.keys.sim_control)
        control.put(SimControl(header(0), command="start"))
        await wait_for(lambda: max(truths.values(), key=lambda m: m.t_s).person_speed_m_s > 0.5, 5.0, "the walk")
        await wait_for(lambda: len(frames) >= 12, 40.0, "12 frames")

        # The real drivers open the world's ptys and drive/point the emulators.
        driver = PioneerDriver(str(tmp_path / "p3at"))
        await driver.start()
        ptu = PtuD46(str(tmp_path / "ptu"))
        await ptu.open()
        try:
            first = max(truths.values(), key=lambda m: m.t_s)
            await ptu.set_position(math.radians(10.0), 0.0)
            for _ in range(20):  # command as the controller does: the driver zeroes a command 0.4 s old
                driver.set_velocity(0.3, 0.0)
                await asyncio.sleep(0.1)
            last = max(truths.values(), key=lambda m: m.t_s)
            assert last.robot_x_m - first.robot_x_m > 0.2  # the truth shows the robot moving
            assert last.pan_rad == pytest.approx(math.radians(10.0), abs=0.01)  # and the PTU turned
            # Noise on the robot's serial link: the driver rejects the garbage and keeps the link.
            rejected = driver.rejected_packets
            control.put(SimControl(header(0), command="serial-noise", duration_s=0.5))
            for _ in range(20):
                driver.set_velocity(0.3, 0.0)
                await asyncio.sleep(0.1)
            assert driver.rejected_packets > rejected and driver.connected
            assert max(truths.values(), key=lambda m: m.t_s).cmd_v_m_s == pytest.approx(0.3, abs=0.01)
        finally:
            await driver.close()
            await ptu.close()

        # Truth at about 50 Hz of simulated time.
        ts = sorted(m.t_s for m in truths.values())
        assert 30 <= len(ts) / (ts[-1] - ts[0]) <= 60

        # Frames: right size, increasing sequence numbers, each stamped with a truth it depicts.
        seqs = [f.header.seq for f in frames]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        matched = [f for f in frames if f.header.capture_stamp in truths]
        assert len(matched) >= 0.8 * len(frames)
        for frame in matched:
            assert (frame.width, frame.height, frame.encoding, frame.source) == (640, 480, "bgr8", "sim")
            truth = truths[frame.header.capture_stamp]
            assert (frame.pan_rad, frame.tilt_rad) == (truth.pan_rad, truth.tilt_rad)
        # A frame looks like the scene rendered here from its truth (same lens, no noise; the
        # capture's motion blur is the only difference).
        local = SimSource(sim_camera(), noise_std=0.0)
        for frame in matched[-3:]:
            mine, _ = local.render(truths[frame.header.capture_stamp])
            a, b = frame.image().astype(float).ravel(), mine.astype(float).ravel()
            assert np.corrcoef(a, b)[0, 1] > 0.9
        assert np.abs(matched[0].image().astype(int) - matched[-1].image().astype(int)).mean() > 3  # the scene changes

        await wait_for(lambda: {"sim", "capture"} <= set(statuses), 5.0, "heartbeats")
        assert statuses["capture"].counters.get("frames_out", 0) >= 12
        assert statuses["capture"].counters.get("frames_refused", 0) == 0
    finally:
        codes = stop(capture), stop(world)
        bus.close()
    assert codes == (0, 0), (tmp_path / "capture.log").read_text()[-2000:] + (tmp_path / "sim.log").read_text()[-2000:]
    assert not (tmp_path / "p3at").exists()  # the world removed its links on the way out


async def test_scheduled_unplug_removes_the_link_and_brings_it_back(tmp_path):
    from follow.supervisor import free_port

    link = tmp_path / "p3at"
    world = spawn("services.sim", ["--autostart", "--pioneer-link", str(link), "--inject", "unplug:pioneer@1.0:1.0",
                                   "--duration", "20", "--connect", "", "--listen", f"tcp/127.0.0.1:{free_port()}"],
                  "", "simtest2", tmp_path / "sim.log")
    try:
        await wait_for(link.exists, 15.0, "the pty link")
        first = os.readlink(link)
        await wait_for(lambda: not link.exists(), 10.0, "the unplug")
        await wait_for(link.exists, 5.0, "the link to come back")
        assert os.path.exists(os.readlink(link))  # a live pty behind the same symlink again
    finally:
        code = stop(world)
    log = (tmp_path / "sim.log").read_text()
    assert code == 0 and "fault: unplug on pty" in log, log[-2000:]
    assert first.startswith("/dev/pts/")
