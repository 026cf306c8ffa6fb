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


def test_a_target_out_of_the_view_is_smeared_as_the_view_edge_moves():
    """The centre's own image motion grows as sec^2 of its angle off the axis: a search's pan
    swinging past a person 85 deg off it gave thousands of pixels, a smear of the diagonal's
    800 warps over a layer padded to the whole canvas, and the sim camera stalled 1-3 s
    (session 17). Out of the view the smear is the motion of the image point nearest the
    centre under the same turn of the line of sight: continuous at the edge, bounded by the
    edge's rotation smear, fx w T (1 + (u / fx)^2)."""
    dt, rate = 0.02, math.radians(100)  # the PTU's search slew
    edge = CAM.fx * rate * render.DEFAULT_EXPOSURE_S * (1.0 + (CAM.cx / CAM.fx) ** 2)
    lengths = {}
    for off in (0.0, 25.0, 40.0, 60.0, 75.0, 85.0, 86.5):
        a = math.radians(off)
        person = torso_pose(2.0 * math.cos(a), 2.0 * math.sin(a), a)
        (R0, t0), (R1, t1) = (plane_in_camera(camera_pose(0, 0, 0, -rate * s, 0), person) for s in (0.0, dt))
        target, _ = render.blur_vectors(CAM, R0, t0, R1, t1, -rate, 0.0, dt)
        lengths[off] = math.hypot(*target)
    assert lengths[0.0] == pytest.approx(CAM.fx * rate * render.DEFAULT_EXPOSURE_S, rel=0.02)  # in view: as before
    assert lengths[25.0] > lengths[0.0]
    assert all(lengths[off] <= 1.1 * edge for off in lengths)  # (was 4017 px at 85 deg)
    assert lengths[40.0] == pytest.approx(lengths[85.0], rel=0.1)  # out of view: the edge's motion
