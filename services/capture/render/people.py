"""Other pedestrians for the sim camera: cylinder bodies drawn as camera-facing billboards, a print on the back.

A body is a vertical cylinder (``shared.world.BODY_RADIUS_M``, ``BODY_HEIGHT_M``) with an
unwrapped texture (``UNWRAP_PX`` columns around, head, shirt with the print centred on the
back, trousers). Seen from a camera, a vertical cylinder's silhouette is a rectangle 2 r
wide; the billboard is that rectangle, facing the camera, and its column at x (from -r to
r, image right positive) shows the surface whose normal points at world angle
``bearing_to_camera + asin(x / r)``, shaded by ``cos(asin(x / r))``. One gather of
texture columns per frame (no mesh) makes the body look round and turn with its yaw.
The renderer sorts billboards and the target by distance and paints far to near.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from shared.world import BODY_HEIGHT_M, BODY_RADIUS_M, SHIRT_Z_M

UNWRAP_PX = 400
PRINT_WIDTH_M = 0.36
_TEXEL_M = 2.0 * math.pi * BODY_RADIUS_M / UNWRAP_PX
#: Texels are twice as tall as wide (half the rows to gather per frame; prints stay legible).
_ROW_M = 2.0 * _TEXEL_M


def body_texture(print_image: np.ndarray, seed: int) -> np.ndarray:
    """The unwrapped body (rows: head top to floor; columns: azimuth 0..2 pi from the
    person's front, counter-clockwise seen from above): skin, a shirt of the print's mean
    colour with the print centred on the back (azimuth pi), dark trousers. BGR uint8."""
    rng = np.random.default_rng(seed)
    rows = int(round(BODY_HEIGHT_M / _ROW_M))
    tex = np.empty((rows, UNWRAP_PX, 3), np.uint8)
    z = BODY_HEIGHT_M - (np.arange(rows) + 0.5) * _ROW_M  # height of each row
    shirt = (z >= SHIRT_Z_M[0]) & (z < SHIRT_Z_M[1])
    tex[z >= SHIRT_Z_M[1]] = rng.uniform([60, 90, 140], [110, 150, 210])  # skin / hair
    tex[z < SHIRT_Z_M[0]] = rng.uniform(20, 70, 3)  # trousers
    tex[shirt] = print_image.reshape(-1, 3).mean(axis=0)
    width_px = int(round(PRINT_WIDTH_M / _TEXEL_M))
    top = int(np.argmax(shirt)) + int(round(0.06 / _ROW_M))
    height_px = min(int(round(PRINT_WIDTH_M * print_image.shape[0] / print_image.shape[1] / _ROW_M)), int(shirt.sum()) - 6)
    # Seen from behind, azimuth grows from image left to right: the print is laid in unmirrored.
    patch = cv2.resize(print_image, (width_px, height_px), interpolation=cv2.INTER_AREA)
    x0 = UNWRAP_PX // 2 - width_px // 2
    tex[top:top + height_px, x0:x0 + width_px] = patch
    return tex


@dataclass
class Body:
    """One pedestrian's look: its unwrapped texture and billboard alpha (head narrower)."""

    texture: np.ndarray
    alpha: np.ndarray
    columns: int
    #: each column's surface slant (rad) and its shading 0.55 + 0.45 cos(slant) as an image of
    #: the texture's rows (fixed by the body's shape: made once, OpenCV multiplies it in a pass)
    slant: np.ndarray
    shade: np.ndarray

    @classmethod
    def make(cls, print_image: np.ndarray, seed: int) -> "Body":
        texture = body_texture(print_image, seed)
        columns = int(round(2 * BODY_RADIUS_M / _TEXEL_M))
        across = (np.arange(columns) + 0.5) / columns * 2.0 - 1.0  # -1..1 over the body's width
        x = across * BODY_RADIUS_M
        z = BODY_HEIGHT_M - (np.arange(texture.shape[0]) + 0.5) * _ROW_M
        head = z >= SHIRT_Z_M[1] + 0.02
        legs = z < SHIRT_Z_M[0] - 0.05
        alpha = np.full((texture.shape[0], columns), 255, np.uint8)
        alpha[np.ix_(head, np.abs(x) > 0.09)] = 0
        alpha[np.ix_(legs, np.abs(x) < 0.02)] = 0  # the gap between the legs
        alpha[np.ix_(legs, np.abs(x) > 0.17)] = 0
        slant = np.arcsin(np.clip(across, -1.0, 1.0))
        row = (0.55 + 0.45 * np.cos(slant)).astype(np.float32)
        shade = np.ascontiguousarray(np.broadcast_to(row[None, :, None], (texture.shape[0], columns, 3)))
        return cls(texture, alpha, columns, slant, shade)

    def billboard(self, bearing_to_camera: float, yaw: float) -> np.ndarray:
        """The BGRA billboard seen from ``bearing_to_camera`` (world angle from the body axis to
        the camera) when the body faces ``yaw``: columns gathered from the unwrapped texture,
        shaded by the surface's slant."""
        # Image right is counter-clockwise seen from above: the normal there points at bearing + slant.
        azimuth = (bearing_to_camera + self.slant - yaw) % (2.0 * math.pi)
        cols = np.minimum((azimuth / (2.0 * math.pi) * UNWRAP_PX).astype(np.intp), UNWRAP_PX - 1)
        colour = cv2.multiply(np.take(self.texture, cols, axis=1), self.shade, dtype=cv2.CV_8U)
        out = cv2.cvtColor(colour, cv2.COLOR_BGR2BGRA)
        out[..., 3] = self.alpha
        return out

    @property
    def size_m(self) -> tuple[float, float]:
        return 2.0 * BODY_RADIUS_M, BODY_HEIGHT_M
