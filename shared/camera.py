"""The pinhole camera model with lens distortion, shared by capture (to render and to
undistort) and perception (to turn homographies into poses).

Intrinsics follow OpenCV: K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels,
distortion (k1, k2, p1, p2, k3). The optical frame is z forward, x right, y down.

Calibration files are JSON, written by ``follow calibrate``::

    {"width": 640, "height": 480, "K": [[...], [...], [...]], "dist": [k1, k2, p1, p2, k3],
     "rms_px": 0.21}
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class CameraFileError(ValueError):
    """A calibration file that cannot be read or is not a valid camera model."""


@dataclass(frozen=True)
class CameraModel:
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
            raise CameraFileError("camera model has non-finite values")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1.0 or K[1, 0] or K[2, 0] or K[2, 1]:
            raise CameraFileError(f"camera matrix is not an upper-triangular pinhole K: {K.tolist()}")
        if self.width <= 0 or self.height <= 0:
            raise CameraFileError(f"bad image size {self.width}x{self.height}")
        if dist.size not in (4, 5, 8, 12, 14):
            raise CameraFileError(f"distortion must have 4, 5, 8, 12 or 14 coefficients, not {dist.size}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def horizontal_fov_rad(self) -> float:
        return 2.0 * math.atan2(self.width / 2.0, self.fx)

    def scaled(self, width: int, height: int) -> "CameraModel":
        """The same lens at another resolution (intrinsics scale with the image)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        return CameraModel(width, height, K, self.dist)

    def for_size(self, width: int, height: int, aspect_tolerance: float = 0.01) -> "CameraModel":
        """This calibration for frames of ``width`` x ``height``: itself at its own size, scaled
        (:meth:`scaled`) when only the resolution differs, CameraFileError when the aspect
        ratio differs (a cropped or stretched picture: its intrinsics cannot be derived)."""
        if (width, height) == (self.width, self.height):
            return self
        ours, theirs = self.width / self.height, width / height
        if abs(ours / theirs - 1.0) > aspect_tolerance:
            raise CameraFileError(f"calibration is {self.width}x{self.height}, frames are {width}x{height}: another aspect "
                                  "ratio (cropped or stretched), calibrate at the frames' size (follow calibrate)")
        return self.scaled(width, height)

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "K": self.K.tolist(), "dist": self.dist.tolist()}

    def save(self, path: str | Path, **extra) -> None:
        Path(path).write_text(json.dumps({**self.to_dict(), **extra}, indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "CameraModel":
        try:
            raw = json.loads(Path(path).read_text())
        except (OSError, ValueError) as error:
            raise CameraFileError(f"{path}: {error}") from None
        try:
            return cls(int(raw["width"]), int(raw["height"]), np.array(raw["K"], dtype=float), np.array(raw.get("dist", [0] * 5), dtype=float))
        except (KeyError, TypeError, ValueError) as error:
            raise CameraFileError(f"{path}: not a camera model: {error}") from None


def sim_camera(width: int = 640, height: int = 480) -> CameraModel:
    """The simulated camera: 640x480, about 62 deg horizontal field of view, mild barrel
    distortion so that the undistortion path is exercised."""
    f = 525.0 * width / 640.0
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return CameraModel(width, height, K, np.array([-0.05, 0.01, 0.0, 0.0, 0.0]))
