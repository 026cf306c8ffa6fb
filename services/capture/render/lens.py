"""The sim camera's optics: lens distortion (a precomputed remap) and motion blur over the exposure.

Motion blur is a straight smear over the exposure: the target is smeared by its own image
displacement during the exposure (relative angular rate of the target times focal
length times exposure), the background by the camera's rotation.
"""
from __future__ import annotations

import math
from typing import Optional

import cv2
import numpy as np

from shared.camera import CameraModel
from shared.geometry import project_plane_points

#: Default exposure time of the simulated camera (indoor, no strobe).
DEFAULT_EXPOSURE_S = 0.02
#: Nearer than this to the camera's plane (or behind it) the target has no image motion.
MIN_DEPTH_M = 0.05


class Lens:
    """Precomputed distortion: the ideal pinhole image is rendered on a canvas large enough
    to cover every distorted pixel's source, then ``cv2.remap`` produces the distorted frame.

    For each output pixel p_d the map holds p_u = undistortPoints(p_d) (OpenCV's inverse of
    its own distortion model), shifted into the canvas.
    """

    def __init__(self, camera: CameraModel):
        self.camera = camera
        w, h = camera.width, camera.height
        self.identity = not np.any(camera.dist)
        if self.identity:
            self.canvas_K = camera.K.copy()
            self.canvas_size = (w, h)
            self.maps = None
            return
        grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)), axis=-1)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)
        ideal = cv2.undistortPoints(grid.reshape(-1, 1, 2), camera.K, camera.dist, None, None, camera.K,
                                    criteria).reshape(h, w, 2)
        margin_x = int(math.ceil(max(0.0, -ideal[..., 0].min(), ideal[..., 0].max() - (w - 1)))) + 2
        margin_y = int(math.ceil(max(0.0, -ideal[..., 1].min(), ideal[..., 1].max() - (h - 1)))) + 2
        self.canvas_K = camera.K.copy()
        self.canvas_K[0, 2] += margin_x
        self.canvas_K[1, 2] += margin_y
        self.canvas_size = (w + 2 * margin_x, h + 2 * margin_y)
        map_x = (ideal[..., 0] + margin_x).astype(np.float32)
        map_y = (ideal[..., 1] + margin_y).astype(np.float32)
        self.maps = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)

    def apply(self, canvas: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
        if self.identity:
            return canvas
        return cv2.remap(canvas, self.maps[0], self.maps[1], cv2.INTER_LINEAR, dst=out, borderMode=cv2.BORDER_REPLICATE)


def smear(image: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Straight-line motion blur of displacement (dx, dy) pixels: the mean of sub-pixel shifted
    copies (``cv2.warpAffine``) at evenly spaced points of the path, one per pixel of length.
    Equal to convolving with an anti-aliased line kernel, and several times faster than
    ``filter2D`` with such a kernel. Returns ``image`` itself when the smear is under half a pixel.

    A path longer than the image's diagonal is cut to the diagonal: every copy beyond it lies
    wholly outside the image, and the work (one warp per pixel of path) must stay bounded
    whatever the motion says."""
    length = math.hypot(dx, dy)
    if length < 0.5:
        return image
    diagonal = math.hypot(image.shape[0], image.shape[1])
    if length > diagonal:
        dx, dy, length = dx * diagonal / length, dy * diagonal / length, diagonal
    samples = int(math.ceil(length)) + 1
    acc = np.zeros(image.shape, np.float32)
    shape = (image.shape[1], image.shape[0])
    for s in np.linspace(-0.5, 0.5, samples):
        M = np.array([[1.0, 0.0, s * dx], [0.0, 1.0, s * dy]])
        cv2.accumulate(cv2.warpAffine(image, M, shape, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT), acc)
    return acc * (1.0 / samples)


def smear_reach(dx: float, dy: float) -> int:
    """How many pixels a smear of (dx, dy) spreads an edge outwards."""
    return int(math.ceil(max(abs(dx), abs(dy)) / 2.0)) + 1


def blur_vectors(camera: CameraModel, R0: np.ndarray, t0: np.ndarray, R1: np.ndarray, t1: np.ndarray,
                 yaw_rate_rad_s: float, pitch_rate_rad_s: float, dt: float,
                 exposure_s: float = DEFAULT_EXPOSURE_S) -> tuple[tuple[float, float], tuple[float, float]]:
    """Smear vectors (pixels over the exposure) from motion.

    Target: its centre's ideal-image displacement between the plane poses ``(R0, t0)`` and
    ``(R1, t1)`` taken ``dt`` apart, scaled to the exposure; this is fx times the target's
    angular rate relative to the camera times the exposure, so it grows with that rate.
    Background (distant): the image motion under the camera's yaw and pitch rates,
    (fx wz, fy wy) times the exposure (yawing left moves the scene right, pitching up
    moves it down).
    """
    if dt <= 0:
        return (0.0, 0.0), (0.0, 0.0)
    background = (camera.fx * yaw_rate_rad_s * exposure_s, camera.fy * pitch_rate_rad_s * exposure_s)
    if min(float(t0[2]), float(t1[2])) < MIN_DEPTH_M:
        # The centre at or behind the camera's plane in either pose: its projection is
        # meaningless (it diverges as the depth nears 0), and the target is not in the image.
        return (0.0, 0.0), background
    centre = np.zeros((1, 2))
    p0 = project_plane_points(camera, R0, t0, centre, distorted=False)[0]
    p1 = project_plane_points(camera, R1, t1, centre, distorted=False)[0]
    scale = exposure_s / dt
    inside = np.clip(p1, 0.0, (camera.width - 1.0, camera.height - 1.0))
    if np.any(inside != p1):
        # The centre out of the image: its own image motion (f sec^2 of its angle off the axis
        # times the rate) is not what the part in view does, and near 90 deg off the axis it runs
        # to thousands of pixels (a search's pan swinging past a person beside the robot): the
        # smear, one warp per pixel over a layer padded by it to the whole canvas, stalled the sim
        # camera for 1-3 s (session 17). The target's pixels in view move as the point of the image
        # nearest its centre does under the same turn of the line of sight (t0 -> t1).
        p0 = inside - _turned_pixel_motion(camera.K, t0, t1, inside)
        p1 = inside
    target = ((p1[0] - p0[0]) * scale, (p1[1] - p0[1]) * scale)
    return target, background


def _turned_pixel_motion(K: np.ndarray, t0: np.ndarray, t1: np.ndarray, pixel: np.ndarray) -> np.ndarray:
    """The image displacement (pixels, from then to now) of ``pixel`` under the rotation that
    turns the direction ``t0`` into ``t1`` (camera frame): the pixel's ray turned back by it,
    projected, subtracted from the pixel."""
    a, b = t0 / np.linalg.norm(t0), t1 / np.linalg.norm(t1)
    axis = np.cross(a, b)
    angle = math.atan2(float(np.linalg.norm(axis)), float(a @ b))
    if angle < 1e-12:
        return np.zeros(2)
    R, _ = cv2.Rodrigues(axis / np.linalg.norm(axis) * angle)
    ray = np.linalg.solve(K, np.array([pixel[0], pixel[1], 1.0]))
    before = R.T @ ray
    if before[2] <= 1e-6:
        return np.zeros(2)
    projected = K @ (before / before[2])
    return pixel - projected[:2]
