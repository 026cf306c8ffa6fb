"""The sim lens (services/capture/render/lens.py): motion-blur vectors and the smear they cause."""
import math

import cv2
import numpy as np
import pytest

from services.capture import render
from shared.camera import sim_camera
from shared.geometry import camera_pose, plane_in_camera, rot_y, torso_pose

CAM = sim_camera()


def sharpness(frame: np.ndarray, corners: np.ndarray) -> float:
    x0, y0 = corners.min(axis=0).astype(int) + 10
    x1, y1 = corners.max(axis=0).astype(int) - 10
    gray = cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)
    return float(cv2.Laplacian(gray, cv2.CV_64F).var())


def test_blur_grows_with_the_relative_angular_rate(renderer):
    """The person crossing the view at rising speed (camera still): the smear vector is
    fx * angular rate * exposure, and the rendered target gets steadily less sharp."""
    dt = 0.05
    camera = camera_pose(0, 0, 0, 0, math.atan2(0.1, 2.0))
    lengths, sharp = [], []
    for rate in [0.0, 0.5, 1.0, 2.0, 4.0]:  # rad/s of bearing change at 2 m
        poses = [plane_in_camera(camera, torso_pose(2.0 * math.cos(rate * s), 2.0 * math.sin(rate * s), rate * s))
                 for s in (0.0, dt)]
        (R0, t0), (R1, t1) = poses
        target, background = render.blur_vectors(CAM, R0, t0, R1, t1, 0.0, 0.0, dt)
        assert background == (0.0, 0.0)
        lengths.append(math.hypot(*target))
        frame, info = renderer.render(R1, t1, camera, target_blur_px=target, distort=False)
        sharp.append(sharpness(frame, info.corners_px))
    expected = [CAM.fx * r * render.DEFAULT_EXPOSURE_S for r in [0.0, 0.5, 1.0, 2.0, 4.0]]
    np.testing.assert_allclose(lengths, expected, rtol=0.05, atol=0.01)
    assert all(a > b for a, b in zip(sharp, sharp[1:])), sharp
    assert sharp[-1] < 0.3 * sharp[0]


def test_camera_rotation_smears_the_background_not_a_tracked_target(renderer):
    R, t = rot_y(0.0), np.array([0.0, 0.0, 1.5])
    target, background = render.blur_vectors(CAM, R, t, R, t, 1.0, 0.0, 0.05)
    assert target == (0.0, 0.0) and background[0] == pytest.approx(CAM.fx * render.DEFAULT_EXPOSURE_S)
    still, info = renderer.render(R, t, distort=False)
    turning, _ = renderer.render(R, t, distort=False, background_blur_px=background)
    assert sharpness(turning, info.corners_px) == pytest.approx(sharpness(still, info.corners_px))
    wall = (slice(0, 100), slice(0, 640))
    assert cv2.Laplacian(turning[wall], cv2.CV_64F).var() < 0.7 * cv2.Laplacian(still[wall], cv2.CV_64F).var()


def test_a_target_behind_the_camera_has_no_smear():
    """Recorded in a realistic run: the PTU swinging with the person about 100 deg off the
    optical axis (depth just under zero) gave a target smear of millions of pixels, one
    warp per pixel, and the capture hung in the renderer for good. Behind or at the camera's
    plane the target is not in the image and moves nowhere in it."""
    R = rot_y(0.0)
    for t0, t1 in [((2.0, 0.0, -0.01), (2.0, 0.0, 0.01)), ((2.0, 0.0, -0.5), (1.9, 0.0, -0.5))]:
        target, background = render.blur_vectors(CAM, R, np.array(t0), R, np.array(t1), 1.75, 0.0, 0.02)
        assert target == (0.0, 0.0)
        assert background[0] == pytest.approx(CAM.fx * 1.75 * render.DEFAULT_EXPOSURE_S)


def test_a_smear_longer_than_the_image_is_cut_to_its_diagonal():
    """The work is one warp per pixel of path, so an unbounded path is unbounded work; past the
    diagonal every further copy lies outside the image, so the cut changes nothing in sight."""
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (40, 30, 4), dtype=np.uint8)
    diagonal = math.hypot(40, 30)
    cut = render.smear(image, 3.0e7, 4.0e7)
    assert np.array_equal(cut, render.smear(image, diagonal * 0.6, diagonal * 0.8))
    assert not np.array_equal(cut, render.smear(image, 0.3 * diagonal, 0.4 * diagonal))
