"""docs/operations.md "Bringing up a real camera", on real footage: the 1280x720 frames of
../shared/data/pot-V25_2 stand in for the camera (an image folder), the template is enrolled
from the first frame with `follow enrol`, `follow run --check` passes, and `follow monitor`
shows the target detected while `follow run` runs capture and perception as real processes.
Before issue 18.1 every frame was refused against a 640x480 default and nothing said so."""
import asyncio
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from follow.supervisor import free_port

REPO = Path(__file__).resolve().parents[2]
FOOTAGE = (REPO / ".." / "shared" / "data" / "pot-V25_2").resolve()
ROBOT = "realcam"

pytestmark = pytest.mark.e2e


async def _tool(*args, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "follow", *args, env=env, cwd=cwd,
                                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 180)
    return subprocess.CompletedProcess(args, proc.returncode, out.decode(), err.decode())


async def test_a_real_1280x720_camera_from_enrolment_to_a_detection_in_the_monitor(tmp_path, follow_cli, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative paths in the config are relative to where the services run
    frames = FOOTAGE / "frames"
    assert (frames / "00000001.jpg").is_file(), f"the real footage is missing: {frames} (../shared/data/pot-V25_2)"
    # 2. enrol: the poster in the first frame (its ground-truth corners' bounding box)
    x1, y1, x2, y2, x3, y3, x4, y4 = map(float, (FOOTAGE / "V25_2_gt_points.txt").read_text().split("\n")[0].split())
    box = [round(min(x1, x4)), round(max(y1, y2)), round(min(x2, x3) - min(x1, x4)), round(min(y3, y4) - max(y1, y2))]
    enrol = follow_cli("enrol", "--image", str(frames / "00000001.jpg"), "--box", *map(str, box), "--width-m", "0.42",
                       "--distance-m", "1.5", "--out", str(tmp_path / "template.png"))
    assert enrol.returncode == 0, enrol.stderr
    # 1. the calibration: here a declared nominal lens for this clip (no chessboard in it)
    (tmp_path / "camera.json").write_text(json.dumps({"width": 1280, "height": 720, "dist": [0.0] * 5,
                                                      "K": [[1000.0, 0.0, 639.5], [0.0, 1000.0, 359.5], [0.0, 0.0, 1.0]]}))
    # 3. the config: no frame size given, capture takes the camera's own
    hub = f"tcp/127.0.0.1:{free_port()}"
    (tmp_path / "robot.toml").write_text(f"""
[bus]
robot = "{ROBOT}"
connect = ["{hub}"]
[run]
services = ["capture", "perception"]
[capture]
source = "images"
path = "{frames}"
loop = true
fps = 5.0
[perception]
template = "template.png"
template_width_m = 0.42
camera = "camera.json"
""")
    check = follow_cli("run", "--config", str(tmp_path / "robot.toml"), "--check")
    assert check.returncode == 0 and check.stdout.startswith(f"{tmp_path / 'robot.toml'}: valid"), check.stderr
    # 4. run, 5. monitor
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    run = await asyncio.create_subprocess_exec(sys.executable, "-m", "follow", "run", "--config", "robot.toml", "--duration", "120",
                                               env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        snapshots = []
        for _ in range(6):  # the services start within seconds; on a loaded machine it may take a few rounds
            monitor = await _tool("monitor", "--config", "robot.toml", "--duration", "5", "--interval", "1", "--json", cwd=tmp_path)
            assert monitor.returncode == 0, monitor.stderr
            snapshots += [json.loads(line) for line in monitor.stdout.strip().splitlines()][:-1]
            if any((s["target"] or {}).get("detected") for s in snapshots):
                break
    finally:
        run.terminate()
        _, run_err = await asyncio.wait_for(run.communicate(), 60)
    detected = [s for s in snapshots if (s["target"] or {}).get("detected")]
    logs = "".join((tmp_path / "logs" / f"{n}.log").read_text()[-1500:] for n in ("capture", "perception"))
    assert detected, logs + run_err.decode()
    assert detected[-1]["target"]["inliers"] >= 12 and 0.5 < detected[-1]["target"]["tz_m"] < 5.0
    assert all(not s["services"].get("capture", {}).get("refused") for s in snapshots)  # no frame refused
    assert "source images " + str(frames) + ", 1280x720" in logs
    assert run.returncode == 0, run_err.decode()
