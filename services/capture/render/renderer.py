"""The sim camera's renderer: the textured torso plane over the background, through the lens, with sensor noise.

Pure numpy/OpenCV (no bus, no asyncio). Everything OpenCV provides is used from OpenCV
(``warpPerspective`` for the plane and the floor, ``remap`` for the lens, ``warpAffine`` /
``blur`` for motion blur, saturating ``add`` for sensor noise); hand-written here is only
the glue. Frames and poses: shared/geometry.py.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import cv2
import numpy as np

from services.capture.render.background import Background
from services.capture.render.cloth import Cloth
from services.capture.render.lens import Lens, smear, smear_reach
from services.capture.render.light import apply_light
from services.capture.render.textures import load_texture
from shared.camera import CameraModel, sim_camera
from shared.geometry import TORSO_SIZE_M, camera_pose, plane_corners_m, plane_homography


@dataclass
class RenderInfo:
    """What the renderer drew: ideal-pinhole corners of the plane in the output frame (before
    distortion), the mipmap level used, and whether any of the plane was in view."""

    corners_px: np.ndarray
    mip_level: int
    visible: bool


class Renderer:
    """Renders frames of ``camera``: the torso plane (``texture``, ``size_m``) at a pose in the
    camera optical frame, over the background seen from the camera's world pose.

    Order (like a real camera): background (smeared by camera rotation), the plane (its own
    smear, alpha-composited so that its edges smear into the background), the lens
    (distortion remap), then sensor noise (seeded by ``seed``).
    """

    def __init__(self, camera: Optional[CameraModel] = None, texture: Optional[np.ndarray] = None,
                 size_m=TORSO_SIZE_M, background: Optional[Background] = None, seed: int = 0):
        self.camera = camera or sim_camera()
        self.size_m = (float(size_m[0]), float(size_m[1]))
        texture = load_texture(self.size_m) if texture is None else texture
        if texture.ndim != 3 or texture.shape[2] != 3 or texture.dtype != np.uint8:
            raise ValueError("texture must be a BGR uint8 image")
        # Mipmaps (BGRA, alpha 255) so that minified texture does not alias.
        self.mips = self._mipmaps(texture)
        # Seen from the front, the shirt shows no print: a plain cloth of the print's mean colour.
        front = np.empty_like(texture)
        front[:] = texture.reshape(-1, 3).mean(axis=0)
        self.front_mips = self._mipmaps(front)
        self.lens = Lens(self.camera)
        self.background = background if background is not None else Background(self.camera.fx, seed=seed)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._noise_bank: Optional[np.ndarray] = None
        self._noise_parts: Optional[tuple[float, np.ndarray, np.ndarray]] = None

    _NOISE_MARGIN = 64

    @staticmethod
    def _mipmaps(texture: np.ndarray) -> list[np.ndarray]:
        level = cv2.cvtColor(np.ascontiguousarray(texture), cv2.COLOR_BGR2BGRA)
        mips = [level]
        while min(level.shape[:2]) > 16:
            level = cv2.pyrDown(level)
            mips.append(level)
        return mips

    def _noise(self, shape: tuple[int, ...], std: float) -> tuple[np.ndarray, np.ndarray]:
        """Gaussian sensor noise of ``std`` grey levels, as its positive and negative parts
        (uint8, rounded to whole grey levels): windows at a random offset into a bank of unit
        noise drawn once (drawing 0.9 M normals per frame costs 3 ms; a window costs nothing
        and still differs from frame to frame). Rounding the noise, not the sum, gives the
        same frame, the frame being whole grey levels already; two saturating uint8 passes
        (add the positive part, subtract the negative) cost a fifth of one float add."""
        m = self._NOISE_MARGIN
        if self._noise_bank is None or self._noise_bank.shape[0] < shape[0] + m or self._noise_bank.shape[1] < shape[1] + m:
            self._noise_bank = self.rng.standard_normal((shape[0] + m, shape[1] + m) + tuple(shape[2:]), dtype=np.float32)
            self._noise_parts = None
        if self._noise_parts is None or self._noise_parts[0] != std:
            levels = np.rint(self._noise_bank * np.float32(std))
            self._noise_parts = (std, np.clip(levels, 0, 255).astype(np.uint8), np.clip(-levels, 0, 255).astype(np.uint8))
        y, x = (int(v) for v in self.rng.integers(0, m, size=2))
        _, positive, negative = self._noise_parts
        return positive[y:y + shape[0], x:x + shape[1]], negative[y:y + shape[0], x:x + shape[1]]

    def _mip(self, K: np.ndarray, t: np.ndarray) -> int:
        """The level where one texel covers between half and one image pixel at the plane's depth."""
        z = max(float(t[2]), 1e-3)
        px_per_texel = K[0, 0] * (self.size_m[0] / self.mips[0].shape[1]) / z
        level = int(math.floor(math.log2(1.0 / px_per_texel))) if px_per_texel < 1.0 else 0
        return min(max(level, 0), len(self.mips) - 1)

    def render(self, R: np.ndarray, t: np.ndarray, T_world_camera: Optional[np.ndarray] = None, *,
               target_blur_px=(0.0, 0.0), background_blur_px=(0.0, 0.0), noise_std: float = 0.0,
               distort: bool = True, background: bool = True, out: Optional[np.ndarray] = None,
               cloth: Optional[Cloth] = None, cloth_t_s: float = 0.0, people: Sequence[Billboard] = (),
               light: Optional[tuple[float, Optional[tuple[int, np.ndarray]]]] = None) -> tuple[np.ndarray, RenderInfo]:
        """One BGR uint8 frame of ``camera`` size and what was drawn. With ``out`` (an array of
        that shape, e.g. a loaned bus slot), the frame is written there and ``out`` returned.

        ``R, t``: plane pose in the camera optical frame. ``T_world_camera``: the camera's world
        pose for the background (default: at the origin, 1.2 m up, looking along world x).
        ``distort=False`` renders the ideal pinhole image (what perception sees after
        undistortion); ``background=False`` draws on mid grey. The realistic world adds:
        ``cloth`` (the print on a curved, folding back at time ``cloth_t_s``), ``people``
        (other pedestrians' billboards, painted with the target far to near) and ``light``
        (the exposure-times-brightness factor and the shadow band of
        :func:`~services.capture.render.light.apply_light`, applied to the scene before the lens).
        """
        R = np.asarray(R, float)
        t = np.asarray(t, float)
        K = self.lens.canvas_K if distort else self.camera.K
        size = self.lens.canvas_size if distort else (self.camera.width, self.camera.height)
        if background:
            if T_world_camera is None:
                T_world_camera = camera_pose(0.0, 0.0, 0.0, 0.0, 0.0)
            canvas = self.background.view(T_world_camera, K, size)
            if math.hypot(*background_blur_px) >= 0.5:
                # Camera rotation is mostly yaw: a box along each image axis is the fast smear.
                kx = max(1, int(round(abs(background_blur_px[0]))))
                ky = max(1, int(round(abs(background_blur_px[1]))))
                canvas = cv2.blur(canvas, (kx, ky))
        else:
            canvas = np.full((size[1], size[0], 3), 128, np.uint8)
        offset = np.array([K[0, 2] - self.camera.cx, K[1, 2] - self.camera.cy])
        corners = plane_homography(K, R, t) @ np.column_stack([plane_corners_m(self.size_m), np.ones(4)]).T
        in_front = bool(np.all(corners[2] > 1e-6))
        corners_px = (corners[:2] / np.where(np.abs(corners[2]) < 1e-12, 1e-12, corners[2])).T
        level = self._mip(K, t)
        visible = False
        target_depth = float(np.linalg.norm(t))
        # Painter's order: farther first; the target among the people by its distance.
        layers = sorted([(float(np.linalg.norm(b.t)), i) for i, b in enumerate(people)] + [(target_depth, -1)], reverse=True)
        for _, index in layers:
            if index >= 0:
                board = people[index]
                _draw_plane(canvas, K, size, board.image, board.R, board.t, board.size_m, (0.0, 0.0))
            elif in_front:
                from_behind = float(R[:, 2] @ t) > 0.0  # the normal points away: we see the back
                mip = (self.mips if from_behind else self.front_mips)[level]
                if cloth is None:
                    visible = _draw_plane(canvas, K, size, mip, R, t, self.size_m, target_blur_px)
                else:
                    visible = _draw_cloth(canvas, K, size, mip, R, t, self.size_m, target_blur_px, cloth, cloth_t_s)
        if light is not None:
            apply_light(canvas, *light)
        frame = self.lens.apply(canvas, None if noise_std > 0 else out) if distort else canvas
        if noise_std > 0:
            positive, negative = self._noise(frame.shape, noise_std)
            frame = cv2.add(frame, positive, dst=out)
            cv2.subtract(frame, negative, dst=frame)
        if out is not None and frame is not out:  # the last step could not write there (no lens, no noise)
            np.copyto(out, frame)
            frame = out
        return frame, RenderInfo(corners_px - offset, level, visible)


@dataclass
class Billboard:
    """A textured, camera-facing plane (another pedestrian): pose ``(R, t)`` in the camera optical
    frame (plane axes as the torso's), BGRA ``image`` spanning ``size_m`` (w, h) metres."""

    R: np.ndarray
    t: np.ndarray
    image: np.ndarray
    size_m: tuple[float, float]


def _box(corners_px: np.ndarray, pad: int, size: tuple[int, int]) -> tuple[int, int, int, int]:
    """The pixel box (x0, y0, x1, y1) around ``corners_px`` grown by ``pad``, clipped to ``size``."""
    x0 = max(0, int(math.floor(corners_px[:, 0].min())) - pad)
    y0 = max(0, int(math.floor(corners_px[:, 1].min())) - pad)
    x1 = min(size[0], int(math.ceil(corners_px[:, 0].max())) + pad + 1)
    y1 = min(size[1], int(math.ceil(corners_px[:, 1].max())) + pad + 1)
    return x0, y0, x1, y1


def _composite(canvas: np.ndarray, layer: np.ndarray, x0: int, y0: int, blur_px) -> None:
    """Premultiplied BGRA ``layer`` (a warp with a zero border yields premultiplied colour),
    smeared by ``blur_px``, over ``canvas`` at (x0, y0): out = bg (1 - a) + layer, in uint8
    by OpenCV's saturating arithmetic (a quarter of the float version's cost; each term
    rounds to a whole grey level)."""
    layer = smear(layer, *blur_px)
    if layer.dtype != np.uint8:
        layer = cv2.convertScaleAbs(layer)  # rounded and saturated to 0..255
    region = canvas[y0:y0 + layer.shape[0], x0:x0 + layer.shape[1]]
    transparency = cv2.merge([255 - layer[..., 3]] * 3)
    cv2.add(cv2.multiply(region, transparency, scale=1.0 / 255.0), layer[..., :3], dst=region)


def _draw_plane(canvas: np.ndarray, K: np.ndarray, size: tuple[int, int], image: np.ndarray, R: np.ndarray, t: np.ndarray,
                size_m: tuple[float, float], blur_px) -> bool:
    """Draw BGRA ``image`` as the rectangle ``size_m`` at plane pose ``(R, t)``; False when none
    of it falls on the canvas (or it is behind the camera)."""
    H_plane = plane_homography(K, R, t)
    corners = H_plane @ np.column_stack([plane_corners_m(size_m), np.ones(4)]).T
    if not np.all(corners[2] > 1e-6):
        return False
    x0, y0, x1, y1 = _box((corners[:2] / corners[2]).T, 2 + smear_reach(*blur_px), size)
    if x1 <= x0 or y1 <= y0:
        return False
    tw, th = size_m[0] / image.shape[1], size_m[1] / image.shape[0]
    plane_from_texel = np.array([[tw, 0.0, -size_m[0] / 2 + 0.5 * tw], [0.0, th, -size_m[1] / 2 + 0.5 * th], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1.0]]) @ H_plane @ plane_from_texel
    layer = cv2.warpPerspective(image, H, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
    _composite(canvas, layer, x0, y0, blur_px)
    return True


def _draw_cloth(canvas: np.ndarray, K: np.ndarray, size: tuple[int, int], mip: np.ndarray, R: np.ndarray, t: np.ndarray,
                size_m: tuple[float, float], blur_px, cloth: Cloth, t_s: float) -> bool:
    """Draw the print ``mip`` on the curved, folding back: one exact homography per planar strip
    (services/capture/render/cloth.py), the strips' premultiplied warps summed into one layer
    whose coverage is the whole surface's outline, then smeared and composited once."""
    cols, xz = cloth.edges(size_m, t_s, mip.shape[1])
    h = size_m[1] / 2.0
    top = np.column_stack([xz[:, 0], np.full(len(xz), -h), xz[:, 1]])
    bottom = np.column_stack([xz[:, 0], np.full(len(xz), h), xz[:, 1]])
    cam = lambda p: (R @ p.T).T + t  # noqa: E731 - plane points to the camera frame
    pts_top, pts_bottom = cam(top), cam(bottom)
    if np.any(pts_top[:, 2] <= 1e-3) or np.any(pts_bottom[:, 2] <= 1e-3):
        return False
    px_top = (K @ pts_top.T).T
    px_bottom = (K @ pts_bottom.T).T
    px_top = px_top[:, :2] / px_top[:, 2:]
    px_bottom = px_bottom[:, :2] / px_bottom[:, 2:]
    x0, y0, x1, y1 = _box(np.vstack([px_top, px_bottom]), 2 + smear_reach(*blur_px), size)
    if x1 <= x0 or y1 <= y0:
        return False
    acc = np.zeros((y1 - y0, x1 - x0, 4), np.float32)  # the strips' sums (the seams add to at most 2 x 255)
    rows = mip.shape[0]
    # Every strip's quad and its pixel box (grown by 2, clipped to the layer's), at once.
    quads = np.stack([px_top[:-1], px_top[1:], px_bottom[1:], px_bottom[:-1]], axis=1).astype(np.float32)
    boxes = np.column_stack([np.maximum(np.floor(quads[..., 0].min(axis=1)) - 2, x0), np.maximum(np.floor(quads[..., 1].min(axis=1)) - 2, y0),
                             np.minimum(np.ceil(quads[..., 0].max(axis=1)) + 3, x1), np.minimum(np.ceil(quads[..., 1].max(axis=1)) + 3, y1)]).astype(int)
    for k, (sx0, sy0, sx1, sy1) in enumerate(boxes.tolist()):
        c0, c1 = int(cols[k]), int(cols[k + 1])
        if c1 <= c0 or sx1 <= sx0 or sy1 <= sy0:  # a coarse mip level has fewer columns than strips
            continue
        src = np.array([[-0.5, -0.5], [c1 - c0 - 0.5, -0.5], [c1 - c0 - 0.5, rows - 0.5], [-0.5, rows - 0.5]], np.float32)
        H = cv2.getPerspectiveTransform(src, quads[k] - np.array([sx0, sy0], np.float32))
        strip = cv2.warpPerspective(mip[:, c0:c1], H, (sx1 - sx0, sy1 - sy0), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
        cv2.accumulate(strip, acc[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0])
    # Coverage from the surface's outline (anti-aliased), colour from the strips un-premultiplied:
    # where strips meet, their bilinear edges need not sum to exactly full coverage.
    outline = np.vstack([px_top, px_bottom[::-1]]) - np.array([x0, y0])
    coverage = np.zeros(acc.shape[:2], np.uint8)
    cv2.fillPoly(coverage, [np.round(outline * 16).astype(np.int32)], 255, cv2.LINE_AA, 4)
    scale = coverage.astype(np.float32) / np.maximum(acc[..., 3], np.float32(1.0))
    layer = acc * scale[..., None]
    layer[..., 3] = coverage
    _composite(canvas, layer, x0, y0, blur_px)
    return True


@functools.lru_cache(maxsize=4)
def _cached_renderer(camera_key: tuple) -> Renderer:
    width, height, K, dist = camera_key
    return Renderer(CameraModel(width, height, np.array(K).reshape(3, 3), np.array(dist)))


def cached_renderer(camera: Optional[CameraModel] = None) -> Renderer:
    """A shared :class:`Renderer` (default texture and background, seed 0) for ``camera``
    (default ``sim_camera()``); building one costs about half a second."""
    camera = camera or sim_camera()
    return _cached_renderer((camera.width, camera.height, tuple(camera.K.ravel()), tuple(camera.dist)))


def render_view(R: np.ndarray, t: np.ndarray, camera: Optional[CameraModel] = None, **options) -> np.ndarray:
    """Render one frame of the torso plane at pose ``(R, t)`` (camera optical frame) with
    ``camera`` (default ``sim_camera()``); ``options`` are those of :meth:`Renderer.render`
    (``T_world_camera``, ``target_blur_px``, ``background_blur_px``, ``noise_std``,
    ``distort``, ``background``)."""
    return cached_renderer(camera).render(R, t, **options)[0]
