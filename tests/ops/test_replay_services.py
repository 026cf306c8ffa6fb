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

from shared.recording import Recorder

REPO = Path(__file__).resolve().parents[2]
ROBOT = "opsreplay"
N_FRAMES = 20


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A recording of rendered frames of the sim target walking about, 10 Hz, plus odometry;
    and a robot config whose template is the target's enrolment view."""
    from services.capture import render
    from shared.geometry import rot_y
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
        image = render.render_view(rot_y(0.1 * np.sin(0.2 * i)), t)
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


def _replay(args, tmp_path) -> subprocess.CompletedProcess:
    """`follow replay` as its own process, its temporary files in a folder of the test's own."""
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0", "TMPDIR": str(tmp)}
    return subprocess.run([sys.executable, "-m", "follow", "replay", *args], env=env, capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)


def test_replay_only_stops_waiting_when_a_launched_service_exits(recorded, tmp_path):
    """Issue 18.4: perception without a template exits 2 at once; replay used to wait the whole
    ready timeout (30 s) for it. Here the timeout is 600 s and the process limit 120 s: only a
    replay that stops waiting when the service exits passes. Nothing is left in TMPDIR (18.7)."""
    path, _config = recorded
    proc = _replay([str(path), "--only", "perception,tracker", "--robot", ROBOT, "--ready-timeout", "600"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert errors == ["follow replay: error: perception exited with 2 before it was ready: "
                      "config: perception: template: set the template image file"], proc.stderr
    assert list((tmp_path / "tmp").iterdir()) == []  # no follow-replay-* folder left behind


def test_replay_only_leaves_no_temporary_logs_and_says_what_was_produced(recorded, tmp_path):
    path, config = recorded
    proc = _replay([str(path), "--only", "perception", "--config", str(config)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert list((tmp_path / "tmp").iterdir()) == []
    summary = proc.stdout.strip().splitlines()[-1]
    assert summary.startswith(f"replayed {2 * N_FRAMES} messages ({N_FRAMES} frames) in ") and "; perception produced " in summary
    assert "{" not in summary and summary.endswith(" perception/pose")  # a sentence, not a Python dict
