"""Sub-pixel, drift-free refinement of a homography against the enrolled template
(sparse inverse alignment; hand-written on OpenCV's pyramidal Lucas-Kanade, since OpenCV
offers dense ECC (homography.refine_homography_ecc) but nothing sparse of this kind).

Given H (template -> image) from features or frame-to-frame tracks, the image is warped
back into template pixels, W(x) = I(H x) (cv2.warpPerspective, WARP_INVERSE_MAP). Where H
is right, W equals the template; where it is off by a small correction C (template ->
template), W(x) ~ T(C^-1 x). Lucas-Kanade flow from the template to W at the template's
own corners (Shi-Tomasi, detected once at enrolment) measures that residual point by point:
template point p sits at p' in W, i.e. at H p' in the image. The refined H is the robust
fit of p -> H p' (cv2.findHomography, MAGSAC++). Every correspondence is anchored to the
template, never to the previous frame, so errors do not accumulate (no template drift,
Matthews, Ishikawa & Baker 2004). Feature positions carry about a pixel of localisation
noise each; LK on the template's intensity patterns measures to a tenth of one.

The level: the coarsest level of the template's pyramid (every level halves it) still at
least as fine as the view (the smallest local scale over the template: a foreshortened side
counts); the finest for a view larger than the template. A coarser level throws away detail
the image holds (at a third of the clip's size the level its size nearly matched, a quarter,
gave a 0.99 px median corner error, half gave 0.59: docs/perception.md); a finer one computes
more level pixels than the image has (the finest level, 0.58 px, cost twice the time): a view
seen smaller than the level, warped back, is an upsampled blur of it, and a symmetric blur
does not move the minimum of LK's sum of squared differences, it only flattens it. The limits
of the forward-backward check and of a confirmation are in pixels of the coarser of the level
and the image. A refinement is kept only where it pays: when the template correlates better
(normalised cross-correlation) with the image warped by the refined H than by the one it
started from.

Light: LK assumes the template's intensities; a dimmer, brighter or lower-contrast view
biases every measured residual (it drifted a tracked target 16 px on a clip dimmed to a
quarter). The warped image is brought to the template's light first (gain and bias from
robust, per-cell statistics: exact for a global affine change of light, first order for a
gamma, unmoved by an occluder over part of the target). Blur: a blurred view matches a
coarser level of the template better, so when the chosen level does not align, the next
coarser ones are tried (at most ``fallback_levels``).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np

from services.perception.homography import estimate_homography, project

#: LK window (px) and pyramid levels above the finest (cv2's maxLevel) when aligning from the
#: last frame's homography: the residual is the whole motion between frames (tens of px in a
#: closed loop). Half a window h captures up to about h (2^(L+1) - 1) px over L + 1 levels: 70.
WINDOW_PX, LEVELS = 21, 2

#: told (M, size) before an image is read through cv2.warpPerspective(image, M, size, WARP_INVERSE_MAP)
Prepare = Callable[[np.ndarray, tuple[int, int]], object]


@dataclass
class TemplateLevel:
    """The template at one pyramid level: ``image`` (gray), ``points`` its corners (level pixels),
    ``scale`` = level pixels per template pixel."""

    image: np.ndarray
    points: np.ndarray
    scale: float
    #: what every frame compares with, computed once: the level's centred pixels and their
    #: norm (correlation), and its cells' light statistics (match_light)
    centred: np.ndarray | None = None
    norm_sq: np.float32 = np.float32(0.0)
    light_cells: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.centred, self.norm_sq = _centred(self.image)

    def cell_statistics(self, cells: int) -> tuple[np.ndarray, np.ndarray]:
        """:func:`cell_statistics` of the level's image, computed once per grid."""
        if cells not in self.light_cells:
            self.light_cells[cells] = cell_statistics(self.image, cells)
        return self.light_cells[cells]


def template_levels(gray: np.ndarray, max_points: int = 300, levels: int = 4) -> list[TemplateLevel]:
    """The template's pyramid with Shi-Tomasi corners at each level (computed once per template)."""
    out, image, scale = [], gray, 1.0
    for _ in range(levels):
        if min(image.shape) < 32:
            break
        pts = cv2.goodFeaturesToTrack(image, maxCorners=max_points, qualityLevel=0.01, minDistance=max(4, int(8 * scale)), blockSize=5)
        pts = np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2).astype(np.float32)
        margin = WINDOW_PX // 2
        h, w = image.shape
        inside = (pts[:, 0] >= margin) & (pts[:, 0] < w - margin) & (pts[:, 1] >= margin) & (pts[:, 1] < h - margin)
        out.append(TemplateLevel(image, pts[inside], scale))
        image, scale = cv2.pyrDown(image), scale / 2.0
    return out


def apparent_scale(H: np.ndarray, template_size: tuple[int, int]) -> float:
    """Image pixels per template pixel where the template is seen smallest: the least singular
    value of H's Jacobian over the template's corners and centre (a foreshortened side counts)."""
    w, h = template_size
    at = np.array([(0.0, 0.0), (w, 0.0), (w, h), (0.0, h), (w / 2.0, h / 2.0)])
    # each point and its neighbours one pixel right and down, projected at once
    p = project(H, np.concatenate([at, at + [1.0, 0.0], at + [0.0, 1.0]])).reshape(3, len(at), 2)
    J = np.stack([p[1] - p[0], p[2] - p[0]], axis=2)  # (points, 2, 2): columns d/dx, d/dy
    return float(np.linalg.svd(J, compute_uv=False)[:, -1].min())


def pick_level(levels: list[TemplateLevel], scale: float) -> TemplateLevel:
    """The coarsest level still at least as fine as the target's apparent ``scale`` (the
    finest when the target is seen larger than the template): it discards none of the detail
    the image holds, and computes no more level pixels than that needs."""
    chosen = levels[0]
    for level in levels:
        if level.scale >= scale:
            chosen = level
    return chosen


def _centred(image: np.ndarray) -> tuple[np.ndarray, np.float32]:
    """An image's pixels (float32, flattened) less their mean, and their squared norm."""
    x = image.astype(np.float32).ravel()
    x = x - x.mean()
    return x, x @ x


def _normalised_product(x: np.ndarray, x_norm_sq, image: np.ndarray) -> float:
    y, y_norm_sq = _centred(image)
    return float(x @ y / max(np.sqrt(x_norm_sq * y_norm_sq), 1e-9))


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Normalised cross-correlation of two same-size images (1 = identical up to gain and offset)."""
    return _normalised_product(*_centred(a), b)


def level_correlation(level: TemplateLevel, image: np.ndarray) -> float:
    """:func:`correlation` of ``level``'s image with ``image``, the level's half computed once."""
    return _normalised_product(level.centred, level.norm_sq, image)


@dataclass
class Alignment:
    H: np.ndarray
    template_pts: np.ndarray  # template pixels of the aligned points (inliers)
    image_pts: np.ndarray     # their image pixels
    tracked: int              # points LK followed (before the robust fit)
    refined: bool = True      # False: the given H was confirmed, not changed (module docstring)


def cell_statistics(image: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(means, standard deviations) of ``image``'s ``cells`` x ``cells`` grid (cell edges at
    np.linspace(0, size, cells + 1), as ints), from its integral images: the sums are exact
    integers, so these are cv2.meanStdDev's figures, for all cells in one pass."""
    h, w = image.shape[:2]
    ys, xs = np.linspace(0, h, cells + 1).astype(int), np.linspace(0, w, cells + 1).astype(int)
    total, squares = cv2.integral2(image, sdepth=cv2.CV_64F, sqdepth=cv2.CV_64F)

    def cell_sums(table: np.ndarray) -> np.ndarray:
        corners = table[np.ix_(ys, xs)]
        return corners[1:, 1:] - corners[:-1, 1:] - corners[1:, :-1] + corners[:-1, :-1]

    scale = 1.0 / np.outer(np.diff(ys), np.diff(xs)).astype(np.float64)  # as OpenCV: sums times 1/n
    mean = cell_sums(total) * scale
    sd = np.sqrt(np.maximum(cell_sums(squares) * scale - mean * mean, 0.0))
    return mean.ravel(), sd.ravel()


def light_change(image: np.ndarray, reference: np.ndarray | TemplateLevel, cells: int = 6) -> tuple[float, float] | None:
    """(g, b) that bring ``image`` (uint8) to ``reference``'s light (an image, or a template
    level, whose statistics are computed once), I' = g I + b: the gain g the median over a
    ``cells`` x ``cells`` grid of the cells' standard-deviation ratios, the bias b the median
    of their mean differences; None when no cell is textured in both. Medians over cells, not
    one global mean and deviation: a hidden part of the target (up to half of it) changes its
    cells, not the fit."""
    statistics = reference.cell_statistics if isinstance(reference, TemplateLevel) else functools.partial(cell_statistics, reference)
    rm, rsd = statistics(cells)
    m, sd = cell_statistics(image, cells)
    textured = (sd > 1.0) & (rsd > 1.0)  # a flat cell (a plain occluder, a clipped highlight) says nothing of the gain
    if not textured.any():
        return None
    gain = float(np.median(rsd[textured] / sd[textured]))
    return gain, float(np.median(rm[textured] - gain * m[textured]))


def match_light(image: np.ndarray, reference: np.ndarray | TemplateLevel, cells: int = 6,
                change: tuple[float, float] | None = None) -> np.ndarray:
    """``image`` (uint8) under ``reference``'s light: g I + b of :func:`light_change` (or of
    ``change``, when already measured); ``image`` itself when no cell tells."""
    change = light_change(image, reference, cells) if change is None else change
    if change is None:
        return image
    return cv2.convertScaleAbs(image, alpha=change[0], beta=change[1])


def relighting_changes(image: np.ndarray, change: tuple[float, float] | None) -> bool:
    """Whether relighting ``image`` by ``change`` (g, b) moves any pixel to another grey level:
    |(g - 1) v + b| >= 0.5 at the darkest or brightest pixel v (linear in v: those bound it)."""
    if change is None:
        return False
    low, high, _, _ = cv2.minMaxLoc(image)
    gain, bias = change
    return max(abs((gain - 1.0) * low + bias), abs((gain - 1.0) * high + bias)) >= 0.5


def level_to_template(scale: float) -> np.ndarray:
    """The map from pixels of a pyramid level at ``scale`` (template_levels: cv2.pyrDown
    halves the template per level, output pixel i centred on input pixel 2 i) to template pixels."""
    return np.diag([1.0 / scale, 1.0 / scale, 1.0])


def warp_to_level(level: TemplateLevel, image: np.ndarray, H: np.ndarray, prepare: Prepare | None = None) -> np.ndarray:
    """``image`` seen through H (template -> image) in ``level``'s pixels: W(x) = I(H x).
    ``prepare(M, size)`` is told what is read first (a frame undistorted on demand fills it:
    perception/camera.py)."""
    h, w = level.image.shape
    M = H @ level_to_template(level.scale)
    if prepare is not None:
        prepare(M, (w, h))
    return cv2.warpPerspective(image, M, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)


def _align_at(level: TemplateLevel, image: np.ndarray, H: np.ndarray, min_points: int, fb_max_px: float,
              threshold_px: float, confirm_px: float, relight: bool, view_scale: float,
              warped: np.ndarray | None = None, change: tuple[float, float] | None = None,
              prepare: Prepare | None = None, max_level: int = LEVELS) -> Alignment | None:
    """One attempt at one level (align_to_template); ``relight``: under the template's light
    (``change``, when measured already); ``view_scale``: the target's apparent scale (image px
    per template px); ``warped``: :func:`warp_to_level` of the image, when made already."""
    # The forward-backward and confirmation limits are in pixels of the coarser of the level
    # and the image: a view seen smaller than the level is measured to a fraction of its own
    # pixels, not of the level's (a view at 0.3 on the level at 0.5: 0.25 level px would ask 0.15 image px).
    per_px = max(1.0, level.scale / max(view_scale, 1e-6))
    fb_max_px, confirm_px = fb_max_px * per_px, confirm_px * per_px
    if len(level.points) < min_points:
        return None
    s = level.scale
    # Level pixel x -> template pixel x / s -> image: cv2.pyrDown centres its output pixel i on
    # input pixel 2 i (its 5x5 kernel), not on the middle of the pair (2 i + 0.5, as a box
    # filter would); the centre convention shifted every coarse-level fit by 0.5 / s - 0.5
    # template px (tests/perception/test_alignment.py).
    from_level = level_to_template(s)
    H_level = H @ from_level
    h, w = level.image.shape
    warped = warp_to_level(level, image, H, prepare) if warped is None else warped
    if relight:
        warped = match_light(warped, level, change=change)
    params = dict(winSize=(WINDOW_PX, WINDOW_PX), maxLevel=max_level, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    p0 = level.points.reshape(-1, 1, 2)
    p1, status, _ = cv2.calcOpticalFlowPyrLK(level.image, warped, p0, None, **params)
    back, status_b, _ = cv2.calcOpticalFlowPyrLK(warped, level.image, p1, None, **params)
    p1, back = p1.reshape(-1, 2), back.reshape(-1, 2)
    good = (status.ravel() == 1) & (status_b.ravel() == 1) & (np.linalg.norm(back - level.points, axis=1) < fb_max_px)
    good &= np.all(np.isfinite(p1), axis=1) & (p1[:, 0] >= 0) & (p1[:, 0] < w) & (p1[:, 1] >= 0) & (p1[:, 1] < h)
    if good.sum() < min_points:
        return None
    template_pts = project(from_level, level.points[good])
    image_pts = project(H_level, p1[good])
    fit = estimate_homography(template_pts, image_pts, "magsac", threshold_px, min_inliers=min_points)
    if fit is None:
        return None
    # Only where it pays: the template must match the image better under the refined H.
    # (NCC is blind to gain and bias: no relighting needed here)
    refined = warp_to_level(level, image, fit.H, prepare)
    if level_correlation(level, refined) > level_correlation(level, warped):
        return Alignment(fit.H, template_pts[fit.inliers], image_pts[fit.inliers], int(good.sum()))
    residual = np.linalg.norm(p1[good][fit.inliers] - level.points[good][fit.inliers], axis=1)
    if float(np.median(residual)) < confirm_px:
        return Alignment(H, template_pts[fit.inliers], project(H, template_pts[fit.inliers]), int(good.sum()), refined=False)
    return None


def align_to_template(levels: list[TemplateLevel], image: np.ndarray, H: np.ndarray, min_points: int = 12,
                      fb_max_px: float = 0.5, threshold_px: float = 1.0, confirm_px: float = 0.25,
                      fallback_levels: int = 1, prepare: Prepare | None = None, max_level: int = LEVELS) -> Alignment | None:
    """H refined against the template or confirmed by it (module docstring), or None when too
    few points align (the caller keeps the unrefined H). ``image`` gray, full frame.

    Attempts in order of what they assume, each only when the one before did not align: the
    level the target's size asks for (pick_level), as it is; the same under the template's
    light, unless relighting moves no pixel to another grey level (the same attempt again);
    then up to ``fallback_levels`` coarser levels under the template's light (a blurred view).
    The level's warp of the image is made once for its two attempts. (Relighting first
    wherever the light differs measurably saves a third of the attempts on the realistic
    sim's frames but lost 5 of 25 frames of the occluded-50 % stress case: docs/perception.md.)
    ``max_level``: LK's pyramid levels above the finest, from the residual H may have (LEVELS
    for the last frame's H; fewer for an H fitted to this frame's points: Perception._estimate)."""
    if not levels:
        return None
    template_size = (levels[0].image.shape[1], levels[0].image.shape[0])
    view_scale = apparent_scale(H, template_size)
    matched = pick_level(levels, view_scale)
    first = next(i for i, level in enumerate(levels) if level is matched)
    warped = warp_to_level(matched, image, H, prepare) if len(matched.points) >= min_points else None
    aligned = _align_at(matched, image, H, min_points, fb_max_px, threshold_px, confirm_px, False, view_scale, warped,
                        prepare=prepare, max_level=max_level)
    if aligned is None and warped is not None:
        change = light_change(warped, matched)
        if relighting_changes(warped, change):
            aligned = _align_at(matched, image, H, min_points, fb_max_px, threshold_px, confirm_px, True, view_scale,
                                warped, change, prepare, max_level)
    for level in levels[first + 1:first + 1 + fallback_levels]:
        if aligned is not None:
            break
        aligned = _align_at(level, image, H, min_points, fb_max_px, threshold_px, confirm_px, True, view_scale,
                            prepare=prepare, max_level=max_level)
    return aligned
