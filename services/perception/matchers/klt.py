"""KLT: pyramidal Lucas-Kanade tracking of template-anchored points between frames
(thesis 3.2.4; Bouguet's pyramidal implementation, cv2.calcOpticalFlowPyrLK).

Each track carries the template pixel it belongs to, so the tracked points are
correspondences for the homography exactly like descriptor matches. Tracks are
seeded from a homography (Shi-Tomasi corners inside the projected template, mapped
back to template pixels by H^-1) and pruned by a forward-backward check (Kalal et al.
2010) and by the homography's inlier mask. The pipeline re-initialises them from a
descriptor matcher when too few survive or the inlier ratio drops, and re-seeded from
the current homography when they thin out or cover too little of the template (pipeline.py).

Both frames are cropped to the tracks' bounding box grown by LK's capture range (half the
window at the coarsest level, plus a window): a point that moves farther between two frames
is lost by the pyramid anyway, and the pyramids of the crop cost a fraction of the frame's
(the target is a fifth of a 640x480 frame; building the four full-frame pyramids of a
forward-backward check was most of a tracked frame's 35-40 ms on two cores).
"""
from __future__ import annotations

import cv2
import numpy as np

from services.perception.homography import project
from services.perception.matchers.base import Correspondences
from services.perception.template import Template

#: the seed's box around the projected template: the mask's 7x7 erosion keeps corners 3 px inside
#: the polygon, and the corner map there reads 2 px around (3x3 Sobel, 3x3 window) and its local
#: maxima 1 px: every pixel the detector reads for a corner lies within the box, and the crop's
#: own border handling never reaches one
SEED_MARGIN_PX = 4



def grid_coverage(template_pts: np.ndarray, template_size: tuple[int, int], cells: int = 4) -> float:
    """Share of a ``cells`` x ``cells`` grid over the template holding at least one of the
    points ``template_pts`` (N, 2, template pixels)."""
    if len(template_pts) == 0:
        return 0.0
    w, h = template_size
    ij = np.floor(np.asarray(template_pts) / [w / cells, h / cells]).astype(int).clip(0, cells - 1)
    return np.count_nonzero(np.bincount(ij[:, 1] * cells + ij[:, 0], minlength=cells * cells)) / float(cells * cells)

class KltTracker:
    name = "klt"

    def __init__(self, max_tracks: int = 200, window: int = 15, levels: int = 3, fb_max_px: float = 1.0):
        self.max_tracks, self.window, self.levels, self.fb_max_px = max_tracks, window, levels, fb_max_px
        self.prev: np.ndarray | None = None
        self.points = np.zeros((0, 2), np.float32)
        self.template_pts = np.zeros((0, 2))
        self.seeded = 0
        self.seeded_coverage = 0.0

    @property
    def active(self) -> bool:
        return self.prev is not None and len(self.points) > 0

    def reset(self) -> None:
        self.prev, self.points, self.template_pts, self.seeded = None, np.zeros((0, 2), np.float32), np.zeros((0, 2)), 0
        self.seeded_coverage = 0.0

    def seed(self, template: Template, image: np.ndarray, H: np.ndarray) -> int:
        """Start tracks on ``image`` (gray, full frame) where H (template -> image) puts the template."""
        quad = project(H, template.corners)
        if not np.all(np.isfinite(quad)):
            self.reset()
            return 0
        # Only the projected template's box grown by SEED_MARGIN_PX is read (the whole frame's
        # corner map was most of a seed's cost): the same corners in the same order, as each is a
        # local maximum of the same map, ranked by value then raster order, thinned by distance.
        # A box under 8 px holds no pixel the 7x7 erosion leaves (the template sliver is under 4 px).
        polygon = np.rint(quad).astype(np.int32)
        height, width = image.shape[:2]
        (x0, y0), (x1, y1) = np.maximum(polygon.min(axis=0) - SEED_MARGIN_PX, 0), polygon.max(axis=0) + SEED_MARGIN_PX + 1
        x1, y1 = min(int(x1), width), min(int(y1), height)
        if x1 - x0 < 8 or y1 - y0 < 8:
            self.reset()
            return 0
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillConvexPoly(mask, polygon - np.array([x0, y0], np.int32), 255)
        mask = cv2.erode(mask, np.ones((7, 7), np.uint8))
        pts = cv2.goodFeaturesToTrack(image[y0:y1, x0:x1], maxCorners=self.max_tracks, qualityLevel=0.01, minDistance=6, mask=mask)
        if pts is None:
            self.reset()
            return 0
        pts = pts.reshape(-1, 2).astype(np.float32) + np.array([x0, y0], np.float32)
        tpl = project(np.linalg.inv(H), pts)
        w, h = template.size
        inside = np.all(np.isfinite(tpl), axis=1) & (tpl[:, 0] >= 0) & (tpl[:, 0] < w) & (tpl[:, 1] >= 0) & (tpl[:, 1] < h)
        self.prev, self.points, self.template_pts = image, pts[inside], tpl[inside]
        self.seeded = int(inside.sum())
        self.seeded_coverage = self.coverage(template.size)
        return self.seeded

    def coverage(self, template_size: tuple[int, int], cells: int = 4) -> float:
        """Share of a ``cells`` x ``cells`` grid over the template holding at least one track.
        Tracks die where the target is hidden or blurred and survive elsewhere: a count can
        stay high while the tracks shrink to one corner of the target (an occluder that swept
        across it leaves them on the side it passed last), and a fit from one corner
        extrapolates badly to the rest."""
        return grid_coverage(self.template_pts, template_size, cells)

    def start_from_template(self, template: Template) -> int:
        """Tracks on the template itself (a cold start for an image pair: the template is the previous frame)."""
        return self.seed(template, template.image, np.eye(3))

    def track(self, image: np.ndarray) -> Correspondences:
        """Move the tracks into ``image``; returns the surviving correspondences."""
        if not self.active or self.prev.shape != image.shape:
            self.reset()
            return Correspondences.empty(0)
        params = dict(winSize=(self.window, self.window), maxLevel=self.levels,
                      criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
        x0, y0, x1, y1 = self.crop(image.shape)
        offset = np.array([x0, y0], np.float32)
        prev, cur = self.prev[y0:y1, x0:x1], image[y0:y1, x0:x1]
        start = (self.points - offset).reshape(-1, 1, 2)
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(prev, cur, start, None, **params)
        back, status_b, _ = cv2.calcOpticalFlowPyrLK(cur, prev, nxt, None, **params)
        nxt, back = nxt.reshape(-1, 2) + offset, back.reshape(-1, 2) + offset
        fb = np.linalg.norm(back - self.points, axis=1)
        good = (status.ravel() == 1) & (status_b.ravel() == 1) & (fb < self.fb_max_px) & np.all(np.isfinite(nxt), axis=1)
        self.prev, self.points, self.template_pts = image, nxt[good].astype(np.float32), self.template_pts[good]
        return Correspondences(self.template_pts.copy(), self.points.astype(np.float64), len(self.points))

    def crop(self, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1): the tracks' bounding box grown by LK's capture range, in the frame."""
        margin = self.window * 2 ** self.levels // 2 + self.window
        (x0, y0), (x1, y1) = np.floor(self.points.min(axis=0)) - margin, np.ceil(self.points.max(axis=0)) + margin
        height, width = shape[:2]
        return max(0, int(x0)), max(0, int(y0)), min(width, int(x1)), min(height, int(y1))

    def keep(self, mask: np.ndarray) -> None:
        """Drop the tracks the homography rejected."""
        self.points, self.template_pts = self.points[mask], self.template_pts[mask]
