"""follow/commands/common.py: the --camera option's calibration, ending a child process."""
import signal
import subprocess
import sys

import pytest

from follow.commands.common import CliError, camera_from_arg, stop_process
from shared.camera import CameraModel, sim_camera


def test_camera_from_arg_loads_a_calibration_and_refuses_bad_files_in_one_line(tmp_path):
    assert camera_from_arg(None) is None and camera_from_arg("") is None
    sim_camera().save(tmp_path / "camera.json")
    assert isinstance(camera_from_arg(str(tmp_path / "camera.json")), CameraModel)
    with pytest.raises(CliError, match="camera file not found"):
        camera_from_arg(str(tmp_path / "missing.json"))
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(CliError) as refused:
        camera_from_arg(str(tmp_path / "bad.json"))
    assert "\n" not in str(refused.value)


def _child(code: str) -> subprocess.Popen:
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "ready"  # its signal handling is in place
    return child


def test_stop_process_ends_a_child_with_sigterm():
    child = _child("import time; print('ready', flush=True); time.sleep(600)")
    stop_process(child)
    assert child.returncode == -signal.SIGTERM


def test_stop_process_kills_a_child_that_ignores_sigterm():
    child = _child("import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready', flush=True); time.sleep(600)")
    stop_process(child, timeout_s=0.5)
    assert child.returncode == -signal.SIGKILL
