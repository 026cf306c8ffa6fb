"""Robust homography fitting and the refusal of implausible homographies."""
import numpy as np
import pytest

from services.perception.homography import check_homography, estimate_homography, project

H_TRUE = np.array([[0.9, -0.1, 40.0], [0.05, 1.1, 20.0], [1e-4, -2e-4, 1.0]])
SIZE = (200, 150)


def correspondences(n=200, outliers=0.3, seed=0):
    rng = np.random.default_rng(seed)
    src = rng.uniform([0, 0], SIZE, (n, 2))
    dst = project(H_TRUE, src) + rng.normal(0, 0.5, (n, 2))
    bad = rng.random(n) < outliers
    dst[bad] = rng.uniform(0, 400, (bad.sum(), 2))
    return src, dst, bad


@pytest.mark.parametrize("method", ["ransac", "magsac"])
def test_fit_recovers_h_and_rejects_outliers(method):
    src, dst, bad = correspondences()
    fit = estimate_homography(src, dst, method)
    assert fit is not None and fit.n_matches == 200
    corners = np.array([[0, 0], [200, 0], [200, 150], [0, 150.0]])
    assert np.abs(project(fit.H, corners) - project(H_TRUE, corners)).max() < 1.5
    assert not np.any(fit.inliers & bad & (np.linalg.norm(project(H_TRUE, src) - dst, axis=1) > 10))
    assert fit.n_inliers > 0.6 * 200
    assert check_homography(fit.H, SIZE) is None


def test_non_finite_points_are_dropped_and_too_few_give_none():
    src, dst, _ = correspondences(outliers=0.0)
    dst[:50] = np.nan
    src[50:60] = np.inf
    fit = estimate_homography(src, dst)
    assert fit is not None and not fit.inliers[:60].any()
    assert estimate_homography(src[:5], dst[:5] * np.nan) is None
    assert estimate_homography(src[60:66], dst[60:66]) is None  # fewer than 8
    with pytest.raises(ValueError):
        estimate_homography(src[:10], dst[:9])


@pytest.mark.parametrize("H,why", [
    (np.full((3, 3), np.nan), "non-finite"),
    (np.array([[1.0, 0, 0], [0, 1e-12, 0], [0, 0, 1]]), "singular"),
    (np.diag([-1.0, 1.0, 1.0]), "mirrored"),
    (np.array([[1.0, 0, 0], [0, 1, 0], [-0.01, 0, 1]]), "behind the camera"),
    (np.diag([0.01, 0.01, 1.0]), "too small"),
])
def test_implausible_homographies_are_refused(H, why):
    assert why in check_homography(H, SIZE)
