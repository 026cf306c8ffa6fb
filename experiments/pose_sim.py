"""The pose-estimation simulation of thesis section 4.2 (`follow experiment pose-sim`).

Protocol (thesis 4.2, digest "Experiments to reproduce"), per trial:

- roll, pitch ~ U(-20, 20) deg, yaw ~ U(-60, 60) deg, R = Ry(yaw) Rx(pitch) Rz(roll);
  tz ~ U(-0.5, 3) m, tx, ty ~ U(-(tz + 0.5), tz + 0.5) m;
- N = 400 exp(-yaw^2 / (2 15^2)) exp(-tz^2 / 2) points (eq. 4.2.1), X, Y ~ U(-0.5, 0.5) m
  on the plane Z = 1 m; template features = K X / Z with K of eq. 4.2.2 (f = 1800 px,
  1024x768); image features = K (R X + t) projected, plus Gaussian noise of variance
  3 px^2 on u and v. Points that land behind the camera (z <= 0, possible at the largest
  yaws and shortest ranges because the rotation is about the camera centre) are not seen
  and are dropped. ``--template-noise`` also perturbs the template features (a reading
  of the text under which the thesis's figures are matched more closely; not the default);
- robust homography, then the pose by ``--method``: ``thesis`` is RANSAC (3 px) and the
  fronto-parallel decomposition of eqs 3.3.5-3.3.12; ``best`` is MAGSAC++ and IPPE + LM
  on the inliers (services/perception/pose.py);
- errors: rotation angles (estimate - truth, degrees) and the translation t of
  X2 = R X1 + t (eq. 3.3.1, metres; t = h3 - r3 of eq. 3.3.11 for ``thesis``, and
  t = t_plane - R e3 for ``best``, whose pose is the template centre (0, 0, 1) mapped);
- certainty = inliers / 400.

A trial is left out only when fewer than 8 features are generated or no homography is
found (``used`` counts the others; ``left_out`` counts each reason, and also any pose the
decomposition refuses: none did in 10000 trials). ``mean_abs`` is the mean absolute error, ``std``
the standard deviation of the signed error; Pearson coefficients are between the
absolute error and the feature count N / the certainty (tables 4.4, 4.5).
"""
from __future__ import annotations

import math

import numpy as np

from services.perception.homography import estimate_homography
from services.perception.pose import POSE_METHODS, PlaneFrame, PoseError, euler_from_matrix, matrix_from_euler, pose_from_homography

K_SIM = np.array([[1800.0, 0.0, 512.0], [0.0, 1800.0, 384.0], [0.0, 0.0, 1.0]])  # eq. 4.2.2
IDEAL_FEATURES = 400
NOISE_STD_PX = math.sqrt(3.0)
MIN_FEATURES = 8
THESIS_TABLES = {
    "rotation_deg": {"roll": (0.5902, 1.7605), "pitch": (1.2998, 3.4906), "yaw": (1.3584, 3.5440)},
    "translation_m": {"tx": (0.0166, 0.0441), "ty": (0.0251, 0.0648), "tz": (0.0195, 0.0575)},
    "pearson_vs_features": {"roll": -0.2281, "pitch": -0.2530, "yaw": -0.2627, "tx": -0.2539, "ty": -0.2652, "tz": -0.2474},
    "pearson_vs_certainty": {"roll": -0.2261, "pitch": -0.2527, "yaw": -0.2613, "tx": -0.2518, "ty": -0.2642, "tz": -0.2431},
}
#: Homography estimator per pose method: the thesis's RANSAC with OpenCV's 3 px default, or MAGSAC++.
HOMOGRAPHY_FOR = {"thesis": ("ransac", 3.0), "best": ("magsac", 6.0)}
# The template plane Z = 1 m seen by K_SIM: s = 1/f metres per pixel, centre at the principal point.
SIM_PLANE = PlaneFrame(1.0 / K_SIM[0, 0], (K_SIM[0, 2], K_SIM[1, 2]))

NAMES = ("roll", "pitch", "yaw", "tx", "ty", "tz")


def _project(points: np.ndarray) -> np.ndarray:
    q = points @ K_SIM.T
    return q[:, :2] / q[:, 2:3]


def run_trial(rng: np.random.Generator, method: str, template_noise: bool = False) -> dict | str:
    """One trial: errors (roll, pitch, yaw in degrees; tx, ty, tz in metres), N, certainty;
    or why it was left out ("few_features", "no_homography", "pose_refused")."""
    roll, pitch = np.radians(rng.uniform(-20, 20, 2))
    yaw_deg = rng.uniform(-60, 60)
    tz = rng.uniform(-0.5, 3.0)
    tx, ty = rng.uniform(-(tz + 0.5), tz + 0.5, 2)
    n = int(round(IDEAL_FEATURES * math.exp(-yaw_deg**2 / (2 * 15.0**2)) * math.exp(-tz**2 / 2)))  # eq. 4.2.1
    R = matrix_from_euler(roll, pitch, math.radians(yaw_deg))
    t = np.array([tx, ty, tz])
    points = np.c_[rng.uniform(-0.5, 0.5, (n, 2)), np.ones(n)]
    moved = points @ R.T + t
    seen = moved[:, 2] > 0
    if seen.sum() < MIN_FEATURES:
        return "few_features"
    template = _project(points[seen])
    if template_noise:  # a reading of 4.2 under which both views are noisy (not the default)
        template = template + rng.normal(0.0, NOISE_STD_PX, template.shape)
    image = _project(moved[seen]) + rng.normal(0.0, NOISE_STD_PX, (int(seen.sum()), 2))
    estimator, threshold = HOMOGRAPHY_FOR[method]
    fit = estimate_homography(template, image, method=estimator, threshold_px=threshold, min_inliers=4)
    if fit is None:
        return "no_homography"
    try:
        pose = pose_from_homography(fit.H, K_SIM, SIM_PLANE, method, template[fit.inliers], image[fit.inliers])
    except PoseError:
        return "pose_refused"
    # Back from the template-centre pose to the thesis's X2 = R X1 + t (template plane at Z = 1 m).
    t_est = pose.t - pose.R[:, 2]
    est = np.degrees(euler_from_matrix(pose.R))
    truth = np.degrees([roll, pitch, math.radians(yaw_deg)])
    angle_err = (est - truth + 180.0) % 360.0 - 180.0
    return {"errors": np.r_[angle_err, t_est - t], "features": int(seen.sum()), "certainty": fit.n_inliers / IDEAL_FEATURES}


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < 3 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def simulate(trials: int, seed: int, method: str, template_noise: bool = False, progress=None) -> dict:
    """Run the protocol; returns the contract's JSON fields (and the thesis's figures beside them).
    ``progress``: wraps the trials' iterable (a progress bar), or None."""
    if method not in POSE_METHODS:
        raise ValueError(f"unknown method {method!r}")
    rng = np.random.default_rng(seed)
    rows = []
    left_out = {"few_features": 0, "no_homography": 0, "pose_refused": 0}
    iterator = progress(range(trials)) if progress is not None else range(trials)
    for _ in iterator:
        result = run_trial(rng, method, template_noise)
        if isinstance(result, str):
            left_out[result] += 1
        else:
            rows.append(result)
    if not rows:
        raise ValueError("no trial produced a homography")
    errors = np.array([r["errors"] for r in rows])
    features = np.array([r["features"] for r in rows], dtype=float)
    certainty = np.array([r["certainty"] for r in rows])
    stats = {name: {"mean_abs": float(np.mean(np.abs(errors[:, i]))), "std": float(np.std(errors[:, i]))} for i, name in enumerate(NAMES)}
    pearson = {}
    for i, name in enumerate(NAMES):
        pearson[f"{name}_vs_features"] = _pearson(np.abs(errors[:, i]), features)
        pearson[f"{name}_vs_certainty"] = _pearson(np.abs(errors[:, i]), certainty)
    return {
        "method": method,
        "trials": trials,
        "used": len(rows),
        "left_out": left_out,
        "seed": seed,
        "template_noise": template_noise,
        "rotation_deg": {k: stats[k] for k in NAMES[:3]},
        "translation_m": {k: stats[k] for k in NAMES[3:]},
        "pearson": pearson,
        "thesis": {
            "rotation_deg": {k: {"mean_abs": m, "std": s} for k, (m, s) in THESIS_TABLES["rotation_deg"].items()},
            "translation_m": {k: {"mean_abs": m, "std": s} for k, (m, s) in THESIS_TABLES["translation_m"].items()},
            "pearson": {
                **{f"{k}_vs_features": v for k, v in THESIS_TABLES["pearson_vs_features"].items()},
                **{f"{k}_vs_certainty": v for k, v in THESIS_TABLES["pearson_vs_certainty"].items()},
            },
        },
    }
