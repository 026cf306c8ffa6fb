"""Textures of the simulated world: the target's shirt print and the sample images and noise the background uses.

Real photographs and data shipped inside installed packages (matplotlib's sample data),
never downloaded at run time.
"""
from __future__ import annotations

import functools

import cv2
import numpy as np

from shared.geometry import TORSO_SIZE_M


def sample_data(name: str):
    """Path of one of matplotlib's bundled sample files."""
    import matplotlib.cbook

    return matplotlib.cbook.get_sample_data(name, asfileobj=False)


@functools.lru_cache(maxsize=4)
def _load_texture_cached(size_m: tuple[float, float]) -> np.ndarray:
    image = cv2.imread(str(sample_data("grace_hopper.jpg")), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError("matplotlib sample image grace_hopper.jpg is missing")
    height, width = image.shape[:2]
    aspect = size_m[0] / size_m[1]
    if width / height > aspect:
        crop_w = int(round(height * aspect))
        x0 = (width - crop_w) // 2
        image = image[:, x0:x0 + crop_w]
    else:
        crop_h = int(round(width / aspect))
        y0 = (height - crop_h) // 2
        image = image[y0:y0 + crop_h]
    image = np.ascontiguousarray(image)
    image.setflags(write=False)
    return image


def load_texture(size_m=TORSO_SIZE_M) -> np.ndarray:
    """The shirt print: a real photograph (matplotlib's sample ``grace_hopper.jpg``, 512x600:
    uniform, insignia, flag, glasses: plenty of texture), centre-cropped to the torso aspect
    ``size_m`` (width / height). Returns a read-only BGR uint8 image (480x600 for 0.40x0.50 m)."""
    return _load_texture_cached((float(size_m[0]), float(size_m[1])))


def colour_map(values: np.ndarray, name: str) -> np.ndarray:
    import matplotlib

    v = values.astype(np.float64)
    v = (v - np.nanmin(v)) / max(np.nanmax(v) - np.nanmin(v), 1e-9)
    rgba = matplotlib.colormaps[name](np.nan_to_num(v))
    return np.ascontiguousarray((rgba[..., 2::-1] * 255).astype(np.uint8))


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: int) -> np.ndarray:
    """Value noise in [0, 1]: random cells, bicubically upsampled."""
    small = rng.random((max(2, shape[0] // cell_px + 2), max(2, shape[1] // cell_px + 2))).astype(np.float32)
    big = cv2.resize(small, (small.shape[1] * cell_px, small.shape[0] * cell_px), interpolation=cv2.INTER_CUBIC)
    return np.clip(big[: shape[0], : shape[1]], 0.0, 1.0)

