"""Robust template-to-image homography and its sanity checks (thesis 3.3, 3.4).

The thesis fits H with RANSAC over 4-point DLT and re-fits on the consensus set
(appendix C.1); OpenCV's ``findHomography`` does exactly that (``method="ransac"``,
followed by a Levenberg-Marquardt refinement on the inliers). ``method="magsac"``
uses OpenCV's USAC framework with MAGSAC++ scoring, which needs no hand-tuned
inlier threshold and is the default of the live pipeline.

A homography that maps the template to something no camera can see (mirrored,
near-singular, crossing the vanishing line, collapsed to a sliver) is refused with
a reason instead of being turned into a bogus pose.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

METHODS = {"ransac": cv2.RANSAC, "magsac": cv2.USAC_MAGSAC, "lmeds": cv2.LMEDS}

#: Fewest correspondences accepted for a homography (4 is the DLT minimum; fewer than 8
#: inliers leaves RANSAC no redundancy to reject a wrong consensus, thesis 4.2 leaves such trials out).
MIN_INLIERS = 8


@dataclass
class HomographyFit:
    """A robust fit: ``H`` maps template pixels to image pixels; ``inliers`` is a boolean mask."""

    H: np.ndarray
    inliers: np.ndarray
    n_matches: int

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def homogeneous(points: np.ndarray) -> np.ndarray:
    """Points (N, 2) as rows (x, y, 1), float64 (the array np.c_[p, ones] makes, without its
    index machinery: a tenth of the time, and perception projects a dozen sets a frame)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = np.empty((len(p), 3))
    out[:, :2] = p
    out[:, 2] = 1.0
    return out


def project(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, 2) mapped by H, dehomogenised."""
    q = homogeneous(points) @ np.asarray(H, dtype=np.float64).T
    return q[:, :2] / q[:, 2:3]


#: each corner's next one round a quadrilateral (np.roll(q, -1, axis=0) without its generality's cost)
NEXT_CORNER = [1, 2, 3, 0]


def corners_of(width: float, height: float) -> np.ndarray:
    """Template corners in pixel coordinates, clockwise in image axes (y down)."""
    return np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])


def check_homography(H: np.ndarray, template_size: tuple[float, float], min_area_px: float = 16.0) -> str | None:
    """Why ``H`` (template -> image) is not a plausible view of the planar template, or None.

    Refuses: non-finite entries; near-singular matrices (condition number above 1e8);
    template corners on or behind the vanishing line (w <= 0, i.e. points behind the
    camera); a mirrored or non-convex projected quadrilateral (the back of a plane is
    never seen through itself); a projected area under ``min_area_px``.
    """
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        return "non-finite homography"
    singular = np.linalg.svd(H, compute_uv=False)
    if singular[-1] <= 0 or singular[0] / singular[-1] > 1e8:
        return "near-singular homography"
    width, height = template_size
    corners = corners_of(width, height)
    w = homogeneous(corners) @ H.T
    # All corners must have the same sign of w (no corner beyond the horizon); the
    # overall sign of H is arbitrary, so compare with the first.
    if np.any(w[:, 2] * np.sign(w[0, 2]) <= 1e-12 * np.abs(w[:, 2]).max()) or w[0, 2] == 0:
        return "template crosses the vanishing line (points behind the camera)"
    quad = w[:, :2] / w[:, 2:3]
    edges = quad[NEXT_CORNER] - quad
    turns = edges[:, 0] * edges[NEXT_CORNER, 1] - edges[:, 1] * edges[NEXT_CORNER, 0]
    # The template corners turn clockwise on screen (positive cross products in y-down axes).
    if np.any(turns <= 0):
        return "mirrored or non-convex projection"
    area = 0.5 * abs(np.dot(quad[:, 0], quad[NEXT_CORNER, 1]) - np.dot(quad[:, 1], quad[NEXT_CORNER, 0]))
    if area < min_area_px:
        return f"projected template too small ({area:.1f} px^2)"
    return None


def estimate_homography(
    template_pts: np.ndarray,
    image_pts: np.ndarray,
    method: str = "magsac",
    threshold_px: float = 3.0,
    confidence: float = 0.999,
    max_iters: int = 2000,
    min_inliers: int = MIN_INLIERS,
) -> HomographyFit | None:
    """Robust H with ``image ~ H @ template``; None when there is no trustworthy fit.

    Non-finite correspondences are dropped before fitting (they are counted as
    matches, never as inliers). ``threshold_px`` is RANSAC's reprojection threshold
    (MAGSAC++ treats it as the upper bound of the noise scale).
    """
    src = np.asarray(template_pts, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(image_pts, dtype=np.float64).reshape(-1, 2)
    if src.shape != dst.shape:
        raise ValueError(f"correspondence arrays differ: {src.shape} vs {dst.shape}")
    n = len(src)
    finite = np.all(np.isfinite(src), axis=1) & np.all(np.isfinite(dst), axis=1)
    if finite.sum() < max(4, min_inliers):
        return None
    if method not in METHODS:
        raise ValueError(f"unknown homography method {method!r}; use one of {sorted(METHODS)}")
    H, mask = cv2.findHomography(
        src[finite], dst[finite], METHODS[method], threshold_px, maxIters=max_iters, confidence=confidence
    )
    if H is None or mask is None:
        return None
    inliers = np.zeros(n, dtype=bool)
    inliers[np.flatnonzero(finite)] = mask.ravel().astype(bool)
    if inliers.sum() < min_inliers or not np.all(np.isfinite(H)):
        return None
    return HomographyFit(H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H, inliers, n)


def refine_homography_ecc(template_gray: np.ndarray, image_gray: np.ndarray, H: np.ndarray, iterations: int = 50) -> np.ndarray:
    """Photometric refinement of H (template -> image) by maximising the enhanced correlation
    coefficient (Evangelidis & Psarakis 2008, cv2.findTransformECC, MOTION_HOMOGRAPHY).

    Feature positions carry about a pixel of localisation error under strong affine
    distortion, which the homography extrapolates to the template's corners; aligning
    intensities removes most of it. Returns H unchanged when ECC fails to converge or
    moves the template corners by more than 10 px (a sign it slid to another optimum).
    """
    try:
        _, W = cv2.findTransformECC(
            image_gray.astype(np.float32), template_gray.astype(np.float32),
            np.linalg.inv(H).astype(np.float32), cv2.MOTION_HOMOGRAPHY,
            (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, 1e-6), None, 5,
        )
    except cv2.error:
        return H
    refined = np.linalg.inv(W.astype(np.float64))
    refined /= refined[2, 2]
    h, w = template_gray.shape[:2]
    corners = corners_of(w, h)
    if check_homography(refined, (w, h)) or np.max(np.linalg.norm(project(refined, corners) - project(H, corners), axis=1)) > 10:
        return H
    return refined
