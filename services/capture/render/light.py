"""Scene light and the camera's auto-exposure for the sim camera: brightness drift, a moving shadow band, a lagging gain.

- :class:`Lighting`: the scene's global brightness ``1 + 0.4 * (0.65 sin(2 pi t / 6.3 + a)
  + 0.35 sin(2 pi t / 2.9 + b))`` (within +-40 %, changing over seconds; phases from the
  seed) and a vertical shadow band (``band_px`` wide, ``band_gain`` dark, soft edges)
  sweeping across the image every ``band_period_s`` (a window's shadow, a pillar's).
- :class:`AutoExposure`: the camera's gain chases the inverse of the scene brightness with
  a first-order lag ``time_constant_s`` (0.8 s), as camera firmware does: after each change
  the frame is too bright or too dark for about a second.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Lighting:
    """The scene's light at time ``t_s`` (see the module docstring). Deterministic given ``seed``."""

    seed: int = 0
    amplitude: float = 0.4
    band_px: int = 140
    band_gain: float = 0.55
    band_period_s: float = 9.0

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed + 31337)
        self.phases = rng.uniform(0.0, 2.0 * math.pi, 3)

    def brightness(self, t_s: float) -> float:
        a, b, _ = self.phases
        return 1.0 + self.amplitude * (0.65 * math.sin(2.0 * math.pi * t_s / 6.3 + a) + 0.35 * math.sin(2.0 * math.pi * t_s / 2.9 + b))

    def band_columns(self, t_s: float, width: int) -> tuple[int, np.ndarray]:
        """(first column, per-column gain) of the shadow band in an image ``width`` wide; the band
        enters at the left and leaves at the right once per period."""
        travel = width + self.band_px
        x0 = int(((t_s / self.band_period_s + self.phases[2] / (2.0 * math.pi)) % 1.0) * travel) - self.band_px
        ramp = np.minimum(1.0, np.minimum(np.arange(self.band_px) + 1, self.band_px - np.arange(self.band_px)) / 30.0)
        gain = 1.0 - (1.0 - self.band_gain) * ramp
        return x0, gain.astype(np.float32)


@dataclass
class AutoExposure:
    """The camera's exposure gain, chasing ``1 / brightness`` with a first-order lag."""

    time_constant_s: float = 0.8
    gain: float = 1.0
    t_s: float | None = None

    def update(self, t_s: float, brightness: float) -> float:
        if self.t_s is not None and t_s > self.t_s:
            k = 1.0 - math.exp(-(t_s - self.t_s) / self.time_constant_s)
            self.gain += k * (1.0 / max(brightness, 1e-3) - self.gain)
        elif self.t_s is None:
            self.gain = 1.0 / max(brightness, 1e-3)
        self.t_s = t_s
        return self.gain


def apply_light(canvas: np.ndarray, factor: float, band: tuple[int, np.ndarray] | None) -> np.ndarray:
    """``canvas`` (BGR uint8) times the global ``factor`` (saturating), then the shadow band's
    per-column gain, in place (OpenCV's rounding arithmetic: a fifth of numpy's float pass)."""
    import cv2

    if abs(factor - 1.0) > 1e-3:
        cv2.convertScaleAbs(canvas, dst=canvas, alpha=factor)
    if band is not None:
        x0, gain = band
        a, b = max(0, x0), min(canvas.shape[1], x0 + len(gain))
        if b > a:
            region = canvas[:, a:b]
            cv2.multiply(region, _gain_image(gain, canvas.shape[0], canvas.shape[2])[:, a - x0:b - x0], dst=region, dtype=cv2.CV_8U)
    return canvas


@functools.lru_cache(maxsize=4)
def _gain_image_cached(gain: bytes, rows: int, channels: int) -> np.ndarray:
    row = np.frombuffer(gain, np.float32)
    return np.ascontiguousarray(np.broadcast_to(row[None, :, None], (rows, len(row), channels)))


def _gain_image(gain: np.ndarray, rows: int, channels: int) -> np.ndarray:
    """The band's per-column ``gain`` as an image of ``rows`` x len(gain) x ``channels`` (the
    band's shape is the same every frame: built once)."""
    return _gain_image_cached(np.asarray(gain, np.float32).tobytes(), rows, channels)
