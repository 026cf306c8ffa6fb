"""`follow replay --only perception,tracker`: the real services run on recorded frames."""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from follow.recording import Recorder

REPO = Path(__file__).resolve().parents[2]
ROBOT = "opsreplay"
N_FRAMES = 20


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A recording of rendered frames of the sim target walking about, 10 Hz, plus odometry;
    and a robot config whose template is the target's enrolment view."""
    from services.capture import render
    from shared.messages import Frame, Odometry, Header

    folder = tmp_path_factory.mktemp("replay")
    template = render.fronto_parallel_template(1.5)
    cv2.imwrite(str(folder / "template.png"), template.image)
    path = folder / "walk.mcap"
    start = time.time() - 3600.0  # an hour ago: stale unless replay restamps
    rec = Recorder(path, ROBOT, [f"follow/{ROBOT}/**"], compression="lz4")
    for i in range(N_FRAMES):
        stamp = start + 0.1 * i
        t = np.array([0.15 * np.sin(0.3 * i), 0.0, 1.6 + 0.02 * i])
        image = render.render_view(render.rot_y(0.1 * np.sin(0.2 * i)), t)
        frame = Frame.from_image(image, Header(i + 1, stamp, stamp), source="test")
        rec.write(f"follow/{ROBOT}/camera/frame", frame.encode(), int((stamp + 0.002) * 1e9))
        odom = Odometry(Header(i + 1, stamp + 0.05, stamp + 0.05), x_m=0.01 * i)
        rec.write(f"follow/{ROBOT}/hardware/odom", odom.encode(), int((stamp + 0.051) * 1e9))
    rec.close()
    # the template's physical width: its pixel count times metres per template pixel
    config = folder / "robot.toml"
    config.write_text(f"""
[bus]
robot = "{ROBOT}"
[perception]
template = "{folder / 'template.png'}"
template_width_m = {template.image.shape[1] * template.plane_from_pixel[0, 0]}
camera = "sim"
""")
    return path, config


def test_replay_only_perception_and_tracker_on_recorded_frames(recorded, tmp_path):
    path, config = recorded
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    proc = subprocess.run([sys.executable, "-m", "follow", "replay", str(path), "--only", "perception,tracker",
                           "--config", str(config), "--log-dir", str(tmp_path / "logs"), "--json"],
                          env=env, capture_output=True, text=True, timeout=180, cwd=REPO)
    logs = "".join(p.read_text()[-1500:] for p in (tmp_path / "logs").glob("*.log")) if (tmp_path / "logs").exists() else ""
    assert proc.returncode == 0, proc.stderr + logs
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["frames"] == N_FRAMES
    assert result["replayed"] == {"camera/frame": N_FRAMES, "hardware/odom": N_FRAMES}  # nothing the services publish
    assert "perception/pose" in result["skipped_topics"] and "tracker/state" in result["skipped_topics"]
    # perception works on the newest frame and may skip some when busy, never invent any
    assert 0 < result["poses"] <= N_FRAMES, logs
    assert result["detections"] > 0, logs
    assert result["states"] > 0, logs
    assert result["exits"] == {"perception": [0], "tracker": [0]}
