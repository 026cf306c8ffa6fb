"""Pose of a planar target over a rendered clip with known poses: the pipeline (``--camera``,
pose method ``best``) against plain per-frame OpenCV: SIFT + ratio test + RANSAC
(planar_tracking.PlainSift) on the undistorted frame, then cv2.solvePnP with SOLVEPNP_IPPE on
the template's four corners.

No real sequence with metric ground truth is available here, so the clip is rendered
(services/capture/render: the textured torso print through the simulated camera's lens, with
sensor noise): the target walks from 1.4 to 2.6 m, across from -0.3 to +0.3 m, turning from -35
to +35 deg of yaw with a few degrees of pitch. Errors: position = |t_est - t_true| (m, the
template centre in the camera frame), rotation = the angle of R_est^T R_true (deg); a frame
without a detection counts as an infinite error.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from experiments.planar_tracking import PlainSift
from services.perception.homography import project


def clip_pose(k: int, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of frame k of the clip."""
    from services.perception.pose import matrix_from_euler

    u = k / max(frames - 1, 1)
    R = matrix_from_euler(0.0, math.radians(5.0 * math.sin(3.0 * u)), math.radians(-35.0 + 70.0 * u))
    return R, np.array([-0.3 + 0.6 * u, 0.05 * math.sin(5.0 * u), 1.4 + 1.2 * u])


def rotation_error_deg(R_est: np.ndarray, R_true: np.ndarray) -> float:
    """Angle of the rotation between two rotation matrices, degrees."""
    cos = (np.trace(np.asarray(R_est).T @ np.asarray(R_true)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, float(cos)))))


def summary(position_m: list[float], rotation_deg: list[float]) -> dict:
    p, r = np.asarray(position_m, float), np.asarray(rotation_deg, float)
    return {"detected": int(np.isfinite(p).sum()), "frames": len(p), "position_median_m": float(np.median(p)),
            "position_max_m": float(np.max(p)), "rotation_median_deg": float(np.median(r)), "rotation_max_deg": float(np.max(r))}


def run(frames: int = 40, seed: int = 3) -> dict:
    from services.capture.render import Renderer, fronto_parallel_template
    from services.perception.camera import Undistorter
    from services.perception.perception_config import PerceptionConfig
    from services.perception.pipeline import Perception, build_template
    from shared.camera import sim_camera

    camera = sim_camera()
    renderer = Renderer(camera, seed=seed)
    view = fronto_parallel_template(1.5, renderer=renderer)
    template, width_m = view.image, float(view.plane_from_pixel[0, 0] * view.image.shape[1])
    perception = Perception(build_template("sift", template, width_m), camera, PerceptionConfig(pose_method="best"))
    plain, undistort = PlainSift(template), Undistorter(camera)
    h, w = template.shape[:2]
    s = width_m / w
    plane_corners = np.c_[(plain.corners - [(w - 1) / 2.0, (h - 1) / 2.0]) * s, np.zeros(4)]
    errors = {"pipeline": ([], []), "plain_sift_ippe": ([], [])}
    for k in range(frames):
        R, t = clip_pose(k, frames)
        image = renderer.render(R, t, noise_std=2.0)[0]
        d = perception.process(image, timestamp=float(k))
        ours = (d.pose.R, d.pose.t) if d.detected and d.pose is not None else None
        gray, _ = undistort(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
        H = plain.homography(gray)
        theirs = None
        if H is not None:
            ok, rvec, tvec = cv2.solvePnP(plane_corners, project(H, plain.corners), camera.K, None, flags=cv2.SOLVEPNP_IPPE)
            theirs = (cv2.Rodrigues(rvec)[0], tvec.ravel()) if ok else None
        for name, pose in (("pipeline", ours), ("plain_sift_ippe", theirs)):
            errors[name][0].append(float(np.linalg.norm(pose[1] - t)) if pose else math.inf)
            errors[name][1].append(rotation_error_deg(pose[0], R) if pose else math.inf)
    return {"frames": frames, "methods": {name: summary(*e) for name, e in errors.items()}}


def markdown(report: dict) -> str:
    rows = ["| method | detected | position median / max mm | rotation median / max deg |", "|---|---|---|---|"]
    for name, r in report["methods"].items():
        rows.append(f"| {name} | {r['detected']} of {r['frames']} | {1000 * r['position_median_m']:.2f} / {1000 * r['position_max_m']:.1f} | "
                    f"{r['rotation_median_deg']:.3f} / {r['rotation_max_deg']:.2f} |")
    return "\n".join(rows)
