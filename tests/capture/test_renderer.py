"""The renderer (services/capture/render/renderer.py): silhouettes where geometry puts them, the lens, noise, the print on the back."""
import math

import cv2
import numpy as np
import pytest

from services.capture import render
from shared.camera import CameraModel, sim_camera
from shared.geometry import TORSO_SIZE_M, plane_corners_m, plane_homography, project_plane_points, rot_y

CAM = sim_camera()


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
    R, t = rot_y(yaw), np.array([tx, ty, tz])
    frame, info = white_renderer.render(R, t, distort=False, background=False)
    H = plane_homography(CAM.K, R, t)
    corners = np.column_stack([plane_corners_m(), np.ones(4)]) @ H.T
    predicted = corners[:, :2] / corners[:, 2:]
    np.testing.assert_allclose(info.corners_px, predicted, atol=1e-9)
    mask = frame[..., 1] > 192
    missing, extra = silhouette_matches(mask, predicted)
    assert (missing, extra) == (0, 0)


def test_distorted_outline_follows_opencv_projection(white_renderer):
    R, t = rot_y(0.4), np.array([0.45, 0.1, 1.3])  # off-centre, where barrel distortion is strong
    frame, _ = white_renderer.render(R, t, distort=True, background=False)
    w, h = TORSO_SIZE_M
    s = np.linspace(-0.5, 0.5, 60)
    edge = np.concatenate([np.column_stack([s * w, -np.full_like(s, h / 2)]), np.column_stack([np.full_like(s, w / 2), s * h]),
                           np.column_stack([-s * w, np.full_like(s, h / 2)]), np.column_stack([-np.full_like(s, w / 2), -s * h])])
    outline = project_plane_points(CAM, R, t, edge, distorted=True)
    ideal = project_plane_points(CAM, R, t, edge, distorted=False)
    assert np.abs(outline - ideal).max() > 3.0  # the lens really moves the outline here
    missing, extra = silhouette_matches(frame[..., 1] > 192, outline)
    assert (missing, extra) == (0, 0)


def test_undistorting_a_rendered_frame_gives_the_ideal_frame(renderer):
    R, t = rot_y(0.3), np.array([0.1, 0.0, 1.6])
    distorted, _ = renderer.render(R, t, distort=True)
    ideal, _ = renderer.render(R, t, distort=False)
    undone = cv2.undistort(distorted, CAM.K, CAM.dist)
    inner = (slice(40, 440), slice(50, 590))
    diff = np.abs(undone[inner].astype(int) - ideal[inner].astype(int))
    assert np.median(diff) <= 2
    assert np.percentile(diff, 95) < 25  # resampling twice blurs sharp edges a little


def test_noise_has_the_requested_spread_and_changes_between_frames(renderer):
    R, t = rot_y(0.0), np.array([0.0, 0.0, 1.5])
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
    front, _ = renderer.render(rot_y(math.pi), np.array([0.0, 0.0, 1.5]), distort=False, background=False)
    x0, y0 = info.corners_px.min(axis=0).astype(int) + 3
    x1, y1 = info.corners_px.max(axis=0).astype(int) - 3
    assert back[y0:y1, x0:x1].std() > 30 and front[y0:y1, x0:x1].reshape(-1, 3).std(axis=0).max() < 1


def test_the_noise_parts_are_the_rounded_noise_so_the_frame_is_the_rounded_noisy_sum():
    renderer = render.Renderer(CAM, seed=3)
    positive, negative = renderer._noise((48, 64, 3), 2.5)
    levels = positive.astype(int) - negative.astype(int)
    assert np.all((positive == 0) | (negative == 0))  # one part per pixel, so saturation acts as on the sum
    _, bank_positive, bank_negative = renderer._noise_parts
    assert np.array_equal(bank_positive.astype(int) - bank_negative, np.rint(renderer._noise_bank * np.float32(2.5)))
    assert levels.std() == pytest.approx(2.5, rel=0.1)
    frame = np.full((48, 64, 3), 254, np.uint8)
    noisy = cv2.subtract(cv2.add(frame, positive), negative)
    assert np.array_equal(noisy, np.clip(254 + levels, 0, 255))


def test_a_half_transparent_layer_averages_with_the_canvas():
    canvas = np.full((6, 8, 3), 200, np.uint8)
    layer = np.zeros((4, 4, 4), np.uint8)
    layer[..., :3], layer[..., 3] = 50, 128  # premultiplied: colour 100 at alpha 0.5
    render.renderer._composite(canvas, layer, 2, 1, (0.0, 0.0))
    assert canvas[1:5, 2:6].tolist() == [[[150] * 3] * 4] * 4  # 200 * 127/255 + 50, rounded
    assert np.all(canvas[0] == 200) and np.all(canvas[:, :2] == 200) and np.all(canvas[:, 6:] == 200)
