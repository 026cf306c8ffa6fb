"""How well the matched part of the target determines where its corners are, and the motion
model its points can carry: the richest of a full homography, an affine or a similarity
change of the last frame's homography whose corners the points place within a bound.

A homography fitted to points on a small part of the target (the rest hidden by a passer-by,
blurred, or without texture) fits them well and extrapolates badly: 16 points along one
edge of a half-hidden target put its far corners 20-45 px off on a real clip, with every
residual under a pixel. First-order error propagation says how badly, from the points'
layout alone: for a model with parameters h fitted by least squares to points with
independent image noise of standard deviation sigma, cov(h) = sigma^2 (J^T J)^-1 (J the
Jacobian of the projected points with respect to h), and the projected corners c_j have
cov(c_j) = J_j cov(h) J_j^T. The expected RMS corner distance (POT's alignment error) is
sigma times the ``corner_gain`` sqrt(mean_j trace(J_j (J^T J)^-1 J_j^T)): 0.5 for 270 points
spread over the whole template, over 10 for a cluster on a tenth of it.

Between two frames the perspective part of the view changes least (a person walking turns
slowly; the camera's motion is mostly translation, roll and distance), so when the full
homography is undetermined the points can still carry a change of the last frame's
homography H_prior: H = M H_prior with M an affine (6 parameters) or a similarity (4:
translation, rotation, scale) of the image. Fewer parameters extrapolate with a far smaller
gain; the perspective stays the last frame's until the points spread again.
(Hand-written: OpenCV fits these models, cv2.estimateAffine2D and estimateAffinePartial2D,
but gives no covariance of a fit.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from services.perception.homography import project

#: the motion models, richest first: parameters of each
MODELS = {"homography": 8, "affine": 6, "similarity": 4}


def _normaliser(points: np.ndarray) -> np.ndarray:
    """Hartley's normalisation: centroid to the origin, mean distance sqrt(2)."""
    c = points.mean(axis=0)
    spread = float(np.mean(np.linalg.norm(points - c, axis=1)))
    s = math.sqrt(2.0) / max(spread, 1e-12)
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _jacobian(model: str, points: np.ndarray, H: np.ndarray) -> np.ndarray:
    """(2N, k) Jacobian of the points mapped by the model at H (parameters of H's own form:
    the homography with h33 = 1; an affine or similarity map) with respect to its parameters."""
    x, y = points[:, 0], points[:, 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    if model == "homography":
        w = H[2, 0] * x + H[2, 1] * y + 1.0
        u = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / w
        v = (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / w
        ju = np.stack([x, y, one, zero, zero, zero, -u * x, -u * y], axis=1) / w[:, None]
        jv = np.stack([zero, zero, zero, x, y, one, -v * x, -v * y], axis=1) / w[:, None]
    elif model == "affine":
        ju = np.stack([x, y, one, zero, zero, zero], axis=1)
        jv = np.stack([zero, zero, zero, x, y, one], axis=1)
    elif model == "similarity":  # u = a x - b y + tx, v = b x + a y + ty
        ju = np.stack([x, -y, one, zero], axis=1)
        jv = np.stack([y, x, zero, one], axis=1)
    else:
        raise ValueError(f"model {model!r}: use one of {', '.join(MODELS)}")
    return np.vstack([ju, jv])


def corner_gain(model: str, points: np.ndarray, corners: np.ndarray, H: np.ndarray | None = None) -> float:
    """Expected RMS error of ``corners`` mapped by a ``model`` fitted to ``points`` (N, 2, in
    the model's input coordinates), per pixel of independent point noise (module docstring);
    ``H`` the fitted homography (its Jacobian depends on it; unused by the linear models).
    Infinite when the points cannot determine the model (too few, collinear, coincident)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    corners = np.asarray(corners, dtype=float).reshape(-1, 2)
    if len(points) * 2 < MODELS[model] or not np.all(np.isfinite(points)):
        return math.inf
    T = _normaliser(points)
    # In normalised coordinates: the same model, better conditioned (the gain is invariant).
    Hn = (np.eye(3) if H is None else np.asarray(H, dtype=float)) @ np.linalg.inv(T)
    Hn = Hn / Hn[2, 2]
    J = _jacobian(model, project(T, points), Hn)
    normal = J.T @ J
    if np.linalg.cond(normal) > 1e12:
        return math.inf
    Jc = _jacobian(model, project(T, corners), Hn)
    n = len(corners)
    # trace(Jc_j N^-1 Jc_j^T) summed over both rows of every corner
    total = float(np.einsum("ij,ji->", Jc, np.linalg.solve(normal, Jc.T)))
    return math.sqrt(max(total, 0.0) / n) if math.isfinite(total) else math.inf


@dataclass
class Supported:
    """The model the points carry: ``H`` (template -> image), its ``model`` name, the
    expected RMS corner error ``corner_error_px`` and the ``inliers`` (mask over the points)."""

    H: np.ndarray
    model: str
    corner_error_px: float
    inliers: np.ndarray


def fit_update(model: str, template_pts: np.ndarray, image_pts: np.ndarray, H_prior: np.ndarray,
               threshold_px: float) -> tuple[np.ndarray, np.ndarray] | None:
    """H = M H_prior with M an ``model`` ("affine" or "similarity") of the image, fitted
    robustly (RANSAC at ``threshold_px``) to H_prior's projections of ``template_pts`` ->
    ``image_pts``; (H, inlier mask), or None."""
    prior = project(H_prior, template_pts).astype(np.float32)
    target = np.asarray(image_pts, dtype=np.float32)
    estimate = cv2.estimateAffine2D if model == "affine" else cv2.estimateAffinePartial2D
    M, mask = estimate(prior, target, method=cv2.RANSAC, ransacReprojThreshold=threshold_px, refineIters=10)
    if M is None or mask is None or not np.all(np.isfinite(M)):
        return None
    return np.vstack([M, [0.0, 0.0, 1.0]]) @ H_prior, mask.ravel().astype(bool)


def supported_model(H: np.ndarray, template_pts: np.ndarray, image_pts: np.ndarray, corners: np.ndarray,
                    H_prior: np.ndarray | None, sigma_px: float, bound_px: float, threshold_px: float) -> Supported | None:
    """The richest model (homography, then an affine or similarity change of ``H_prior``) whose
    corners the inlier correspondences ``template_pts`` -> ``image_pts`` of the homography ``H``
    place within ``bound_px`` (expected RMS error for ``sigma_px`` of point noise); None when
    none does (without a prior, only the homography is tried)."""
    gain = corner_gain("homography", template_pts, corners, H)
    if sigma_px * gain <= bound_px:
        return Supported(H, "homography", sigma_px * gain, np.ones(len(template_pts), bool))
    if H_prior is None:
        return None
    prior_corners = project(H_prior, corners)
    for model in ("affine", "similarity"):
        fit = fit_update(model, template_pts, image_pts, H_prior, threshold_px)
        if fit is None:
            continue
        H_model, inliers = fit
        gain = corner_gain(model, project(H_prior, template_pts[inliers]), prior_corners)
        if sigma_px * gain <= bound_px:
            return Supported(H_model, model, sigma_px * gain, inliers)
    return None
