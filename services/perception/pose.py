"""Pose of the planar template from the template-to-image homography (thesis 3.3).

Conventions. The template is a fronto-parallel image of a plane whose metric scale
is known: template pixel (u, v) is the plane point

    X = (u - ox) * s,  Y = (v - oy) * s,  Z = 0        (s metres per template pixel,
                                                     (ox, oy) the template centre)

The pose (R, t) maps plane points into the camera optical frame (x right, y down,
z forward): X_cam = R X_plane + t, so ``t`` is the template centre in the camera
frame (``tz`` its range) and R's third column the plane normal pointing away from
the camera. Angles follow R = Ry(yaw) Rx(pitch) Rz(roll): yaw about the camera's
y axis (thesis eq. 3.3.12, phi = atan(r13 / r33)), pitch about x, roll about z.

With A the template-pixel-from-plane map, G = H A is the plane-to-image homography
and K^-1 G = lambda [r1 r2 t] (H = K (R + t n^T) K^-1 with n = (0, 0, 1), eq. 3.3.4).

Methods:

- ``thesis`` (eqs 3.3.5-3.3.12): scale K^-1 G so that its first two columns have unit
  length (one scale, the geometric mean of their norms), sign such that the plane is in
  front of the camera; r1 = h1, r2 = h2 (3.3.7-3.3.8), r3 = r1 x r2 (3.3.10); t from
  the third column (3.3.9, 3.3.11). No orthonormalisation, as in the thesis.
- ``best``: planar PnP on the homography's inlier correspondences (OpenCV's IPPE,
  Collins & Bartoli 2014, which returns both solutions of the planar ambiguity),
  solution chosen by reprojection error (and, when the two are nearly equally good, by
  closeness to a prior rotation if given), then Levenberg-Marquardt refinement of the
  reprojection error (cv2.solvePnPRefineLM): the maximum-likelihood pose under
  Gaussian pixel noise. Without the correspondences it falls back to the exact
  orthonormal decomposition of G (closest rotation to [h1 h2 h1 x h2] by SVD).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

POSE_METHODS = ("thesis", "best")


class PoseError(ValueError):
    """The homography does not describe a plane in front of the camera."""


@dataclass(frozen=True)
class PlaneFrame:
    """Metric frame of the template plane: ``scale_m_per_px`` and centre (ox, oy) in template pixels."""

    scale_m_per_px: float
    origin_px: tuple[float, float]

    def A(self) -> np.ndarray:
        """Template pixel from plane coordinates (X, Y, 1) in metres."""
        s = self.scale_m_per_px
        return np.array([[1.0 / s, 0.0, self.origin_px[0]], [0.0, 1.0 / s, self.origin_px[1]], [0.0, 0.0, 1.0]])

    def to_plane(self, template_px: np.ndarray) -> np.ndarray:
        """Template pixels (N, 2) -> plane points (N, 3) in metres, Z = 0."""
        p = np.asarray(template_px, dtype=np.float64).reshape(-1, 2)
        xy = (p - np.asarray(self.origin_px)) * self.scale_m_per_px
        return np.c_[xy, np.zeros(len(xy))]


@dataclass(frozen=True)
class Pose:
    R: np.ndarray  # 3x3, plane axes in the camera frame (not orthonormal for method "thesis")
    t: np.ndarray  # template centre in the camera frame, metres

    @property
    def tx(self) -> float:
        return float(self.t[0])

    @property
    def ty(self) -> float:
        return float(self.t[1])

    @property
    def tz(self) -> float:
        return float(self.t[2])

    @property
    def angles(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in radians."""
        return euler_from_matrix(self.R)

    def as_dict(self) -> dict:
        roll, pitch, yaw = self.angles
        return {"tx": self.tx, "ty": self.ty, "tz": self.tz, "roll": roll, "pitch": pitch, "yaw": yaw}


def matrix_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Ry(yaw) Rx(pitch) Rz(roll)."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return Ry @ Rx @ Rz


def euler_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of R = Ry(yaw) Rx(pitch) Rz(roll).

    yaw = atan(r13 / r33) (eq. 3.3.12, atan2 keeps the quadrant), pitch = asin(-r23),
    roll = atan2(r21, r22). Works on the non-orthonormal R of the thesis method too.
    """
    R = np.asarray(R, dtype=np.float64)
    yaw = math.atan2(R[0, 2], R[2, 2])
    pitch = math.asin(max(-1.0, min(1.0, -R[1, 2])))
    roll = math.atan2(R[1, 0], R[1, 1])
    return roll, pitch, yaw


def _normalised_columns(H: np.ndarray, K: np.ndarray, frame: PlaneFrame) -> np.ndarray:
    """K^-1 H A scaled so that its first two columns have unit (geometric-mean) length and
    the plane origin lies in front of the camera (eqs 3.3.5-3.3.6)."""
    if not (np.all(np.isfinite(H)) and np.all(np.isfinite(K))):
        raise PoseError("non-finite homography or camera matrix")
    M = np.linalg.solve(K, np.asarray(H, dtype=np.float64) @ frame.A())
    n1, n2 = np.linalg.norm(M[:, 0]), np.linalg.norm(M[:, 1])
    if not (n1 > 1e-12 and n2 > 1e-12) or max(n1, n2) / min(n1, n2) > 1e3:
        raise PoseError("degenerate homography columns")
    M = M / math.sqrt(n1 * n2)
    if M[2, 2] < 0:  # overall sign of H is arbitrary: put the plane origin in front (tz > 0)
        M = -M
    if M[2, 2] <= 1e-9:
        raise PoseError("template origin is not in front of the camera")
    return M


def pose_thesis(H: np.ndarray, K: np.ndarray, frame: PlaneFrame) -> Pose:
    """Fronto-parallel decomposition, eqs 3.3.5-3.3.11."""
    M = _normalised_columns(H, K, frame)
    r1, r2 = M[:, 0], M[:, 1]
    r3 = np.cross(r1, r2)
    return Pose(np.column_stack([r1, r2, r3]), M[:, 2].copy())


def _closest_rotation(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def pose_orthonormal(H: np.ndarray, K: np.ndarray, frame: PlaneFrame) -> Pose:
    """Decomposition with the rotation projected onto SO(3) (Zhang 2000); fallback of ``best``."""
    M = _normalised_columns(H, K, frame)
    R = _closest_rotation(np.column_stack([M[:, 0], M[:, 1], np.cross(M[:, 0], M[:, 1])]))
    return Pose(R, M[:, 2].copy())


def _reprojection_rms(object_pts, image_pts, rvec, tvec, K) -> float:
    projected, _ = cv2.projectPoints(object_pts, rvec, tvec, K, None)
    return float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - image_pts) ** 2, axis=1))))


def pose_best(
    H: np.ndarray,
    K: np.ndarray,
    frame: PlaneFrame,
    template_pts: np.ndarray | None = None,
    image_pts: np.ndarray | None = None,
    prior_R: np.ndarray | None = None,
) -> Pose:
    """IPPE + LM refinement on the inlier correspondences (see module docstring)."""
    fallback = pose_orthonormal(H, K, frame)
    if template_pts is None or image_pts is None or len(template_pts) < 4:
        return fallback
    obj = frame.to_plane(template_pts)
    img = np.asarray(image_pts, dtype=np.float64).reshape(-1, 2)
    ok, rvecs, tvecs, errors = cv2.solvePnPGeneric(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok or not rvecs:
        return fallback
    candidates = []
    for rvec, tvec in zip(rvecs, tvecs):
        rvec, tvec = rvec.astype(np.float64).reshape(3, 1), tvec.astype(np.float64).reshape(3, 1)
        if tvec[2, 0] <= 0:
            continue
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
        R = cv2.Rodrigues(rvec)[0]
        # The visible face: the plane normal (R's third column) must point away from the camera.
        if float(R[:, 2] @ tvec.ravel()) <= 0:
            continue
        candidates.append((_reprojection_rms(obj, img, rvec, tvec, K), R, tvec.ravel()))
    if not candidates:
        return fallback
    candidates.sort(key=lambda c: c[0])
    if prior_R is not None and len(candidates) > 1 and candidates[1][0] < 1.2 * candidates[0][0] + 1e-9:
        # An ambiguous pair (small or distant target): keep the one closer to the prior.
        candidates[:2] = sorted(candidates[:2], key=lambda c: np.linalg.norm(c[1] - prior_R))
    _, R, t = candidates[0]
    return Pose(R, t)


def pose_from_homography(
    H: np.ndarray,
    K: np.ndarray,
    frame: PlaneFrame,
    method: str = "best",
    template_pts: np.ndarray | None = None,
    image_pts: np.ndarray | None = None,
    prior_R: np.ndarray | None = None,
) -> Pose:
    """Pose by ``method`` ("thesis" or "best"); raises PoseError for an impossible geometry.

    ``K`` must be the intrinsics of the undistorted image the homography maps into.
    """
    if method == "thesis":
        pose = pose_thesis(H, K, frame)
    elif method == "best":
        pose = pose_best(H, K, frame, template_pts, image_pts, prior_R)
    else:
        raise ValueError(f"unknown pose method {method!r}; use one of {POSE_METHODS}")
    if not (np.all(np.isfinite(pose.R)) and np.all(np.isfinite(pose.t))) or pose.tz <= 0:
        raise PoseError("pose not in front of the camera")
    return pose


def yaw_sigma(pose: Pose, K: np.ndarray, frame: PlaneFrame, template_pts: np.ndarray, sigma_px: float) -> float:
    """Standard deviation (rad) of the yaw of ``pose`` fitted by least squares to the points
    ``template_pts`` (template pixels) with ``sigma_px`` of independent image noise each:
    first-order propagation, cov(rvec, t) = sigma^2 (J^T J)^-1 with J the Jacobian of the
    projected points (cv2.projectPoints), var(yaw) = g^T cov g with g the yaw's gradient in the
    rotation vector (yaw = atan2(r13, r33), chained through cv2.Rodrigues' Jacobian). Infinite when the points cannot determine the pose (fewer than 4,
    collinear). On the realistic sim's detections the yaw error grows with it (p50 1.8 deg
    under 2 deg of it, 5.7 over 8: docs/perception.md, session 12)."""
    obj = frame.to_plane(template_pts)
    if len(obj) < 4:
        return math.inf
    rvec = cv2.Rodrigues(np.asarray(pose.R, dtype=np.float64))[0]  # the closest rotation's (OpenCV orthonormalises)
    R, dR = cv2.Rodrigues(rvec)  # dR (3, 9): d R (row-major) / d rvec
    tvec = np.asarray(pose.t, dtype=np.float64).reshape(3, 1)
    J = cv2.projectPoints(obj, rvec, tvec, K, None)[1][:, :6]
    r13, r33 = R[0, 2], R[2, 2]
    g = np.zeros(6)
    g[:3] = (r33 * dR[:, 2] - r13 * dR[:, 8]) / max(r13 * r13 + r33 * r33, 1e-12)
    try:  # g^T (J^T J)^-1 g = |L^-1 g|^2 with J^T J = L L^T; not positive definite: undetermined
        y = np.linalg.solve(np.linalg.cholesky(J.T @ J), g)
    except np.linalg.LinAlgError:
        return math.inf
    variance = float(y @ y) * sigma_px**2
    return math.sqrt(variance) if math.isfinite(variance) else math.inf
