"""services/perception/support.py on hand-made point layouts: the corner gain of a fit from
its points' layout (checked against a Monte Carlo of noisy fits), and the model a cluster of
points can carry."""
import math

import cv2
import numpy as np
import pytest

from services.perception.homography import corners_of, project
from services.perception.support import corner_gain, fit_update, supported_model

CORNERS = corners_of(400.0, 300.0)
H_VIEW = np.array([[0.9, 0.05, 120.0], [-0.04, 0.95, 80.0], [1e-4, -5e-5, 1.0]])


def grid(x0, y0, x1, y1, n=8):
    xs, ys = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    return np.c_[xs.ravel(), ys.ravel()]


def test_points_spread_over_the_template_place_its_corners_better_than_a_cluster():
    spread = corner_gain("homography", grid(0, 0, 400, 300), CORNERS, H_VIEW)
    cluster = corner_gain("homography", grid(160, 120, 240, 180), CORNERS, H_VIEW)
    assert spread < 1.0 < 10.0 < cluster
    # the same layout, four times the points: half the gain (sqrt(N))
    assert corner_gain("homography", grid(0, 0, 400, 300, 16), CORNERS, H_VIEW) == pytest.approx(spread / 2, rel=0.1)


def test_fewer_parameters_extrapolate_from_a_cluster_with_a_smaller_gain():
    cluster = grid(300, 0, 400, 300)  # one edge strip of the template (the rest hidden)
    gains = [corner_gain(m, cluster, CORNERS, H_VIEW if m == "homography" else None) for m in ("homography", "affine", "similarity")]
    assert gains[0] > gains[1] > gains[2]


@pytest.mark.parametrize("points", [np.c_[np.linspace(0, 400, 20), np.full(20, 150.0)],  # collinear
                                    np.tile([[100.0, 100.0]], (20, 1)),  # coincident
                                    grid(0, 0, 400, 300)[:3]])  # too few
def test_points_that_cannot_determine_a_homography_have_an_infinite_gain(points):
    assert math.isinf(corner_gain("homography", points, CORNERS, H_VIEW))


def test_the_gain_predicts_the_corner_error_of_noisy_fits():
    """Monte Carlo: least-squares homographies from points with 1 px noise; the RMS corner
    error over the trials matches the gain to first order."""
    rng = np.random.default_rng(0)
    points = grid(200, 0, 400, 300, 6)  # the right half
    truth = project(H_VIEW, CORNERS)
    errors = []
    for _ in range(400):
        noisy = project(H_VIEW, points) + rng.normal(0.0, 1.0, (len(points), 2))
        H, _ = cv2.findHomography(points, noisy, 0)
        errors.append(np.mean(np.sum((project(H, CORNERS) - truth) ** 2, axis=1)))
    assert math.sqrt(np.mean(errors)) == pytest.approx(corner_gain("homography", points, CORNERS, H_VIEW), rel=0.15)


def test_a_similarity_change_of_the_prior_is_recovered_from_a_cluster():
    points = grid(320, 100, 400, 200, 5)
    c, s = math.cos(0.05), math.sin(0.05)
    motion = np.array([[1.02 * c, -1.02 * s, 6.0], [1.02 * s, 1.02 * c, -4.0], [0.0, 0.0, 1.0]])
    H_now = motion @ H_VIEW
    fitted, inliers = fit_update("similarity", points, project(H_now, points), H_VIEW, 3.0)
    assert inliers.all()
    assert np.abs(project(fitted, CORNERS) - project(H_now, CORNERS)).max() < 1e-3


def test_the_supported_model_is_the_richest_the_points_place_within_the_bound():
    spread, strip = grid(0, 0, 400, 300), grid(360, 0, 400, 300, 6)
    moved = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 3.0], [0.0, 0.0, 1.0]]) @ H_VIEW
    full = supported_model(moved, spread, project(moved, spread), CORNERS, H_VIEW, 1.0, 3.0, 3.0)
    assert full.model == "homography" and full.corner_error_px < 1.0
    # A strip along one edge: the homography is undetermined; a change of the prior is not.
    narrow = supported_model(moved, strip, project(moved, strip), CORNERS, H_VIEW, 1.0, 3.0, 3.0)
    assert narrow.model in ("affine", "similarity") and narrow.corner_error_px <= 3.0
    assert np.abs(project(narrow.H, CORNERS) - project(moved, CORNERS)).max() < 1e-3
    # Without a prior nothing is placed; with a bound no model meets, neither.
    assert supported_model(moved, strip, project(moved, strip), CORNERS, None, 1.0, 3.0, 3.0) is None
    assert supported_model(moved, strip[:3], project(moved, strip[:3]), CORNERS, H_VIEW, 1.0, 1e-3, 3.0) is None
