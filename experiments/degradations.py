"""Deterministic degradations of a clip with ground-truth corners, the truth transformed with
the frames: the harder real footage a tracker meets (hand-held blur, a far or approaching
target, a camera that turns, a passer-by in front, changing light, strong compression, a
lower frame rate), made from a real clip so that the texture, noise and optics stay real.

A :class:`Clip` is frames (BGR), corners (N, 4, 2; NaN where not annotated) and the scored
mask. Every degradation is a pure function of the clip and a seed: the same call gives the
same frames, bit for bit. Geometry follows OpenCV's pixel convention (pixel centres at
integer coordinates): a resize by s maps x to (x + 0.5) s - 0.5; a warp by H maps corners
by H. Photometric changes, blur (a kernel centred on its pixel), compression and occlusion
leave the truth where it is: the tracker must still report the whole target, hidden part
included.

Frame 1 stays as it was in every degradation: the template is enrolled from it (a user
enrols once, in good conditions) and it is never scored.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import cv2
import numpy as np

from services.perception.homography import project


@dataclass
class Clip:
    frames: list[np.ndarray]  # BGR uint8
    corners: np.ndarray       # (N, 4, 2) ground truth, NaN where not annotated
    scored: np.ndarray        # (N,) bool: frames that count in the score


def _per_frame(clip: Clip, change: Callable[[int, np.ndarray], np.ndarray]) -> Clip:
    """The clip with ``change(index, frame)`` applied to every frame but the first."""
    return replace(clip, frames=[f if k == 0 else change(k, f) for k, f in enumerate(clip.frames)])


def line_kernel(length: float, angle_rad: float) -> np.ndarray:
    """A normalised linear motion-blur kernel: a line of ``length`` px at ``angle_rad``, centred
    on the kernel's middle pixel (so blurring moves nothing), odd size."""
    size = 2 * math.ceil(length / 2) + 1
    kernel = np.zeros((size, size), np.float32)
    c = size // 2
    dx, dy = math.cos(angle_rad) * (length - 1) / 2, math.sin(angle_rad) * (length - 1) / 2
    # Anti-aliased line drawn at 8x sub-pixel resolution (shift=3), symmetric about the centre.
    p0 = (round((c - dx) * 8), round((c - dy) * 8))
    p1 = (round((c + dx) * 8), round((c + dy) * 8))
    cv2.line(kernel, p0, p1, 1.0, 1, cv2.LINE_AA, shift=3)
    if kernel.sum() <= 0:
        kernel[c, c] = 1.0
    return kernel / kernel.sum()


def motion_blur(clip: Clip, length_px: float, seed: int = 0) -> Clip:
    """Linear motion blur of ``length_px``, a random direction per frame (seeded): a hand-held
    camera's shake. Truth unchanged (the kernel is centred)."""
    angles = np.random.default_rng(seed).uniform(0.0, math.pi, len(clip.frames))
    return _per_frame(clip, lambda k, f: cv2.filter2D(f, -1, line_kernel(length_px, angles[k]), borderType=cv2.BORDER_REFLECT))


def downscale(clip: Clip, factor: float) -> Clip:
    """Every frame resized by ``factor`` (area averaging), frame 1 included (the template is cut
    before degrading): the target at ``factor`` of its size, as when it is farther away with
    the same camera. Truth: x -> (x + 0.5) s - 0.5 per axis, s the actual size ratio."""
    h, w = clip.frames[0].shape[:2]
    nw, nh = max(16, round(w * factor)), max(16, round(h * factor))
    sx, sy = nw / w, nh / h
    frames = [cv2.resize(f, (nw, nh), interpolation=cv2.INTER_AREA) for f in clip.frames]
    corners = (clip.corners + 0.5) * np.array([sx, sy]) - 0.5
    return Clip(frames, corners, clip.scored.copy())


def warp(clip: Clip, homographies: list[np.ndarray], fill: int = 128) -> Clip:
    """Frame k warped by homographies[k] (frame 1 by the identity whatever is given); truth
    corners mapped by the same homography."""
    h, w = clip.frames[0].shape[:2]
    Hs = [np.eye(3)] + [np.asarray(H, float) for H in homographies[1:]]
    frames = [clip.frames[0]] + [cv2.warpPerspective(antialias(f, H), H, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                                     borderValue=(fill, fill, fill)) for f, H in zip(clip.frames[1:], Hs[1:])]
    corners = np.array([project(H, c) if np.all(np.isfinite(c)) else c for H, c in zip(Hs, clip.corners)])
    return Clip(frames, corners, clip.scored.copy())


def antialias(frame: np.ndarray, H: np.ndarray) -> np.ndarray:
    """The frame low-passed for a warp by H that shrinks it (a camera integrates over its
    pixels; bilinear sampling alone would alias): a Gaussian of sigma 0.5 sqrt(1/s^2 - 1) for
    the least scale s of H's Jacobian at the image centre; unchanged when H does not shrink."""
    h, w = frame.shape[:2]
    c = np.array([[(w - 1) / 2, (h - 1) / 2], [(w + 1) / 2, (h - 1) / 2], [(w - 1) / 2, (h + 1) / 2]])
    p = project(H, c)
    s = float(np.linalg.svd(np.c_[p[1] - p[0], p[2] - p[0]], compute_uv=False)[-1])
    if s >= 0.95:
        return frame
    return cv2.GaussianBlur(frame, (0, 0), 0.5 * math.sqrt(1.0 / s ** 2 - 1.0))


def about_centre(H: np.ndarray, width: int, height: int) -> np.ndarray:
    """H applied in coordinates centred on the image centre."""
    c = np.array([[1.0, 0, (width - 1) / 2], [0, 1.0, (height - 1) / 2], [0, 0, 1.0]])
    return c @ H @ np.linalg.inv(c)


def zoom_ramp(clip: Clip, final_scale: float) -> Clip:
    """The image scaled about its centre from 1 to ``final_scale`` over the clip (geometric
    ramp): a target walking away (< 1) or approaching (> 1)."""
    h, w = clip.frames[0].shape[:2]
    n = len(clip.frames)
    scales = [final_scale ** (k / max(1, n - 1)) for k in range(n)]
    return warp(clip, [about_centre(np.diag([s, s, 1.0]), w, h) for s in scales])


def turn_ramp(clip: Clip, final_yaw_deg: float, fov_deg: float = 60.0) -> Clip:
    """The scene plane turning about the vertical axis through the image centre from 0 to
    ``final_yaw_deg`` over the clip: the perspective change of walking round a person. For
    the plane Z = d seen through K, a turn R about the axis through (0, 0, d) maps pixels by
    H = K (R + (I - R) e3 e3^T) K^-1 (the background is taken to lie in the target's plane)."""
    h, w = clip.frames[0].shape[:2]
    f = (w / 2) / math.tan(math.radians(fov_deg) / 2)
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    e3 = np.array([[0.0], [0.0], [1.0]])
    n = len(clip.frames)
    out = []
    for k in range(n):
        a = math.radians(final_yaw_deg) * k / max(1, n - 1)
        R = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        out.append(K @ (R + (np.eye(3) - R) @ e3 @ e3.T) @ np.linalg.inv(K))
    return warp(clip, out)


def occlusion(clip: Clip, fraction: float, stretches: tuple[tuple[float, float], ...] = ((0.2, 0.5), (0.6, 0.9)),
              seed: int = 0) -> Clip:
    """An opaque textured box over ``fraction`` of the target's bounding box (full height, a
    share of its width) sweeping across it during each stretch (start, end as fractions of
    the clip): a passer-by in front. The texture is seeded noise, blurred, so the occluder
    has features of its own. Truth unchanged: the whole target is still where it was."""
    n = len(clip.frames)
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.integers(0, 256, (64, 64, 3), dtype=np.uint8), (0, 0), 1.5)
    known = [k for k in range(n) if np.all(np.isfinite(clip.corners[k]))]
    frames = list(clip.frames)
    for start, end in stretches:
        k0, k1 = max(1, round(start * n)), min(n, round(end * n))
        for k in range(k0, k1):
            # The target's box where it is known, else the nearest annotated frame's.
            ref = min(known, key=lambda j: abs(j - k))
            x0, y0 = clip.corners[ref].min(axis=0)
            x1, y1 = clip.corners[ref].max(axis=0)
            bw = fraction * (x1 - x0)
            t = (k - k0) / max(1, k1 - k0 - 1)
            left = x0 + t * (x1 - x0 - bw)  # sweeps from the left edge to the right edge
            box = (int(round(left)), int(round(y0)), int(round(left + bw)), int(round(y1)))
            frame = frames[k].copy()
            bx0, by0 = max(0, box[0]), max(0, box[1])
            bx1, by1 = min(frame.shape[1], box[2]), min(frame.shape[0], box[3])
            if bx1 > bx0 and by1 > by0:
                frame[by0:by1, bx0:bx1] = cv2.resize(texture, (bx1 - bx0, by1 - by0), interpolation=cv2.INTER_LINEAR)
            frames[k] = frame
    return replace(clip, frames=frames)


def photometric(clip: Clip, gain: tuple[float, float] = (1.0, 1.0), offset: tuple[float, float] = (0.0, 0.0),
                gamma: tuple[float, float] = (1.0, 1.0)) -> Clip:
    """Light changing linearly over the clip from the first to the second value of each pair:
    I' = clip(255 ((gain I + offset) / 255) ^ gamma). Truth unchanged."""
    n = len(clip.frames)

    def change(k: int, frame: np.ndarray) -> np.ndarray:
        t = k / max(1, n - 1)
        g, o, y = (a + t * (b - a) for a, b in (gain, offset, gamma))
        lut = np.clip(255.0 * (np.clip(g * np.arange(256) + o, 0, 255) / 255.0) ** y, 0, 255).astype(np.uint8)
        return cv2.LUT(frame, lut)

    return _per_frame(clip, change)


def jpeg(clip: Clip, quality: int) -> Clip:
    """Every frame re-encoded as JPEG at ``quality`` (blocking, ringing, lost texture). Truth unchanged."""
    def change(_: int, frame: np.ndarray) -> np.ndarray:
        ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        return cv2.imdecode(data, cv2.IMREAD_COLOR)
    return _per_frame(clip, change)


def keep_frames(clip: Clip, keep: Callable[[int], bool]) -> Clip:
    """Only frames whose 1-based number ``keep`` accepts, frame 1 always: the same motion in
    fewer frames (a lower frame rate, or frames lost in bursts)."""
    index = [k for k in range(len(clip.frames)) if k == 0 or keep(k + 1)]
    return Clip([clip.frames[k] for k in index], clip.corners[index].copy(), clip.scored[index].copy())


def every_kth(clip: Clip, k: int) -> Clip:
    """Frames 1 and every k-th (k, 2k, ...): k times the motion between frames."""
    return keep_frames(clip, lambda number: number % k == 0)


def bursts(clip: Clip, kept: int, dropped: int) -> Clip:
    """``kept`` frames, then ``dropped`` lost, repeating (from frame 2): a stalling link."""
    return keep_frames(clip, lambda number: (number - 2) % (kept + dropped) < kept)


#: The stress benchmark's degradations by name (experiments/stress.py), each clip -> clip.
DEGRADATIONS: dict[str, Callable[[Clip], Clip]] = {
    "clean": lambda c: c,
    "blur 9 px": lambda c: motion_blur(c, 9, seed=1),
    "blur 17 px": lambda c: motion_blur(c, 17, seed=2),
    "blur 25 px": lambda c: motion_blur(c, 25, seed=3),
    "scale 1/2": lambda c: downscale(c, 1 / 2),
    "scale 1/3": lambda c: downscale(c, 1 / 3),
    "walk away x0.4": lambda c: zoom_ramp(c, 0.4),
    "turn 45 deg": lambda c: turn_ramp(c, 45.0),
    "occluded 25 %": lambda c: occlusion(c, 0.25, seed=4),
    "occluded 50 %": lambda c: occlusion(c, 0.5, seed=5),
    "dimming x0.25": lambda c: photometric(c, gain=(1.0, 0.25)),
    "overexposed x2.5": lambda c: photometric(c, gain=(1.0, 2.5)),
    "gamma 0.4-2.5": lambda c: photometric(c, gamma=(0.4, 2.5)),
    "jpeg q10": lambda c: jpeg(c, 10),
    "every 4th frame": lambda c: every_kth(c, 4),
    "bursts 4 kept, 6 lost": lambda c: bursts(c, 4, 6),
    "hand-held combo": lambda c: jpeg(motion_blur(downscale(c, 1 / 2), 7, seed=6), 30),
}
