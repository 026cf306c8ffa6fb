"""The perception service as a real OS process over real Zenoh: rendered frames in,
pose measurements out; garbage and stale frames refused and counted; bad config exits 2."""
import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from services.perception.perception_config import PerceptionConfig
from shared.bus import Bus, BusConfig
from shared.messages import Frame, Header, PoseMeasurement, ServiceStatus

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.e2e


def start(endpoint, robot, log, *args):
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_ROBOT": robot,
           "FOLLOW_ZENOH_CONNECT": endpoint, "FOLLOW_ZENOH_LISTEN": "tcp/127.0.0.1:0"}
    return subprocess.Popen([sys.executable, "-m", "services.perception", *args], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=open(log, "wb"), cwd=REPO)


async def test_frames_in_poses_out_garbage_and_stale_refused(hub_endpoint, tmp_path, enrolment, render):
    image, width = enrolment
    cv2.imwrite(str(tmp_path / "template.png"), image)
    robot = "perctest"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    process = start(hub_endpoint, robot, tmp_path / "perception.log", "--set", f"perception.template='{tmp_path / 'template.png'}'",
                    "--set", f"perception.template_width_m={width}", "--set", "perception.camera='sim'")
    try:
        poses, status = [], {}
        bus.subscribe(bus.keys.pose, PoseMeasurement, poses.append)
        bus.subscribe(bus.keys.diag("perception"), ServiceStatus, lambda m: status.__setitem__("last", m))
        frame_pub = bus.publisher(bus.keys.frame)
        raw = bus.publisher(bus.keys.frame)
        frame, _, _ = render(yaw_deg=20, tz=1.8, tx=0.1)
        for _ in range(200):  # wait for the service to be up (its heartbeat)
            if "last" in status:
                break
            await asyncio.sleep(0.05)
        assert "last" in status, (tmp_path / "perception.log").read_text()
        for _ in range(100):  # until the service's subscription reaches our publisher
            stamp = time.time()
            frame_pub.put(Frame.from_image(frame, Header(1, stamp, stamp)))
            await asyncio.sleep(0.1)
            if poses:
                break
        assert poses, (tmp_path / "perception.log").read_text()
        await asyncio.sleep(0.3)
        poses.clear()
        rejected_before = status["last"].rejected
        sent = []
        for k in range(8):
            stamp = time.time()
            msg = Frame.from_image(frame, Header(100 + k, stamp, stamp), pan_rad=0.05 * k, tilt_rad=-0.02)
            frame_pub.put(msg)
            sent.append(msg)
            raw.put_raw(b"\x93garbage")
            await asyncio.sleep(0.15)
        old = time.time() - 5.0
        frame_pub.put(Frame.from_image(frame, Header(999, old, old)))  # stale: 5 s old
        warm_up = lambda: [p for p in poses if p.frame_seq == 1]  # noqa: E731 (late answers to the warm-up frames)
        for _ in range(200):  # the heartbeat comes once a second
            last = status["last"]
            if len(poses) - len(warm_up()) >= 6 and last.counters.get("stale_frames", 0) >= 1 and last.rejected >= rejected_before + 8:
                break
            await asyncio.sleep(0.05)
        for late in warm_up():
            poses.remove(late)
        assert len(poses) >= 6
        by_seq = {f.header.seq: f for f in sent}
        for pose in poses:
            assert pose.detected and pose.frame_seq in by_seq and pose.frame_seq != 999
            source = by_seq[pose.frame_seq]
            assert pose.header.capture_stamp == source.header.capture_stamp
            assert pose.frame_pan_rad == pytest.approx(source.pan_rad) and pose.frame_tilt_rad == pytest.approx(-0.02)
            assert abs(pose.tz - 1.8) < 0.05 and abs(pose.yaw - 0.349) < 0.03 and pose.matcher == PerceptionConfig().matcher
            assert pose.yaw_measured and 0 < pose.yaw_sigma_rad < 0.1  # a clear view, its points all over the target
            assert 0 < pose.certainty <= 1 and 0 <= pose.weight < 1 and pose.inliers <= pose.matches
        counters = status["last"].counters
        assert counters["stale_frames"] >= 1 and status["last"].rejected >= rejected_before + 8
        assert counters["yaw_unmeasured"] == 0  # every view clear
        # per result path, the frames and their CPU time; every processed frame counted under one path
        by_path = {name[len("frames_"):]: n for name, n in counters.items() if name.startswith("frames_") and name != "frames_rewritten"}
        assert sum(by_path.values()) == counters["processed"] and by_path.get("klt", 0) > 0
        assert all(counters[f"cpu_ms_{path}"] > 0 for path in by_path)
    finally:
        process.send_signal(signal.SIGTERM)
        code = process.wait(15)
        bus.close()
    assert code == 0


def test_bad_template_or_camera_exits_2(hub_endpoint, tmp_path):
    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), (cv2.UMat(100, 100, cv2.CV_8UC3, (80, 80, 80)).get()))
    cases = [
        (["--set", "perception.template=''"], "set the template"),
        (["--set", f"perception.template='{tmp_path / 'missing.png'}'"], "not found"),
        (["--set", f"perception.template='{flat}'"], "texture"),
        (["--set", f"perception.template='{flat}'", "--set", "perception.camera='/nonexistent.json'"], "perception.camera"),
        (["--set", "perception.matcher='surf'"], "matcher"),
    ]
    for args, message in cases:
        log = tmp_path / "p.log"
        process = start(hub_endpoint, "perctest2", log, *args)
        assert process.wait(30) == 2, log.read_text()
        assert message in log.read_text()


def test_sim_template_is_the_renderers_enrolment_view():
    from services.perception.service import PerceptionServiceConfig, build_perception
    from shared.config import ConfigError

    perception = build_perception(PerceptionServiceConfig(template="sim:2.0", camera="sim"))
    assert perception.template.size == (106, 132)
    assert perception.template.width_m == pytest.approx(106 * 2.0 / 525.0)
    with pytest.raises(ConfigError, match="perception.template"):
        build_perception(PerceptionServiceConfig(template="sim:far"))


def test_no_calibration_means_no_pose_never_the_sims_lens_on_a_real_template(tmp_path, enrolment):
    """Issue 18 item 2: outside the sim an unset [perception] camera gives no pose (the service
    warns loudly), not the simulator's 640x480 lens; the sim's own template keeps the sim's lens."""
    from services.perception.service import PerceptionServiceConfig, build_perception

    cv2.imwrite(str(tmp_path / "shirt.png"), enrolment[0])
    real = build_perception(PerceptionServiceConfig(template=str(tmp_path / "shirt.png"), template_width_m=enrolment[1]))
    assert real.undistort is None
    assert build_perception(PerceptionServiceConfig(template="sim:2.0")).undistort is not None
