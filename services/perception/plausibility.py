"""Is a homography a plausible view of the target in this frame? The checks beyond the
geometry of homography.check_homography (which refuses what no camera can see): what a
camera can see but this target, in this frame, cannot be.

- corners far outside the image: every projected template corner must lie within the
  image grown by ``outside_margin`` of its width and height on each side (a target partly
  out of view keeps its corners near the border; a wrong consensus throws them off by many
  image sizes);
- a jump from the last frame: between consecutive detections the projected area may change
  by at most ``max_area_change`` (either way) and the aspect ratio of the quad (mean width
  over mean height) by at most ``max_aspect_change``; a person walking does neither in a
  frame time. After a frame without a detection nothing is compared (the target may
  re-appear anywhere);
- too few inliers for the template: at least ``inlier_floor`` = max(min_inliers,
  min_inlier_fraction x the template's feature count): a consensus of 31 on a template of
  3000 features is a coincidence, on one of 40 it is the target.
"""
from __future__ import annotations

import math

import numpy as np

from services.perception.homography import NEXT_CORNER


def quad_area(quad: np.ndarray) -> float:
    """Area of a quadrilateral (shoelace), px^2."""
    x, y = np.asarray(quad, dtype=float).reshape(4, 2).T
    return 0.5 * abs(float(np.dot(x, y[NEXT_CORNER]) - np.dot(y, x[NEXT_CORNER])))


def quad_aspect(quad: np.ndarray) -> float:
    """Mean length of the top and bottom sides over the mean of the left and right ones."""
    q = np.asarray(quad, dtype=float).reshape(4, 2)
    side = np.linalg.norm(q[NEXT_CORNER] - q, axis=1)
    return float((side[0] + side[2]) / max(side[1] + side[3], 1e-9))


def inlier_floor(template_features: int, min_inliers: int, min_inlier_fraction: float) -> int:
    """Fewest inliers a detection of a template with ``template_features`` features needs."""
    return max(int(min_inliers), int(math.ceil(min_inlier_fraction * max(0, template_features))))


def implausible(quad: np.ndarray, image_size: tuple[int, int], previous: np.ndarray | None = None,
                outside_margin: float = 0.5, max_area_change: float = 2.0, max_aspect_change: float = 1.5) -> str | None:
    """Why the projected template corners ``quad`` (4, 2) cannot be the target in an image of
    ``image_size`` (width, height), given the last frame's quad ``previous``; None if plausible."""
    q = np.asarray(quad, dtype=float).reshape(4, 2)
    width, height = image_size
    low = np.array([-outside_margin * width, -outside_margin * height])
    high = np.array([(1 + outside_margin) * width, (1 + outside_margin) * height])
    if not np.all(np.isfinite(q)) or np.any(q < low) or np.any(q > high):
        worst = float(np.max(np.maximum(low - q, q - high))) if np.all(np.isfinite(q)) else math.inf
        return f"template corners {worst:.0f} px beyond the image's {outside_margin:.0%} margin"
    if previous is None:
        return None
    area, before = quad_area(q), quad_area(previous)
    if before > 0 and not (1.0 / max_area_change <= area / before <= max_area_change):
        return f"projected area jumped x{area / before:.2f} from the last frame (limit x{max_area_change:g})"
    aspect, was = quad_aspect(q), quad_aspect(previous)
    if was > 0 and not (1.0 / max_aspect_change <= aspect / was <= max_aspect_change):
        return f"aspect ratio jumped x{aspect / was:.2f} from the last frame (limit x{max_aspect_change:g})"
    return None
