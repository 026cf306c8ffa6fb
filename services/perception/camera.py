"""Undistortion with precomputed maps (thesis 3.7 step 2, "dewarp"), whole or box by box.

``cv2.initUndistortRectifyMap`` once per frame size, ``cv2.remap`` per frame; the
undistorted image keeps the camera matrix K (newCameraMatrix = K), so the pose code
uses the calibrated K unchanged. A frame of another size than the calibration gets
the model scaled to it when the aspect ratio is the same, else CameraFileError
(CameraModel.for_size): a stretched lens model gives wrong poses without a word.

A tracked target covers a fifth of the frame, and the pipeline reads nothing else of it:
:meth:`Undistorter.frame` undistorts on demand (:class:`UndistortedFrame`), each box the
pipeline is about to read before it reads it. Each output pixel of ``cv2.remap`` is computed
from its own map entry alone, so a box remapped through the maps' sub-arrays holds exactly
the pixels the whole frame's remap gives there (tests/perception/test_perception_camera.py).
"""
from __future__ import annotations

import cv2
import numpy as np

from shared.camera import CameraModel

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive)


class UndistortedFrame:
    """One frame's undistorted ``image`` (full size), whose pixels are made by :meth:`ensure`
    as they are needed; outside the boxes ensured so far it holds zeros. ``complete`` when the
    lens needs no undistortion (then ``image`` is the frame itself)."""

    def __init__(self, raw: np.ndarray, map1: np.ndarray | None, map2: np.ndarray | None):
        self.raw, self._map1, self._map2 = raw, map1, map2
        height, width = raw.shape[:2]
        self.complete = map1 is None
        self.image = raw if self.complete else np.zeros_like(raw)
        self._done: Box | None = (0, 0, width, height) if self.complete else None
        self.remapped_px = 0  # pixels remapped so far (what the boxes cost)

    def ensure(self, box: Box) -> np.ndarray:
        """Undistort ``box`` (clipped to the frame) if not done yet; returns :attr:`image`.
        What is done stays one box (the bounding box of all asked for), made strip by strip:
        no pixel is remapped twice."""
        height, width = self.image.shape[:2]
        x0, y0, x1, y1 = max(0, int(box[0])), max(0, int(box[1])), min(width, int(box[2])), min(height, int(box[3]))
        if x1 <= x0 or y1 <= y0:
            return self.image
        done = self._done
        if done is None:
            self._remap((x0, y0, x1, y1))
            self._done = (x0, y0, x1, y1)
            return self.image
        dx0, dy0, dx1, dy1 = done
        if dx0 <= x0 and dy0 <= y0 and x1 <= dx1 and y1 <= dy1:
            return self.image
        ux0, uy0, ux1, uy1 = min(x0, dx0), min(y0, dy0), max(x1, dx1), max(y1, dy1)
        for strip in ((ux0, uy0, ux1, dy0), (ux0, dy1, ux1, uy1), (ux0, dy0, dx0, dy1), (dx1, dy0, ux1, dy1)):
            if strip[2] > strip[0] and strip[3] > strip[1]:
                self._remap(strip)
        self._done = (ux0, uy0, ux1, uy1)
        return self.image

    def ensure_points(self, points: np.ndarray, margin: int) -> np.ndarray:
        """Undistort the points' bounding box grown by ``margin`` px (clamped into the frame, so
        that points beyond an edge ask for that edge's pixels: what a replicated border reads)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(points) == 0 or not np.all(np.isfinite(points)):
            return self.ensure_all()
        height, width = self.image.shape[:2]
        (x0, y0), (x1, y1) = np.floor(points.min(axis=0)) - margin, np.ceil(points.max(axis=0)) + 1 + margin
        return self.ensure((int(np.clip(x0, 0, width - 1)), int(np.clip(y0, 0, height - 1)),
                            int(np.clip(x1, 1, width)), int(np.clip(y1, 1, height))))

    def ensure_warp(self, M: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """Undistort what ``cv2.warpPerspective(image, M, size, WARP_INVERSE_MAP)`` reads: the image
        of the output's corners under M (a convex quadrilateral, when no corner is on or beyond
        the horizon; else everything), grown by 2 px for the interpolation."""
        w, h = size
        corners = np.array([[0.0, 0.0, 1.0], [w - 1.0, 0.0, 1.0], [w - 1.0, h - 1.0, 1.0], [0.0, h - 1.0, 1.0]]) @ np.asarray(M, float).T
        if not np.all(np.isfinite(corners)) or np.any(corners[:, 2] <= 1e-9):
            return self.ensure_all()
        return self.ensure_points(corners[:, :2] / corners[:, 2:3], 2)

    def ensure_all(self) -> np.ndarray:
        height, width = self.image.shape[:2]
        return self.ensure((0, 0, width, height))

    def _remap(self, box: Box) -> None:
        x0, y0, x1, y1 = box
        height, width = self.image.shape[:2]
        if (x0, y0, x1, y1) == (0, 0, width, height):  # the whole frame: straight into the image
            cv2.remap(self.raw, self._map1, self._map2, cv2.INTER_LINEAR, dst=self.image)
        else:
            self.image[y0:y1, x0:x1] = cv2.remap(self.raw, self._map1[y0:y1, x0:x1], self._map2[y0:y1, x0:x1], cv2.INTER_LINEAR)
        self.remapped_px += (x1 - x0) * (y1 - y0)


class Undistorter:
    def __init__(self, camera: CameraModel):
        self.base = camera
        self._maps: dict[tuple[int, int], tuple[CameraModel, np.ndarray | None, np.ndarray | None]] = {}

    def camera_for(self, width: int, height: int) -> CameraModel:
        return self._entry(width, height)[0]

    def _entry(self, width: int, height: int):
        key = (width, height)
        if key not in self._maps:
            cam = self.base.for_size(width, height)
            if np.any(cam.dist != 0):
                map1, map2 = cv2.initUndistortRectifyMap(cam.K, cam.dist, None, cam.K, (width, height), cv2.CV_16SC2)
            else:
                map1 = map2 = None
            self._maps[key] = (cam, map1, map2)
        return self._maps[key]

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, CameraModel]:
        """(undistorted image, the pinhole camera of that image)."""
        frame, cam = self.frame(image)
        return frame.ensure_all(), cam

    def frame(self, image: np.ndarray) -> tuple[UndistortedFrame, CameraModel]:
        """(the frame to undistort box by box, the pinhole camera of its undistorted image)."""
        cam, map1, map2 = self._entry(image.shape[1], image.shape[0])
        return UndistortedFrame(image, map1, map2), cam
