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



#: How many shirt prints the other pedestrians wear (none of them the target's).
PRINT_BANK_SIZE = 8


@functools.lru_cache(maxsize=2)
def print_bank(size_px: tuple[int, int] = (240, 300)) -> tuple[np.ndarray, ...]:
    """Shirt prints of the other pedestrians, ``PRINT_BANK_SIZE`` read-only BGR images of
    ``size_px`` (w, h), none the target's: four procedural (stripes with a number, checks, a
    target of rings with letters, colour-mapped noise blobs) and four from matplotlib's bundled
    sample data (terrain maps, the Minduka photo, the logo), each recoloured or cropped
    differently. Deterministic; everything is generated or shipped with an installed package."""
    w, h = size_px
    rng = np.random.default_rng(20260)
    prints = []
    stripes = np.zeros((h, w, 3), np.uint8)  # 1: navy/white stripes and a number
    for y in range(0, h, 24):
        stripes[y:y + 12] = (120, 40, 20)
        stripes[y + 12:y + 24] = (235, 235, 235)
    cv2.putText(stripes, "27", (w // 6, int(h * 0.7)), cv2.FONT_HERSHEY_DUPLEX, 4.0, (30, 30, 200), 12, cv2.LINE_AA)
    prints.append(stripes)
    tile = ((np.indices((h, w)) // 30).sum(axis=0) % 2).astype(np.uint8)  # 2: a red/black check with a yellow word
    checks = np.where(tile[..., None] == 1, np.array([30, 30, 180], np.uint8), np.array([20, 20, 20], np.uint8))
    cv2.putText(checks, "CREW", (8, h // 2), cv2.FONT_HERSHEY_TRIPLEX, 2.0, (40, 220, 240), 5, cv2.LINE_AA)
    prints.append(np.ascontiguousarray(checks))
    rings = np.full((h, w, 3), 230, np.uint8)  # 3: green rings and letters
    for r in range(130, 0, -18):
        cv2.circle(rings, (w // 2, h // 2), r, (40, 140 + r // 2, 30) if (r // 18) % 2 else (240, 240, 240), -1, cv2.LINE_AA)
    cv2.putText(rings, "GO", (w // 2 - 55, h // 2 + 25), cv2.FONT_HERSHEY_SIMPLEX, 2.5, (20, 20, 20), 8, cv2.LINE_AA)
    prints.append(rings)
    blobs = colour_map(cv2.GaussianBlur(smooth_noise(rng, (h, w), 25), (0, 0), 3) ** 2, "plasma")  # 4: noise blobs
    for _ in range(25):
        cv2.circle(blobs, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(5, 20)), (255, 255, 255), 2, cv2.LINE_AA)
    prints.append(blobs)
    samples = [colour_map(np.load(sample_data("jacksboro_fault_dem.npz"))["elevation"], "cividis"),
               colour_map(np.load(sample_data("topobathy.npz"))["topo"], "cubehelix"),
               cv2.imread(str(sample_data("Minduka_Present_Blue_Pack.png")), cv2.IMREAD_COLOR),
               cv2.imread(str(sample_data("logo2.png")), cv2.IMREAD_COLOR)]
    for image in samples:
        if image is None:
            raise FileNotFoundError("a matplotlib sample image is missing")
        prints.append(cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA))
    out = []
    for image in prints:
        image = np.ascontiguousarray(cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA))
        image.setflags(write=False)
        out.append(image)
    return tuple(out)
