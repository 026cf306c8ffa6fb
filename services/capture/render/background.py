"""The world-anchored background of the sim camera: a tiled floor and a panoramic wall."""
from __future__ import annotations

import math

import cv2
import numpy as np

from services.capture.render.textures import colour_map, sample_data, smooth_noise


class Background:
    """World-anchored surroundings: a tiled floor (z = 0) and a distant wall panorama.

    The floor is a periodic tile texture (``floor_m_per_px`` metres per texel, period
    ``tile_m``) drawn exactly through the floor-to-image homography below the horizon.
    The wall is a cylindrical panorama at infinity above the horizon: an image column
    moves by ``fx`` pixels per radian of camera yaw (exact for pure rotation, an
    approximation of the perspective for camera pitch, which the PTU keeps small).
    The wall holds posters made of real photographs and colour-mapped terrain data from
    matplotlib's sample data and procedural doors and noise, so that a matcher can find
    false matches there. Deterministic given ``seed``.
    """

    def __init__(self, fx: float, seed: int = 0, floor_m_per_px: float = 0.025, tile_m: float = 0.5,
                 floor_extent_m: float = 40.0, wall_height_px: int = 900):
        rng = np.random.default_rng(seed)
        self.fx = float(fx)
        self.floor_m_per_px = floor_m_per_px
        self.tile_m = tile_m
        self.floor = self._make_floor(rng, floor_extent_m)
        # The tile pattern repeats every 4 tiles (whole texels, so shifts are seamless).
        self.period_m = 4 * int(round(tile_m / floor_m_per_px)) * floor_m_per_px
        self.floor_extent_m = self.floor.shape[1] * floor_m_per_px
        self.floor_colour = tuple(float(c) for c in self.floor.reshape(-1, 3).mean(axis=0))
        self.wall = self._make_wall(rng, wall_height_px)

    def _make_floor(self, rng: np.random.Generator, extent_m: float) -> np.ndarray:
        tile_px = int(round(self.tile_m / self.floor_m_per_px))
        period_px = tile_px * 4
        n_periods = max(2, int(math.ceil(extent_m / (period_px * self.floor_m_per_px))))
        shades = rng.uniform(0.75, 1.15, size=(4, 4))
        base = np.array([150.0, 165.0, 175.0])  # BGR: warm grey lino
        block = np.zeros((period_px, period_px, 3), np.float32)
        for i in range(4):
            for j in range(4):
                block[i * tile_px:(i + 1) * tile_px, j * tile_px:(j + 1) * tile_px] = base * shades[i, j]
        grain = smooth_noise(rng, (period_px, period_px), 3)[..., None]
        block *= 0.85 + 0.3 * grain
        block[::tile_px, :] = 70.0  # grout lines
        block[:, ::tile_px] = 70.0
        floor = np.tile(block, (n_periods, n_periods, 1))
        return np.ascontiguousarray(np.clip(floor, 0, 255).astype(np.uint8))

    def _make_wall(self, rng: np.random.Generator, height_px: int) -> np.ndarray:
        width_px = int(round(2.0 * math.pi * self.fx))
        wall = np.empty((height_px, width_px, 3), np.float32)
        wall[:] = (200.0, 215.0, 225.0)
        wall *= (0.8 + 0.3 * smooth_noise(rng, (height_px, width_px), 40))[..., None]
        wall[height_px - 60:] *= 0.55  # skirting band just above the floor
        posters = [colour_map(np.load(sample_data("jacksboro_fault_dem.npz"))["elevation"], "gist_earth"),
                   colour_map(np.load(sample_data("topobathy.npz"))["topo"], "terrain"),
                   cv2.imread(str(sample_data("Minduka_Present_Blue_Pack.png")), cv2.IMREAD_COLOR),
                   cv2.imread(str(sample_data("logo2.png")), cv2.IMREAD_COLOR)]
        posters = [p for p in posters if p is not None]
        x = int(rng.integers(0, 200))
        while x < width_px - 400:
            kind = rng.random()
            if kind < 0.25:  # a door: dark frame, plain panel, handle
                w, h = int(0.9 * self.fx / 3), int(2.0 * self.fx / 3)
                y1 = height_px - 40
                wall[y1 - h:y1, x:x + w] = rng.uniform(60, 140, 3)
                wall[y1 - h + 10:y1, x + 10:x + w - 10] *= 1.3
                wall[y1 - h // 2 - 6:y1 - h // 2 + 6, x + w - 40:x + w - 22] = 40.0
            else:  # a poster from a real image
                poster = posters[int(rng.integers(len(posters)))]
                scale = rng.uniform(150, 320) / max(poster.shape[:2])
                poster = cv2.resize(poster, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                h, w = poster.shape[:2]
                y0 = int(rng.integers(height_px - 60 - 250 - h, height_px - 60 - h - 20))
                wall[y0 - 6:y0 + h + 6, x - 6:x + w + 6] = 30.0
                wall[y0:y0 + h, x:x + w] = poster
            x += w + int(rng.integers(40, 180))
        wall = np.clip(wall, 0, 255).astype(np.uint8)
        wall = cv2.GaussianBlur(wall, (3, 3), 0)
        # Append a wrap-around margin so any window of up to 2048 columns is one slice.
        return np.ascontiguousarray(np.concatenate([wall, wall[:, :2048]], axis=1))

    @property
    def wall_period_px(self) -> int:
        return self.wall.shape[1] - 2048

    def view(self, T_world_camera: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """The background seen by an ideal pinhole camera ``K`` of ``size`` (w, h) at
        ``T_world_camera`` (its roll must be zero: pan and tilt only)."""
        width, height = size
        out = np.empty((height, width, 3), np.uint8)
        R, C = T_world_camera[:3, :3], T_world_camera[:3, 3]
        axis = R[:, 2]
        yaw = math.atan2(axis[1], axis[0])
        pitch = math.asin(max(-1.0, min(1.0, axis[2])))
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        horizon = cy + fy * math.tan(pitch)  # rows above this look at the wall (pitch up: lower)
        split = int(min(height, max(0, math.ceil(horizon))))
        if split > 0:
            c0 = int(round(-cx - yaw * fx)) % self.wall_period_px
            wall_rows = self.wall.shape[0]
            r_end = wall_rows  # the wall's foot is at the horizon (sub-pixel offset ignored)
            r0 = r_end - split
            if r0 >= 0:
                out[:split] = self.wall[r0:r_end, c0:c0 + width]
            else:
                out[-r0:split] = self.wall[0:r_end, c0:c0 + width]
                out[:-r0] = self.wall[0, c0:c0 + width]
        if split < height:
            # Shift the texture origin by whole pattern periods so the camera stays mid-texture.
            half = self.floor_extent_m / 2.0
            x0 = math.floor(C[0] / self.period_m) * self.period_m - half
            y0 = math.floor(C[1] / self.period_m) * self.period_m - half
            s = self.floor_m_per_px
            world_from_texel = np.array([[s, 0.0, x0 + 0.5 * s], [0.0, s, y0 + 0.5 * s], [0.0, 0.0, 1.0]])
            Rt = R.T
            cam_from_floor = np.column_stack([Rt[:, 0], Rt[:, 1], -Rt @ C])
            H = np.asarray(K) @ cam_from_floor @ world_from_texel
            H = np.array([[1.0, 0, 0], [0, 1.0, -split], [0, 0, 1.0]]) @ H
            cv2.warpPerspective(self.floor, H, (width, height - split), dst=out[split:],
                                flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=self.floor_colour)
        return out
