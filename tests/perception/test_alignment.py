"""Sparse template alignment (services/perception/alignment.py) and rectification of a quad."""
import cv2
import numpy as np
import pytest

from services.perception.alignment import (TemplateLevel, align_to_template, apparent_scale, cell_statistics, correlation,
                                           level_correlation, level_to_template, match_light, pick_level, relighting_changes,
                                           template_levels)
from services.perception.homography import project
from services.perception.template import TemplateError, rectify_quad


@pytest.fixture(scope="module")
def scene(enrolment):
    """A template and a frame that shows it under a known homography."""
    template = cv2.cvtColor(enrolment[0], cv2.COLOR_BGR2GRAY)
    h, w = template.shape
    H = np.array([[0.9, 0.08, 150.0], [-0.05, 0.95, 60.0], [2e-4, -1e-4, 1.0]])
    frame = cv2.warpPerspective(template, H, (640, 480), borderValue=90)
    return template, frame, H


def corner_error(H, truth, size):
    w, h = size
    c = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    return float(np.abs(project(H, c) - project(truth, c)).max())


def test_alignment_pulls_a_homography_a_few_pixels_off_back_to_sub_pixel(scene):
    template, frame, truth = scene
    off = np.array([[1.0, 0.0, 2.5], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]]) @ truth  # 2-3 px off
    size = template.shape[::-1]
    assert corner_error(off, truth, size) > 2.0
    aligned = align_to_template(template_levels(template), frame, off)
    assert aligned is not None and len(aligned.template_pts) >= 50
    assert corner_error(aligned.H, truth, size) < 0.3


def test_level_pixels_map_to_the_template_pixels_pyrdown_centres_them_on():
    """A blob at template pixel (20, 30) sits at level pixel (10, 15) after one cv2.pyrDown
    and (5, 7.5) after two: the map of level pixels to template pixels is x / scale."""
    x = np.arange(64.0)
    X, Y = np.meshgrid(x, x)
    image = np.exp(-((X - 20.0) ** 2 + (Y - 30.0) ** 2) / (2 * 4.0 ** 2)).astype(np.float32)
    for scale in (0.5, 0.25):
        image = cv2.pyrDown(image)
        ys, xs = np.mgrid[: image.shape[0], : image.shape[1]]
        centroid = np.array([[(image * xs).sum() / image.sum(), (image * ys).sum() / image.sum()]])
        assert project(level_to_template(scale), centroid)[0] == pytest.approx([20.0, 30.0], abs=0.01)


@pytest.mark.parametrize("scale", [0.4, 0.5])
def test_alignment_of_a_small_view_works_at_a_coarse_level_without_a_bias(scene, scale):
    """The target at under half the template's size (blurred as a camera integrates) is aligned
    on a coarser level of the template's pyramid; its corners land where the true homography
    puts them (a half-pixel convention error there had shifted them 0.23-0.28 px)."""
    template, _, _ = scene
    truth = np.array([[scale, 0.03, 200.0], [-0.02, scale, 150.0], [1e-4, -5e-5, 1.0]])
    frame = cv2.warpPerspective(cv2.GaussianBlur(template, (0, 0), 0.5 / scale), truth, (640, 480), borderValue=90)
    off = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, -0.8], [0.0, 0.0, 1.0]]) @ truth
    aligned = align_to_template(template_levels(template), frame, off)
    assert aligned is not None and aligned.refined
    assert corner_error(aligned.H, truth, template.shape[::-1]) < 0.15


def test_alignment_gives_up_on_a_frame_without_the_target(scene):
    template, _, truth = scene
    blank = np.full((480, 640), 90, np.uint8)
    assert align_to_template(template_levels(template), blank, truth) is None


def test_the_level_is_the_coarsest_still_as_fine_as_the_view(scene):
    levels = template_levels(scene[0])
    assert [level.scale for level in levels][:3] == [1.0, 0.5, 0.25]
    assert pick_level(levels, 1.3) is levels[0]  # seen larger than the template: the finest
    assert pick_level(levels, 0.6) is levels[0]  # the half level would discard detail the view holds
    assert pick_level(levels, 0.5) is levels[1]
    assert pick_level(levels, 0.32) is levels[1]  # not the quarter level, coarser than the view
    assert pick_level(levels, 0.01) is levels[-1]


def test_apparent_scale_of_a_zoom():
    assert apparent_scale(np.diag([0.5, 0.5, 1.0]), (100, 80)) == pytest.approx(0.5)


def test_rectify_quad_undoes_a_perspective_view(scene):
    template, frame, H = scene
    h, w = template.shape
    quad = project(H, np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]]))
    flat = rectify_quad(frame, quad)
    assert abs(flat.shape[1] - w) < 0.15 * w and abs(flat.shape[0] - h) < 0.15 * h
    again = cv2.resize(flat, (w, h), interpolation=cv2.INTER_AREA)
    assert np.corrcoef(again.ravel().astype(float), template.ravel().astype(float))[0, 1] > 0.9


@pytest.mark.parametrize("quad,message", [
    ([[10, 10], [100, 10], [10, 100], [100, 100]], "convex"),           # corners out of order
    ([[10, 10], [100, 10], [100, 100], [10, 100]][::-1], "convex"),     # counter-clockwise
    ([[10, 10], [20, 10], [20, 20], [10, 20]], "too small"),
    ([[10, 10], [900, 10], [900, 100], [10, 100]], "outside"),
    ([1, 2, 3], "4 corners"),
])
def test_rectify_quad_refuses_bad_quads(scene, quad, message):
    with pytest.raises(TemplateError, match=message):
        rectify_quad(scene[1], quad)


def test_alignment_holds_under_a_change_of_light_and_a_half_hidden_target(scene):
    """The frame dimmed to 30 % with an offset (and, second, the left half of the target hidden
    by a flat box): aligned to a third of a pixel (the hidden corners to under a pixel) all the same."""
    template, frame, truth = scene
    size = template.shape[::-1]
    off = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 1.5], [0.0, 0.0, 1.0]]) @ truth
    dim = cv2.convertScaleAbs(frame, alpha=0.3, beta=10)
    aligned = align_to_template(template_levels(template), dim, off)
    assert aligned is not None and corner_error(aligned.H, truth, size) < 0.35
    hidden = dim.copy()
    quad = project(truth, np.array([[0.0, 0.0], [size[0] / 2, 0.0], [size[0] / 2, size[1]], [0.0, size[1]]]))
    cv2.fillConvexPoly(hidden, np.rint(quad).astype(np.int32), 40)  # a flat box about as bright as the dimmed target
    aligned = align_to_template(template_levels(template), hidden, off)
    assert aligned is not None and corner_error(aligned.H, truth, size) < 0.75  # hidden corners: extrapolated


def test_match_light_undoes_gain_and_bias_whatever_hides_a_third_of_the_cells(scene):
    template = scene[0]
    dim = cv2.convertScaleAbs(template, alpha=0.4, beta=20)
    np.testing.assert_allclose(match_light(dim, template).astype(float), template.astype(float), atol=4)
    covered = dim.copy()
    covered[:, : template.shape[1] // 3] = 255
    relit = match_light(covered, template).astype(float)
    visible = np.s_[:, template.shape[1] // 2:]
    assert np.abs(relit[visible] - template[visible].astype(float)).mean() < 3.0


def test_a_homography_already_in_place_is_confirmed_without_moving(scene):
    template, frame, truth = scene
    aligned = align_to_template(template_levels(template), frame, truth)
    assert aligned is not None and corner_error(aligned.H, truth, template.shape[::-1]) < 0.3


def test_cell_statistics_are_opencvs_per_cell_mean_and_deviation():
    image = np.random.default_rng(4).integers(0, 256, (61, 47), dtype=np.uint8)
    means, deviations = cell_statistics(image, 6)
    ys, xs = np.linspace(0, 61, 7).astype(int), np.linspace(0, 47, 7).astype(int)
    expected = [cv2.meanStdDev(image[y0:y1, x0:x1]) for y0, y1 in zip(ys[:-1], ys[1:]) for x0, x1 in zip(xs[:-1], xs[1:])]
    assert means.tolist() == [float(m[0, 0]) for m, _ in expected]
    assert deviations.tolist() == [float(s[0, 0]) for _, s in expected]


def test_relighting_changes_a_view_only_when_a_pixel_moves_by_half_a_grey_level():
    view = np.array([[10, 200]], np.uint8)
    assert not relighting_changes(view, None)  # no textured cell: match_light leaves it as it is
    assert not relighting_changes(view, (1.002, 0.0))  # 200 * 0.002 = 0.4
    assert relighting_changes(view, (1.003, 0.0))  # 0.6 at 200
    assert relighting_changes(view, (1.0, -0.5))
    assert not relighting_changes(view, (0.998, 0.39))  # -0.01 at 200, 0.37 at 10


def test_a_levels_correlation_is_the_plain_correlation():
    rng = np.random.default_rng(5)
    level = TemplateLevel(rng.integers(0, 256, (40, 30), dtype=np.uint8), np.zeros((0, 2), np.float32), 1.0)
    other = rng.integers(0, 256, (40, 30), dtype=np.uint8)
    assert level_correlation(level, other) == correlation(level.image, other)
    assert level_correlation(level, level.image) == pytest.approx(1.0)
