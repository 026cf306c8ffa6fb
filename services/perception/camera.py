"""Undistortion with precomputed maps (thesis 3.7 step 2, "dewarp").

``cv2.initUndistortRectifyMap`` once per frame size, ``cv2.remap`` per frame; the
undistorted image keeps the camera matrix K (newCameraMatrix = K), so the pose code
uses the calibrated K unchanged. A frame of another size than the calibration gets
the model scaled to it when the aspect ratio is the same, else CameraFileError
(CameraModel.for_size): a stretched lens model gives wrong poses without a word.
"""
from __future__ import annotations

import cv2
import numpy as np

from shared.camera import CameraModel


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
        cam, map1, map2 = self._entry(image.shape[1], image.shape[0])
        if map1 is None:
            return image, cam
        return cv2.remap(image, map1, map2, cv2.INTER_LINEAR), cam
