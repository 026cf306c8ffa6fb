"""Pose from homographies: exact recovery, refusal of impossible geometry, the 4.2 simulation."""
import math

import numpy as np
import pytest

from experiments.pose_sim import THESIS_TABLES, simulate
from services.perception.pose import PlaneFrame, PoseError, euler_from_matrix, matrix_from_euler, pose_from_homography

K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
FRAME = PlaneFrame(0.4 / 140, (69.5, 87.5))


def homography_of(R, t):
    """Template pixels -> image pixels for the plane pose (R, t): K [r1 r2 t] A^-1."""
    return K @ np.column_stack([R[:, 0], R[:, 1], t]) @ np.linalg.inv(FRAME.A())


def test_euler_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(200):
        angles = rng.uniform([-math.pi, -1.4, -1.5], [math.pi, 1.4, 1.5])
        R = matrix_from_euler(*angles)
        assert np.allclose(R @ R.T, np.eye(3))
        assert np.allclose(euler_from_matrix(R), angles, atol=1e-9)
    # yaw is the rotation about the camera's y axis (eq. 3.3.12: atan(r13 / r33))
    R = matrix_from_euler(0.0, 0.0, 0.3)
    assert math.isclose(math.atan(R[0, 2] / R[2, 2]), 0.3)


@pytest.mark.parametrize("method", ["thesis", "best"])
@pytest.mark.parametrize("angles,t", [((0, 0, 0), (0, 0, 1.5)), ((0.1, -0.2, 0.9), (0.3, -0.1, 2.5)), ((-0.3, 0.15, -1.1), (-0.5, 0.2, 1.0))])
def test_exact_homography_gives_exact_pose(method, angles, t):
    R, t = matrix_from_euler(*angles), np.array(t, float)
    H = homography_of(R, t)
    H = H / H[2, 2] * -3.0  # the overall scale and sign of H carry no information
    grid = np.array([[u, v] for u in np.linspace(0, 139, 6) for v in np.linspace(0, 175, 6)])
    image = (grid @ H[:2, :2].T + H[:2, 2]) / (grid @ H[2, :2] + H[2, 2])[:, None]
    pose = pose_from_homography(H, K, FRAME, method, grid, image)
    assert np.allclose(pose.t, t, atol=1e-6)
    assert np.allclose(pose.angles, angles, atol=1e-6)


@pytest.mark.parametrize("H", [np.full((3, 3), np.nan), np.diag([1.0, 1.0, np.inf]), np.zeros((3, 3))])
def test_non_finite_or_degenerate_homography_is_refused(H):
    with pytest.raises(PoseError):
        pose_from_homography(H, K, FRAME, "thesis")
    with pytest.raises(PoseError):
        pose_from_homography(H, K, FRAME, "best")


def test_plane_behind_the_camera_is_refused():
    # A homography whose plane origin maps to negative depth whatever the sign: the origin on the
    # vanishing line (third row orthogonal to the centre's homogeneous coordinates).
    R, t = np.eye(3), np.array([0.0, 0.0, 2.0])
    H = homography_of(R, t)
    c = np.array([69.5, 87.5, 1.0])
    H[2] = H[2] - (H[2] @ c) / (c @ c) * c
    with pytest.raises(PoseError):
        pose_from_homography(H, K, FRAME, "thesis")


def test_pose_sim_thesis_close_to_tables_and_best_far_better():
    thesis = simulate(400, 7, "thesis")
    best = simulate(400, 7, "best")
    assert 0.4 * 400 < thesis["used"] == best["used"] < 400  # far trials have fewer than 8 features
    assert thesis["used"] + thesis["left_out"]["few_features"] + thesis["left_out"]["no_homography"] == 400
    for group in ("rotation_deg", "translation_m"):
        for name, (mean_abs, std) in THESIS_TABLES[group].items():
            ours = thesis[group][name]
            assert 0.3 * mean_abs < ours["mean_abs"] < 1.7 * mean_abs, (group, name, ours)
            assert best[group][name]["mean_abs"] < mean_abs / 3, (group, name, best[group][name])
            assert best[group][name]["std"] < std / 2, (group, name, best[group][name])
    # more features, smaller errors (tables 4.4, 4.5)
    assert thesis["pearson"]["yaw_vs_features"] < -0.1
    assert thesis["pearson"]["yaw_vs_certainty"] < -0.1


def test_the_yaw_sigma_predicts_the_spread_of_noisy_fits_and_grows_for_a_cluster():
    """pose.yaw_sigma (first-order) against the yaw's standard deviation over PnP + LM fits to
    the same points with 1 px of Gaussian noise (seeded): within 20 %; the points of a quarter
    of the template (the rest hidden) give a sigma several times larger; under 4 points, inf."""
    import cv2

    from services.perception.pose import Pose, yaw_sigma

    R, t = matrix_from_euler(0.0, 0.0, math.radians(20.0)), np.array([0.05, 0.0, 1.8])
    grid = np.array([(x, y) for x in np.linspace(5, 134, 9) for y in np.linspace(5, 170, 11)])
    sigma = yaw_sigma(Pose(R, t), K, FRAME, grid, 1.0)
    obj = FRAME.to_plane(grid)
    image = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, K, None)[0].reshape(-1, 2)
    rng = np.random.default_rng(0)
    yaws = []
    for _ in range(300):
        noisy = image + rng.normal(0.0, 1.0, image.shape)
        pose = pose_from_homography(homography_of(R, t), K, FRAME, "best", grid, noisy)
        yaws.append(pose.angles[2])
    assert sigma == pytest.approx(float(np.std(yaws)), rel=0.2)
    quarter = grid[grid[:, 0] < 40]
    assert yaw_sigma(Pose(R, t), K, FRAME, quarter, 1.0) > 3 * sigma
    assert yaw_sigma(Pose(R, t), K, FRAME, grid[:3], 1.0) == math.inf
