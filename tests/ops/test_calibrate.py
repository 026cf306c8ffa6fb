"""Chessboard calibration on synthetic views rendered with a known camera matrix."""
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from follow.commands import calibrate as cal
from shared.camera import CameraModel

REPO = Path(__file__).resolve().parents[2]
K_TRUE = np.array([[610.0, 0.0, 322.0], [0.0, 606.0, 236.0], [0.0, 0.0, 1.0]])
SIZE = (640, 480)
BOARD = (9, 6)
SQUARE_M = 0.03
PX_PER_SQUARE = 60  # texture resolution (finer than any view: warping only shrinks it)


def board_texture() -> tuple[np.ndarray, np.ndarray]:
    """A 10x7-square board with a one-square white margin, and the texture-pixel -> board-metre map."""
    cols, rows = BOARD[0] + 1, BOARD[1] + 1
    squares = (np.add.outer(np.arange(rows), np.arange(cols)) % 2 == 0).astype(np.uint8) * 255
    squares = 255 - squares  # black top-left square
    tex = np.kron(squares, np.ones((PX_PER_SQUARE, PX_PER_SQUARE), np.uint8))
    tex = cv2.copyMakeBorder(tex, PX_PER_SQUARE, PX_PER_SQUARE, PX_PER_SQUARE, PX_PER_SQUARE, cv2.BORDER_CONSTANT, value=255)
    s = SQUARE_M / PX_PER_SQUARE
    # The first inner corner (board origin of cal.board_points) is 2 squares in from the texture corner.
    origin = 2 * PX_PER_SQUARE - 0.5  # texture pixel centres: corner at a pixel edge
    metres_from_tex = np.array([[s, 0, -origin * s], [0, s, -origin * s], [0, 0, 1.0]])
    return tex, metres_from_tex


def render_view(rvec, tvec) -> np.ndarray:
    tex, metres_from_tex = board_texture()
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    H = K_TRUE @ np.c_[R[:, 0], R[:, 1], np.asarray(tvec, dtype=np.float64)] @ metres_from_tex
    image = cv2.warpPerspective(tex, H, SIZE, flags=cv2.INTER_AREA, borderValue=128)
    return cv2.GaussianBlur(image, (0, 0), 0.7)


POSES = [  # (rvec, tvec): tilted views at 0.6..1.0 m so the board fills a good part of the frame
    ((0.0, 0.0, 0.0), (-0.12, -0.08, 0.6)),
    ((0.35, 0.0, 0.0), (-0.12, -0.07, 0.65)),
    ((-0.35, 0.1, 0.05), (-0.12, -0.09, 0.65)),
    ((0.0, 0.4, 0.0), (-0.1, -0.08, 0.7)),
    ((0.0, -0.4, -0.05), (-0.14, -0.08, 0.65)),
    ((0.25, 0.3, 0.2), (-0.1, -0.1, 0.75)),
    ((-0.3, -0.3, -0.15), (-0.15, -0.05, 0.7)),
    ((0.2, -0.25, 0.3), (-0.05, -0.12, 0.8)),
    ((-0.2, 0.35, -0.3), (-0.2, -0.02, 0.8)),
    ((0.1, 0.1, 1.2), (0.05, -0.15, 0.7)),
    # near the frame's corners and edges, where the lens distortion shows
    ((0.2, 0.2, 0.0), (-0.33, -0.24, 0.72)),
    ((-0.2, 0.2, 0.0), (0.04, -0.22, 0.72)),
    ((0.2, -0.2, 0.0), (-0.33, 0.08, 0.72)),
    ((-0.2, -0.2, 0.0), (0.10, 0.08, 0.72)),
    ((0.0, 0.3, 0.1), (-0.36, -0.08, 0.75)),
    ((0.0, -0.3, -0.1), (0.13, -0.08, 0.75)),
]


@pytest.fixture(scope="module")
def chessboard_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("chessboard")
    for i, (r, t) in enumerate(POSES):
        cv2.imwrite(str(folder / f"view{i:02d}.png"), render_view(r, t))
    cv2.imwrite(str(folder / "blank.png"), np.full((SIZE[1], SIZE[0]), 128, np.uint8))  # no board: rejected
    return folder


def test_rendered_corners_are_where_the_model_puts_them():
    r, t = POSES[5]
    corners = cal.find_corners(render_view(r, t), BOARD)
    assert corners is not None
    projected, _ = cv2.projectPoints(cal.board_points(BOARD, SQUARE_M), np.array(r), np.array(t), K_TRUE, None)
    assert np.abs(corners.reshape(-1, 2) - projected.reshape(-1, 2)).max() < 0.3


def test_calibrate_recovers_known_intrinsics_within_one_percent(chessboard_dir, tmp_path):
    out = tmp_path / "camera.json"
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    proc = subprocess.run([sys.executable, "-m", "follow", "calibrate", "--images", str(chessboard_dir), "--board", "9x6",
                           "--square", str(SQUARE_M), "--out", str(out), "--json"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["views_used"] == len(POSES)
    assert result["views_rejected"] == ["blank.png"]
    for name, true in (("fx", K_TRUE[0, 0]), ("fy", K_TRUE[1, 1]), ("cx", K_TRUE[0, 2]), ("cy", K_TRUE[1, 2])):
        assert abs(result[name] - true) / true < 0.01, (name, result[name], true)
    assert result["rms_px"] < 0.5
    camera = CameraModel.load(out)  # the file the capture and perception services read
    assert (camera.width, camera.height) == SIZE
    assert np.allclose(camera.K, np.array(result["K"]))
    assert np.abs(camera.dist).max() < 0.05  # rendered without distortion


def test_calibrate_refuses_bad_input(tmp_path, follow_cli):
    blank = tmp_path / "imgs"
    blank.mkdir()
    cv2.imwrite(str(blank / "a.png"), np.full((48, 64), 128, np.uint8))
    for args, needle in ((["--images", str(blank)], "at least"), (["--images", str(tmp_path / "nope")], "not found"),
                         (["--images", str(blank), "--board", "9by6"], "--board")):
        proc = follow_cli("calibrate", *args, "--out", str(tmp_path / "c.json"))
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr, proc.stderr


async def test_calibrate_and_enrol_from_the_frames_on_a_live_bus(tmp_path, hub_endpoint):
    """--from-bus: the robot running, the capture service's frames are the camera."""
    import asyncio

    from shared.bus import Bus, BusConfig
    from shared.messages import Frame, header

    views = [render_view(r, t) for r, t in POSES]
    bus = Bus.open(BusConfig(robot="calbus", connect=[], listen=[hub_endpoint]))
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    common = ["--connect", hub_endpoint, "--robot", "calbus", "--json"]
    # every pose once whatever frame the calibration's subscription starts at (with 12 of the 16
    # it took the 12 that followed its start, a set that changed with the machine's load: fy came
    # out 1.04 % off once)
    calib = subprocess.Popen([sys.executable, "-m", "follow", "calibrate", "--from-bus", "--views", str(len(POSES)), "--every", "0",
                              "--square", str(SQUARE_M), "--timeout", "60", "--out", str(tmp_path / "cam.json"), *common],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    enrol = subprocess.Popen([sys.executable, "-m", "follow", "enrol", "--from-bus", "--width-m", "0.5",
                              "--out", str(tmp_path / "t.png"), *common],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        pub = bus.publisher(bus.keys.frame)
        i = 0
        while (calib.poll() is None or enrol.poll() is None) and i < 3000:
            pub.put(Frame.from_image(views[i % len(views)], header(0)))  # a 10 Hz camera, the board moving
            i += 1
            await asyncio.sleep(0.1)
    finally:
        bus.close()
    out, err = calib.communicate(timeout=30)
    assert calib.returncode == 0, err.decode()[-2000:]
    result = json.loads(out.decode().strip().splitlines()[-1])
    assert result["views_used"] == len(POSES)
    for name, true in (("fx", K_TRUE[0, 0]), ("fy", K_TRUE[1, 1]), ("cx", K_TRUE[0, 2]), ("cy", K_TRUE[1, 2])):
        assert abs(result[name] - true) / true < 0.01, (name, result[name], true)
    out, err = enrol.communicate(timeout=30)
    assert enrol.returncode == 0, err.decode()[-2000:]
    sidecar = json.loads((tmp_path / "t.json").read_text())
    assert sidecar["source"] == "bus" and sidecar["size_px"] == list(SIZE) and sidecar["features"] >= 30


def test_a_live_view_of_a_board_that_has_not_moved_is_skipped():
    """The same frame twice (a still board, or a frame seen again) would weigh one pose twice:
    only views whose corners moved by 1 % of the diagonal from every accepted one count."""
    from follow.commands.calibrate import LiveViews

    views = LiveViews(BOARD, 3, 0.0)
    first, second = render_view(*POSES[0]), render_view(*POSES[1])
    assert not views.offer(first, 0.0) and views.still == 0
    assert not views.offer(first, 0.1) and views.still == 1 and len(views.corners) == 1
    assert not views.offer(second, 0.2) and len(views.corners) == 2
    assert views.offer(render_view(*POSES[2]), 0.3) and views.still == 1
