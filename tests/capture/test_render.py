"""Geometry and image-formation checks of the simulated camera (services/capture/render.py)."""
import math

import cv2
import numpy as np
import pytest

from services.capture import render
from shared.camera import CameraModel, sim_camera

CAM = sim_camera()


@pytest.fixture(scope="module")
def renderer():
    return render.Renderer(seed=3)


@pytest.fixture(scope="module")
def white_renderer():
    """A plain white plane over mid grey: its silhouette is easy to measure."""
    return render.Renderer(texture=np.full((100, 80, 3), 255, np.uint8), seed=3)


def yawed_pose(yaw: float, tx: float, ty: float, tz: float):
    return render.rot_y(yaw), np.array([tx, ty, tz])


def silhouette_matches(mask: np.ndarray, outline_px: np.ndarray, tolerance_px: float = 1.0) -> tuple[int, int]:
    """Pixels whose centre is clearly inside (outside) ``outline_px`` yet not lit (lit)."""
    contour = outline_px.reshape(-1, 1, 2).astype(np.float32)
    ys, xs = np.mgrid[0:mask.shape[0]:1, 0:mask.shape[1]:1]
    missing = extra = 0
    x0, y0 = np.floor(outline_px.min(axis=0)).astype(int) - 4
    x1, y1 = np.ceil(outline_px.max(axis=0)).astype(int) + 4
    for y in range(max(0, y0), min(mask.shape[0], y1)):
        for x in range(max(0, x0), min(mask.shape[1], x1)):
            d = cv2.pointPolygonTest(contour, (float(x), float(y)), True)
            if d > tolerance_px and not mask[y, x]:
                missing += 1
            elif d < -tolerance_px and mask[y, x]:
                extra += 1
    lit_far_outside = int(mask.sum()) - int(mask[max(0, y0):y1, max(0, x0):x1].sum())
    return missing, extra + lit_far_outside


@pytest.mark.parametrize("yaw,tx,ty,tz", [(0.0, 0.0, 0.0, 1.5), (0.5, 0.2, -0.05, 2.0), (-0.8, -0.3, 0.1, 1.2)])
def test_ideal_corners_land_where_the_homography_predicts(white_renderer, yaw, tx, ty, tz):
    R, t = yawed_pose(yaw, tx, ty, tz)
    frame, info = white_renderer.render(R, t, distort=False, background=False)
    H = render.plane_homography(CAM.K, R, t)
    corners = np.column_stack([render.plane_corners_m(), np.ones(4)]) @ H.T
    predicted = corners[:, :2] / corners[:, 2:]
    np.testing.assert_allclose(info.corners_px, predicted, atol=1e-9)
    mask = frame[..., 1] > 192
    missing, extra = silhouette_matches(mask, predicted)
    assert (missing, extra) == (0, 0)


def test_distorted_outline_follows_opencv_projection(white_renderer):
    R, t = yawed_pose(0.4, 0.45, 0.1, 1.3)  # off-centre, where barrel distortion is strong
    frame, _ = white_renderer.render(R, t, distort=True, background=False)
    w, h = render.TORSO_SIZE_M
    s = np.linspace(-0.5, 0.5, 60)
    edge = np.concatenate([np.column_stack([s * w, -np.full_like(s, h / 2)]), np.column_stack([np.full_like(s, w / 2), s * h]),
                           np.column_stack([-s * w, np.full_like(s, h / 2)]), np.column_stack([-np.full_like(s, w / 2), -s * h])])
    outline = render.project_plane_points(CAM, R, t, edge, distorted=True)
    ideal = render.project_plane_points(CAM, R, t, edge, distorted=False)
    assert np.abs(outline - ideal).max() > 3.0  # the lens really moves the outline here
    missing, extra = silhouette_matches(frame[..., 1] > 192, outline)
    assert (missing, extra) == (0, 0)


def test_undistorting_a_rendered_frame_gives_the_ideal_frame(renderer):
    R, t = yawed_pose(0.3, 0.1, 0.0, 1.6)
    distorted, _ = renderer.render(R, t, distort=True)
    ideal, _ = renderer.render(R, t, distort=False)
    undone = cv2.undistort(distorted, CAM.K, CAM.dist)
    inner = (slice(40, 440), slice(50, 590))
    diff = np.abs(undone[inner].astype(int) - ideal[inner].astype(int))
    assert np.median(diff) <= 2
    assert np.percentile(diff, 95) < 25  # resampling twice blurs sharp edges a little


@pytest.mark.parametrize("distance", [1.0, 1.5, 2.0, 3.0])
def test_fronto_parallel_template_has_the_pinhole_size(distance):
    template = render.fronto_parallel_template(distance)
    w, h = render.TORSO_SIZE_M
    assert abs(template.image.shape[1] - CAM.fx * w / distance) <= 1.0
    assert abs(template.image.shape[0] - CAM.fy * h / distance) <= 1.0
    assert template.camera.width == template.image.shape[1]
    # Its pixel-to-plane map puts the crop's outer pixel edges on (within a pixel of) the plane's edges.
    corner = template.plane_from_pixel @ np.array([-0.5, -0.5, 1.0])
    pixel_m = distance / CAM.fx
    assert abs(corner[0] + w / 2) <= pixel_m and abs(corner[1] + h / 2) <= pixel_m
    x, y, bw, bh = template.box
    np.testing.assert_array_equal(template.frame[y:y + bh, x:x + bw], template.image)
    assert template.image.std() > 30  # a photograph, not a flat colour


def test_texture_is_a_real_photo_with_the_torso_aspect():
    texture = render.load_texture()
    assert texture.dtype == np.uint8 and texture.ndim == 3
    assert abs(texture.shape[1] / texture.shape[0] - 0.8) < 0.01
    gray = cv2.cvtColor(texture, cv2.COLOR_BGR2GRAY)
    assert cv2.Laplacian(gray, cv2.CV_64F).var() > 50  # fine detail, not a gradient
    assert len(cv2.ORB_create(500).detect(gray)) > 300


def test_camera_pose_frames():
    T = render.camera_pose(2.0, 1.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(T[:3, 3], [2.0, 1.0, 1.2])
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # lens along world x
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # image x = robot's right
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # image y = down
    T = render.camera_pose(0.0, 0.0, 0.3, 0.4, 0.0)  # pan left adds to the heading
    np.testing.assert_allclose(T[:3, 2], [math.cos(0.7), math.sin(0.7), 0], atol=1e-12)
    T = render.camera_pose(0.0, 0.0, 0.0, 0.0, 0.2)  # tilt up raises the lens
    assert T[2, 2] == pytest.approx(math.sin(0.2))
    mount = render.CameraMount(height_m=1.0, pan_forward_m=0.1, optical_forward_m=0.05)
    T = render.camera_pose(0.0, 0.0, math.pi / 2, 0.0, 0.0, mount)
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.15, 1.0], atol=1e-12)


def test_person_ahead_is_seen_fronto_parallel_on_the_axis():
    """A person 1.5 m straight ahead, walking away: the plane faces the camera (R = I) with its
    centre 0.1 m above the lens (torso at 1.3 m, camera at 1.2 m)."""
    R, t = render.plane_in_camera(render.camera_pose(0, 0, 0.6, 0, 0),
                                  render.torso_pose(1.5 * math.cos(0.6), 1.5 * math.sin(0.6), 0.6))
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t, [0.0, -0.1, 1.5], atol=1e-12)
    # The person turning left (heading + 0.3) turns the plane's normal to the camera's left (-x).
    R, _ = render.plane_in_camera(render.camera_pose(0, 0, 0, 0, 0), render.torso_pose(1.5, 0, 0.3))
    assert R[0, 2] < 0 and math.atan2(R[0, 2], R[2, 2]) == pytest.approx(-0.3)


def test_background_is_textured_and_anchored_to_the_world(renderer):
    bg = renderer.background
    a = bg.view(render.camera_pose(0, 0, 0.0, 0, 0), CAM.K, (CAM.width, CAM.height))
    b = bg.view(render.camera_pose(0, 0, 0.1, 0, 0), CAM.K, (CAM.width, CAM.height))
    assert a.std() > 20
    # Yawing left by 0.1 rad moves the wall right by fx * 0.1 pixels.
    shift = int(round(CAM.fx * 0.1))
    wall = slice(0, 200)
    np.testing.assert_array_equal(b[wall, shift:], a[wall, :-shift])
    # Driving forward by one floor texel period changes nothing (seamless tiling), half a tile does.
    period = bg.period_m
    c = bg.view(render.camera_pose(period, 0, 0.0, 0, 0), CAM.K, (CAM.width, CAM.height))
    d = bg.view(render.camera_pose(bg.period_m / 8, 0, 0.0, 0, 0), CAM.K, (CAM.width, CAM.height))
    floor = slice(300, 480)
    assert np.abs(c[floor].astype(int) - a[floor].astype(int)).max() <= 1
    assert np.abs(d[floor].astype(int) - a[floor].astype(int)).mean() > 5


def sharpness(frame: np.ndarray, corners: np.ndarray) -> float:
    x0, y0 = corners.min(axis=0).astype(int) + 10
    x1, y1 = corners.max(axis=0).astype(int) - 10
    gray = cv2.cvtColor(frame[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)
    return float(cv2.Laplacian(gray, cv2.CV_64F).var())


def test_blur_grows_with_the_relative_angular_rate(renderer):
    """The person crossing the view at rising speed (camera still): the smear vector is
    fx * angular rate * exposure, and the rendered target gets steadily less sharp."""
    dt = 0.05
    camera = render.camera_pose(0, 0, 0, 0, math.atan2(0.1, 2.0))
    lengths, sharp = [], []
    for rate in [0.0, 0.5, 1.0, 2.0, 4.0]:  # rad/s of bearing change at 2 m
        poses = [render.plane_in_camera(camera, render.torso_pose(2.0 * math.cos(rate * s), 2.0 * math.sin(rate * s), rate * s))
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
    R, t = yawed_pose(0.0, 0.0, 0.0, 1.5)
    target, background = render.blur_vectors(CAM, R, t, R, t, 1.0, 0.0, 0.05)
    assert target == (0.0, 0.0) and background[0] == pytest.approx(CAM.fx * render.DEFAULT_EXPOSURE_S)
    still, info = renderer.render(R, t, distort=False)
    turning, _ = renderer.render(R, t, distort=False, background_blur_px=background)
    assert sharpness(turning, info.corners_px) == pytest.approx(sharpness(still, info.corners_px))
    wall = (slice(0, 100), slice(0, 640))
    assert cv2.Laplacian(turning[wall], cv2.CV_64F).var() < 0.7 * cv2.Laplacian(still[wall], cv2.CV_64F).var()


def test_noise_has_the_requested_spread_and_changes_between_frames(renderer):
    R, t = yawed_pose(0.0, 0.0, 0.0, 1.5)
    clean, _ = renderer.render(R, t)
    a, _ = renderer.render(R, t, noise_std=4.0)
    b, _ = renderer.render(R, t, noise_std=4.0)
    mid = (slice(100, 380), slice(100, 540))
    residual = a[mid].astype(float) - clean[mid]
    unclipped = (clean[mid] > 20) & (clean[mid] < 235)
    assert residual[unclipped].std() == pytest.approx(4.0, rel=0.1)
    assert np.any(a != b)


def test_plane_behind_the_camera_draws_nothing(renderer):
    frame, info = renderer.render(np.eye(3), np.array([0.0, 0.0, -1.0]), distort=False, background=False)
    assert not info.visible and np.all(frame == 128)


def test_other_resolutions_scale_the_intrinsics():
    camera = CameraModel(320, 240, sim_camera(320, 240).K)
    frame = render.render_view(np.eye(3), np.array([0.0, 0.0, 1.5]), camera)
    assert frame.shape == (240, 320, 3)


def test_the_print_is_on_the_back_only(renderer):
    """A person facing the camera shows a plain shirt front (nothing for a matcher to find)."""
    back, info = renderer.render(np.eye(3), np.array([0.0, 0.0, 1.5]), distort=False, background=False)
    front, _ = renderer.render(render.rot_y(math.pi), np.array([0.0, 0.0, 1.5]), distort=False, background=False)
    x0, y0 = info.corners_px.min(axis=0).astype(int) + 3
    x1, y1 = info.corners_px.max(axis=0).astype(int) - 3
    assert back[y0:y1, x0:x1].std() > 30 and front[y0:y1, x0:x1].reshape(-1, 3).std(axis=0).max() < 1
