"""The renderer's ideal enrolment view: the torso plane fronto-parallel on the optical axis, cropped."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from services.capture.render.renderer import Renderer, cached_renderer
from shared.camera import CameraModel


@dataclass(frozen=True)
class Template:
    """The fronto-parallel enrolment view (thesis 3.7 step 1) of the torso plane at
    ``distance_m`` on the optical axis of the ideal (undistorted) sim camera.

    ``image`` is the crop holding only the plane (no background), ``box`` = (x, y, w, h) that
    crop in ``frame`` (the whole ideal frame, background included). ``camera`` is the
    pinhole camera of the crop (principal point shifted by the crop offset, no distortion):
    a template pixel (u, v) is the plane point ``(u - cx, v - cy) * distance_m / fx`` metres,
    i.e. ``plane_from_pixel @ (u, v, 1)``.
    """

    image: np.ndarray
    frame: np.ndarray
    box: tuple[int, int, int, int]
    distance_m: float
    size_m: tuple[float, float]
    camera: CameraModel
    plane_from_pixel: np.ndarray = field(repr=False)


def fronto_parallel_template(distance_m: float = 1.5, camera: Optional[CameraModel] = None,
                             renderer: Optional[Renderer] = None) -> Template:
    """Render the enrolment view: the plane facing the camera (R = I) at t = (0, 0, d)."""
    if not distance_m > 0:
        raise ValueError(f"template distance must be positive, not {distance_m}")
    renderer = renderer or cached_renderer(camera)
    cam = renderer.camera
    ideal = CameraModel(cam.width, cam.height, cam.K, np.zeros(5))
    frame, info = renderer.render(np.eye(3), np.array([0.0, 0.0, distance_m]), distort=False)
    c = info.corners_px
    # Pixel centres strictly inside the plane's edges (texture edges fall between centres).
    x0, y0 = int(math.ceil(c[:, 0].min())), int(math.ceil(c[:, 1].min()))
    x1, y1 = int(math.floor(c[:, 0].max())), int(math.floor(c[:, 1].max()))
    x0, y0 = max(0, x0), max(0, y0)
    x1, y1 = min(cam.width - 1, x1), min(cam.height - 1, y1)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"the plane at {distance_m} m does not fit the frame")
    image = np.ascontiguousarray(frame[y0:y1 + 1, x0:x1 + 1])
    K = ideal.K.copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    crop_camera = CameraModel(image.shape[1], image.shape[0], K, np.zeros(5))
    plane_from_pixel = np.array([[distance_m / K[0, 0], 0.0, -K[0, 2] * distance_m / K[0, 0]],
                                 [0.0, distance_m / K[1, 1], -K[1, 2] * distance_m / K[1, 1]],
                                 [0.0, 0.0, 1.0]])
    return Template(image, frame, (x0, y0, image.shape[1], image.shape[0]), float(distance_m),
                    renderer.size_m, crop_camera, plane_from_pixel)
